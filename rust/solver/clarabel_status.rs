//! One reading of Clarabel's [`SolverStatus`] for the whole crate.
//!
//! Clarabel ends a solve with one of twelve statuses; the planners only need
//! to know which of six outcomes it was. [`ClarabelStatus`] keeps Clarabel's
//! own status (and its name, for messages) beside that classification, so
//! every caller reads a status the same way.

use clarabel::solver::SolverStatus;

/// What a Clarabel status means to a caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StatusClass {
    /// Solved to the requested tolerances.
    Solved,
    /// Solved to Clarabel's reduced tolerances.
    AlmostSolved,
    /// A certificate (full or reduced accuracy) that no point meets the constraints.
    PrimalInfeasible,
    /// A certificate (full or reduced accuracy) that the objective is unbounded below.
    DualInfeasible,
    /// The iteration or time limit ended the solve first.
    LimitReached,
    /// Numerical error, lack of progress, a callback's stop, or no solve run.
    NumericalFailure,
}

impl StatusClass {
    /// True when the solver returned a usable solution (full or reduced accuracy).
    pub fn is_solution(self) -> bool {
        matches!(self, StatusClass::Solved | StatusClass::AlmostSolved)
    }
}

impl From<SolverStatus> for StatusClass {
    fn from(status: SolverStatus) -> Self {
        match status {
            SolverStatus::Solved => StatusClass::Solved,
            SolverStatus::AlmostSolved => StatusClass::AlmostSolved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => StatusClass::PrimalInfeasible,
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => StatusClass::DualInfeasible,
            SolverStatus::MaxIterations | SolverStatus::MaxTime => StatusClass::LimitReached,
            SolverStatus::Unsolved
            | SolverStatus::NumericalError
            | SolverStatus::InsufficientProgress
            | SolverStatus::CallbackTerminated => StatusClass::NumericalFailure,
        }
    }
}

/// A Clarabel status with its classification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClarabelStatus {
    status: SolverStatus,
    class: StatusClass,
}

impl ClarabelStatus {
    /// Classifies `status`.
    pub fn new(status: SolverStatus) -> Self {
        Self { status, class: StatusClass::from(status) }
    }

    /// The classification.
    pub fn class(&self) -> StatusClass {
        self.class
    }

    /// Clarabel's status itself.
    pub fn status(&self) -> SolverStatus {
        self.status
    }

    /// Clarabel's name for the status (as its `Debug` prints it, e.g. "AlmostSolved").
    pub fn name(&self) -> &'static str {
        match self.status {
            SolverStatus::Unsolved => "Unsolved",
            SolverStatus::Solved => "Solved",
            SolverStatus::PrimalInfeasible => "PrimalInfeasible",
            SolverStatus::DualInfeasible => "DualInfeasible",
            SolverStatus::AlmostSolved => "AlmostSolved",
            SolverStatus::AlmostPrimalInfeasible => "AlmostPrimalInfeasible",
            SolverStatus::AlmostDualInfeasible => "AlmostDualInfeasible",
            SolverStatus::MaxIterations => "MaxIterations",
            SolverStatus::MaxTime => "MaxTime",
            SolverStatus::NumericalError => "NumericalError",
            SolverStatus::InsufficientProgress => "InsufficientProgress",
            SolverStatus::CallbackTerminated => "CallbackTerminated",
        }
    }

    /// True when the solver returned a usable solution (full or reduced accuracy).
    pub fn is_solution(&self) -> bool {
        self.class.is_solution()
    }

    /// True for Clarabel's reduced-accuracy statuses (the `Almost...` ones).
    pub fn is_reduced_accuracy(&self) -> bool {
        matches!(self.status, SolverStatus::AlmostSolved | SolverStatus::AlmostPrimalInfeasible | SolverStatus::AlmostDualInfeasible)
    }
}

impl From<SolverStatus> for ClarabelStatus {
    fn from(status: SolverStatus) -> Self {
        Self::new(status)
    }
}

impl std::fmt::Display for ClarabelStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [SolverStatus; 12] = [
        SolverStatus::Unsolved,
        SolverStatus::Solved,
        SolverStatus::PrimalInfeasible,
        SolverStatus::DualInfeasible,
        SolverStatus::AlmostSolved,
        SolverStatus::AlmostPrimalInfeasible,
        SolverStatus::AlmostDualInfeasible,
        SolverStatus::MaxIterations,
        SolverStatus::MaxTime,
        SolverStatus::NumericalError,
        SolverStatus::InsufficientProgress,
        SolverStatus::CallbackTerminated,
    ];

    #[test]
    fn every_status_is_classified_and_keeps_clarabels_name() {
        let classes: Vec<StatusClass> = ALL.iter().map(|&s| ClarabelStatus::new(s).class()).collect();
        use StatusClass::*;
        let expected = [
            NumericalFailure,
            Solved,
            PrimalInfeasible,
            DualInfeasible,
            AlmostSolved,
            PrimalInfeasible,
            DualInfeasible,
            LimitReached,
            LimitReached,
            NumericalFailure,
            NumericalFailure,
            NumericalFailure,
        ];
        assert_eq!(classes, expected);
        for s in ALL {
            let c = ClarabelStatus::from(s);
            assert_eq!(c.name(), format!("{s:?}"), "the name is Clarabel's");
            assert_eq!(c.to_string(), c.name());
            assert_eq!(c.status(), s);
            assert_eq!(c.is_reduced_accuracy(), c.name().starts_with("Almost"));
            assert_eq!(c.is_solution(), matches!(s, SolverStatus::Solved | SolverStatus::AlmostSolved));
        }
    }
}
