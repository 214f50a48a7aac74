//! The SQP planner whose QP steps Clarabel solves.

mod backend;
pub mod clarabel_status;
mod iteration;
pub mod observer;
pub mod settings;
pub mod solution;
pub mod sqp;
pub mod step;
mod terminal;
mod tracking;
pub mod two_phase;
mod workspace;

pub use observer::{IterationInfo, RecordingObserver, SqpObserver, StderrObserver};
pub use settings::{QpForm, SqpSettings, SqpSettingsBuilder};
pub use solution::{SqpSolution, SqpStatus, SqpTimings};
pub use sqp::SqpSolver;
pub use step::StepKind;
pub use two_phase::TwoPhaseSolution;
