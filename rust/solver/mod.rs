//! The SQP planner whose QP steps Clarabel solves.

pub mod clarabel_status;
mod qp;
mod riccati;
pub mod settings;
pub mod solution;
pub mod sqp;
pub mod two_phase;

pub use settings::{QpForm, SqpSettings, SqpSettingsBuilder};
pub use solution::{SqpSolution, SqpStatus, SqpTimings};
pub use sqp::SqpSolver;
pub use two_phase::TwoPhaseSolution;
