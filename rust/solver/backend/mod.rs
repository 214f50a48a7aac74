//! The QP of one SQP step and the backends that solve it.
//!
//! The model at the current iterate (controls u, rolled-out trajectory with
//! its Jacobians, gradient g, stage Hessians H_t):
//! ```text
//! min_v  sum_t [ 1/2 dy_t^T H_t dy_t + g_t^T dy_t ] + sum_t dy_{t-1}^T C_t dy_t
//!        + sum_t v_t^T V v_t  + mu/2 |v - u|^2
//! s.t.   linearised dynamics,  y_K = goal,  v_t in the control set
//! ```
//! (plus, in the exact models of nonlinear dynamics, sum_t dy_t^T P_t dv_t and
//! the dynamics' state curvature inside H_t: the Lagrangian's second-order
//! terms, [`crate::cost::BeliefCost::add_dynamics_curvature`]).
//! The damping mu >= 0 (Levenberg-Marquardt, [`QpModel::damping`]) is 0 on
//! linear dynamics; every backend adds it to its control curvature (mu I)
//! and its control gradient (mu (v - u)).
//! The cross blocks C_t (the segment samples couple consecutive states) make
//! the state Hessian block-tridiagonal. The sparse form keeps them as they
//! are; the condensed and Riccati forms fold them into stage form through the
//! linearised dynamics dy_t = A dy_{t-1} + B dv_{t-1} ([`fold_cross`]).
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
mod riccati_ipm;
mod sparse;

pub(crate) use condensed::CondensedQp;
pub(crate) use riccati::RiccatiQp;
pub(crate) use riccati_ipm::RiccatiIpm;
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
    /// Cross blocks C_1..C_K (index t-1; C_1 = 0), when some is non-zero.
    pub cross: Option<&'a [DMatrix<f64>]>,
    /// State-control blocks P_t (index t; P_0 unused), the term
    /// dy_t^T P_t dv_t: the nonlinear dynamics' curvature, in exact models only.
    pub input_cross: Option<&'a [DMatrix<f64>]>,
    /// dJ/du at `u`.
    pub grad: &'a [f64],
    pub u: &'a [f64],
    /// C = dx_K/du at `u`.
    pub terminal: &'a TerminalJacobian,
    /// The Levenberg-Marquardt damping mu of the term mu/2 |v - u|^2 (0: none).
    pub damping: f64,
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
    /// The LQ's state feedback at fixed terminal multiplier, K_t (n_u x n_x,
    /// column-major, stage t at `t n_u n_x`): the solution's controls are
    /// v_t = k_t + K_t y_t, so a state off the predicted one by dy asks for
    /// dv = K_t dy (the line search's closed-loop trials of nonlinear
    /// models). Valid when `has_gains` (the Riccati backends; with the
    /// bounds, the barrier's curvature of the last Newton system in it).
    pub gains: Vec<f64>,
    pub has_gains: bool,
}

impl QpStep {
    pub fn new(nx: usize, nv: usize, bound_rows: usize) -> Self {
        Self {
            controls: vec![0.0; nv],
            terminal_multiplier: vec![0.0; nx],
            bound_duals: vec![0.0; bound_rows],
            iterations: 0,
            gains: vec![0.0; nv * nx],
            has_gains: false,
        }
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

/// The model's cross blocks in stage form: with dy_t = A_{t-1} dy_{t-1} +
/// B_{t-1} dv_{t-1}, the term dy_{t-1}^T C_t dy_t is
/// 1/2 dy_{t-1}^T (C_t A + A^T C_t^T) dy_{t-1} + dy_{t-1}^T (C_t B) dv_{t-1}.
/// Writes the node Hessians plus the first part into `hess_out` (index t-1 for
/// node t) and N_t = C_{t+1} B_t (n_x x n_u, the term dy_t^T N_t dv_t) into
/// `n_out` (index t = 0..K-1; N_0 = 0 as dy_0 = 0). Exact on the QP's
/// feasible set; the folded node blocks need not be PSD (the reduced Hessian
/// is the same).
pub(crate) fn fold_cross(
    traj: &Trajectory,
    hess: &[DMatrix<f64>],
    cross: &[DMatrix<f64>],
    hess_out: &mut [DMatrix<f64>],
    n_out: &mut [DMatrix<f64>],
) {
    let k = hess.len();
    for t in 0..k {
        hess_out[t].copy_from(&hess[t]);
    }
    n_out[0].fill(0.0);
    for t in 2..=k {
        let (c, a, b) = (&cross[t - 1], &traj.a[t - 1], &traj.b[t - 1]);
        let ca = c * a;
        hess_out[t - 2] += &ca;
        hess_out[t - 2] += ca.transpose();
        n_out[t - 1].gemm(1.0, c, b, 0.0);
    }
}

/// A solver of the step's QP.
pub(crate) trait QpBackend {
    /// Solves the QP of `model` into `step`.
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome>;
}

/// A backend that keeps a QP solver between QPs: [`ForgetSolver::forget_solver`]
/// drops it, so the next QP starts from its own data (no state from an
/// earlier solve).
pub(crate) trait ForgetSolver {
    fn forget_solver(&mut self);
}
