//! Per-iteration information of the SQP, handed to an observer (as argmin's
//! observers are) instead of being printed by the iteration itself.

use super::step::StepKind;

/// What one SQP iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationInfo {
    pub iteration: usize,
    /// Objective at the new iterate, the terminal stage included (as the
    /// solution's `cost` reports it).
    pub cost: f64,
    /// Stationarity, feasibility |x_K - goal|_inf and complementarity at the new iterate.
    pub kkt: f64,
    pub feasibility: f64,
    pub complementarity: f64,
    /// |u_new - u_old|_inf and the line search's step length (2, 4 or 8: the
    /// projected search's trial P(u + a d), corrected onto the terminal constraint).
    pub step: f64,
    pub alpha: f64,
    /// How the step's QP was posed and solved.
    pub kind: StepKind,
    /// Interior-point iterations of the step's QP (0 when bound-free).
    pub qp_iterations: u32,
    /// The Levenberg-Marquardt damping mu of the step's QP (0: undamped;
    /// `SqpSettings::damping`).
    pub damping: f64,
}

/// Receives every iteration of a solve (Send + Sync: a solver may move between
/// threads and be shared behind a lock, as the Python bindings do).
pub trait SqpObserver: Send + Sync {
    fn observe(&mut self, info: &IterationInfo);
}

/// Prints one line per iteration to standard error (`SqpSettings::verbose`).
#[derive(Debug, Clone, Copy, Default)]
pub struct StderrObserver;

impl SqpObserver for StderrObserver {
    fn observe(&mut self, i: &IterationInfo) {
        eprintln!(
            "sqp {:3}  cost {:.10e}  kkt {:.2e}  feas {:.2e}  comp {:.2e}  step {:.2e}  alpha {:.3}  {}  qp_it {}  mu {:.1e}",
            i.iteration, i.cost, i.kkt, i.feasibility, i.complementarity, i.step, i.alpha, i.kind, i.qp_iterations, i.damping
        );
    }
}

/// Collects the iterations (for tests and for callers that inspect a solve's history).
#[derive(Debug, Clone, Default)]
pub struct RecordingObserver {
    pub iterations: Vec<IterationInfo>,
}

impl SqpObserver for RecordingObserver {
    fn observe(&mut self, info: &IterationInfo) {
        self.iterations.push(*info);
    }
}
