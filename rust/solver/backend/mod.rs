//! The QP of one SQP step and the backends that solve it.
//!
//! The model at the current iterate (controls u, rolled-out trajectory with
//! its Jacobians, gradient g, stage Hessians H_t):
//! ```text
//! min_v  sum_t [ 1/2 dy_t^T H_t dy_t + g_t^T dy_t ] + sum_t v_t^T V v_t
//! s.t.   linearised dynamics,  y_K = goal,  v_t in the control set
//! ```
//! Three backends, each with its own cache, kept across iterations and replans:
//! - [`RiccatiQp`]: the QP without the control bounds, exactly, by a Riccati
//!   recursion in O(K (n_x + n_u)^3); its solution is the bounded QP's when it
//!   meets the bounds (the SQP checks that).
//! - [`SparseQp`]: Clarabel on the lifted form (controls and states, the
//!   dynamics as equality rows), banded.
//! - [`CondensedQp`]: Clarabel on the controls only (dense reduced Hessian);
//!   it also takes indefinite stage Hessians whose reduced Hessian is positive
//!   definite (the exact-curvature steps).

mod clarabel;
mod condensed;
mod riccati;
mod sparse;

pub(crate) use condensed::CondensedQp;
pub(crate) use riccati::RiccatiQp;
pub(crate) use sparse::SparseQp;

use nalgebra::DMatrix;

use super::terminal::TerminalJacobian;
use crate::cost::Trajectory;
use crate::error::Result;
use crate::problem::PlanningProblem;

/// The data of one step's QP.
pub(crate) struct QpModel<'a> {
    pub problem: &'a PlanningProblem,
    pub traj: &'a Trajectory,
    /// Stage Hessians H_1..H_K (PSD, or the exact-curvature blend).
    pub hess: &'a [DMatrix<f64>],
    /// dJ/du at `u`.
    pub grad: &'a [f64],
    pub u: &'a [f64],
    /// C = dx_K/du at `u`.
    pub terminal: &'a TerminalJacobian,
}

/// A QP's solution: the new controls and the multipliers, in one layout
/// whatever the backend (bound duals in [`crate::constraints::BoundRows`] order).
#[derive(Debug, Clone)]
pub(crate) struct QpStep {
    pub controls: Vec<f64>,
    pub terminal_multiplier: Vec<f64>,
    pub bound_duals: Vec<f64>,
    /// Interior-point iterations (0 for the Riccati backend).
    pub iterations: u32,
}

impl QpStep {
    pub fn new(nx: usize, nv: usize, bound_rows: usize) -> Self {
        Self { controls: vec![0.0; nv], terminal_multiplier: vec![0.0; nx], bound_duals: vec![0.0; bound_rows], iterations: 0 }
    }
}

/// How one QP solve ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum QpOutcome {
    Solved,
    /// No feasible point (the goal cannot be met under the bounds).
    Infeasible,
    /// The backend could not solve it; the text names why (Clarabel's status,
    /// or the Riccati recursion's breakdown).
    Failed(String),
}

/// A solver of the step's QP.
pub(crate) trait QpBackend {
    /// Solves the QP of `model` into `step`.
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome>;
}
