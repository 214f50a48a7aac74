//! The outcome of a solve: status, iterate, residuals, timings.

use super::settings::QpForm;

/// How a solve ended. Every status comes with the best iterate found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SqpStatus {
    /// KKT conditions met to the tolerances.
    Solved,
    /// Iteration limit reached before convergence.
    MaxIterations,
    /// Wall-clock limit reached before convergence.
    TimeLimit,
    /// A QP step had no feasible point: with linear dynamics the goal cannot be
    /// reached within the horizon under the control bounds.
    Infeasible,
    /// The line search found no sufficient decrease along the QP direction.
    LineSearchFailed,
    /// The QP solver failed numerically, or the cost became non-finite.
    NumericalError,
    /// The obstacle continuation stopped making progress: the MAP path stays
    /// inside an obstacle while the penalty weight grows, its penalty no
    /// longer falling (a local minimum of the penalty, e.g. a path across a
    /// wall that cannot be pulled around its end). Raising the weight on to
    /// its value would only scale the objective until the QP fails; another
    /// start (a global route) is needed. The solution is the last stage's.
    Stalled,
    /// Stopped by its caller (a parallel start made redundant by an earlier
    /// one: [`crate::solver::SqpSettings::parallel_starts`]; such a solve is
    /// dropped, never reported).
    Cancelled,
}

impl SqpStatus {
    /// Every status a solve reports (`Cancelled` solves are dropped, never reported).
    pub const REPORTED: [SqpStatus; 7] = [
        SqpStatus::Solved,
        SqpStatus::MaxIterations,
        SqpStatus::TimeLimit,
        SqpStatus::Infeasible,
        SqpStatus::LineSearchFailed,
        SqpStatus::NumericalError,
        SqpStatus::Stalled,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            SqpStatus::Solved => "solved",
            SqpStatus::MaxIterations => "max_iterations",
            SqpStatus::TimeLimit => "time_limit",
            SqpStatus::Infeasible => "infeasible",
            SqpStatus::LineSearchFailed => "line_search_failed",
            SqpStatus::NumericalError => "numerical_error",
            SqpStatus::Stalled => "stalled",
            SqpStatus::Cancelled => "cancelled",
        }
    }
    pub fn is_success(&self) -> bool {
        matches!(self, SqpStatus::Solved)
    }
}

impl std::fmt::Display for SqpStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Wall-clock seconds spent in each part of a solve.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SqpTimings {
    /// Whole solve.
    pub total: f64,
    /// Building the cost (spread propagation) and the initial rollout.
    pub setup: f64,
    /// Assembling QP matrices.
    pub assembly: f64,
    /// Inside Clarabel (setup and solves).
    pub qp: f64,
    /// Cost, gradient and Hessian evaluations (including the line search).
    pub evaluation: f64,
}

/// Result of [`crate::solver::SqpSolver::solve`].
#[derive(Debug, Clone)]
pub struct SqpSolution {
    pub status: SqpStatus,
    /// Human-readable reason when not solved (empty when solved).
    pub message: String,
    /// u_0..u_{K-1}, flat row-major (K x n_u).
    pub controls: Vec<f64>,
    /// MAP trajectory x_0..x_K, flat row-major ((K+1) x n_x).
    pub states: Vec<f64>,
    pub horizon: usize,
    pub state_dim: usize,
    pub control_dim: usize,
    /// Objective at the returned controls.
    pub cost: f64,
    /// SQP iterations (QP solves).
    pub iterations: usize,
    /// Interior-point iterations summed over all QP solves.
    pub qp_iterations: u32,
    /// QP steps solved by Clarabel.
    pub clarabel_solves: usize,
    /// QP steps whose bound-free solution (Riccati) already met the bounds,
    /// so it is the QP's solution and Clarabel was not needed.
    pub bound_free_solves: usize,
    /// QP steps with active bounds solved by the Riccati interior-point method.
    pub ipm_solves: usize,
    /// Steps taken with the penalties' exact (indefinite) curvature, blended
    /// toward the projection as far as convexity needed: bound-free (Riccati)
    /// ones, and condensed Clarabel ones when a bound was active.
    pub exact_curvature_steps: usize,
    /// KKT stationarity, inf-norm of grad J + C^T lambda + A_c^T z.
    pub kkt_residual: f64,
    /// max(|x_K - goal|_inf, control bound violation).
    pub constraint_violation: f64,
    /// Largest |s^T z| over the bound cones.
    pub complementarity: f64,
    /// Multiplier of the terminal constraint x_K = goal (n_x), for the problem
    /// without its terminal stage (which is constant on x_K = goal; see
    /// `BeliefCost::without_terminal_stage`).
    pub terminal_multiplier: Vec<f64>,
    /// Which QP form was used.
    pub qp_form: QpForm,
    pub timings: SqpTimings,
}

impl SqpSolution {
    /// u_t.
    pub fn control(&self, t: usize) -> &[f64] {
        &self.controls[t * self.control_dim..(t + 1) * self.control_dim]
    }
    /// x_t (t = 0..K).
    pub fn state(&self, t: usize) -> &[f64] {
        &self.states[t * self.state_dim..(t + 1) * self.state_dim]
    }
    /// The plan shifted by one step (u_1..u_{K-1}, u_{K-1} repeated), the warm
    /// start of the next receding-horizon replan; `shrink` drops the last step instead.
    pub fn shifted_controls(&self, shrink: bool) -> Vec<f64> {
        let nu = self.control_dim;
        let mut u = self.controls[nu..].to_vec();
        if !shrink {
            u.extend_from_slice(&self.controls[self.controls.len() - nu..]);
        }
        u
    }
}
