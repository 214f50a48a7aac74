//! Errors: what was wrong with the input. The outcome of a solve that was
//! started with valid input is a [`crate::solver::SqpStatus`], never an error.

use thiserror::Error;

/// Bad input to any part of the crate. Each variant names the offending
/// quantity so that a caller (or the Python layer, which maps every variant to
/// `ValueError`) can tell the user what to fix.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BeliefPlanError {
    /// A particle set with no particles.
    #[error("empty particle set: a belief needs at least one particle")]
    EmptyBelief,

    /// A vector or matrix of the wrong size.
    #[error("{what} has the wrong shape: expected {expected}, got {found}")]
    Shape { what: String, expected: String, found: String },

    /// NaN or infinity where a finite number is needed.
    #[error("{what} contains a non-finite value (NaN or infinity) at index {index}")]
    NonFinite { what: String, index: usize },

    /// A negative importance weight.
    #[error("weights must be non-negative: weight {index} is {value}")]
    NegativeWeight { index: usize, value: f64 },

    /// All weights are zero (or the log-weights are all -inf).
    #[error("weights sum to zero: at least one particle needs positive weight")]
    ZeroTotalWeight,

    /// A planning horizon below one step.
    #[error("horizon must be at least 1 step, got {0}")]
    InvalidHorizon(usize),

    /// A parameter outside its valid range.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter { name: String, value: String, reason: String },

    /// The goal cannot be reached in the horizon with the control bound
    /// (proved before solving, from the model's reach bound).
    #[error(
        "goal unreachable: it is {distance:.6} away from the start but {horizon} steps with \
         |u| <= {u_max} can move at most {reach:.6}; raise the horizon or the control bound"
    )]
    GoalUnreachable { distance: f64, reach: f64, horizon: usize, u_max: f64 },

    /// The goal is farther from the start than the dynamics can move in the
    /// horizon with every control inside its box.
    #[error(
        "goal unreachable: it is {distance:.6} away from the start but {horizon} steps with the controls \
         in [{lower:?}, {upper:?}] can move at most {reach:.6}; raise the horizon or the control bounds"
    )]
    GoalUnreachableInBox { distance: f64, reach: f64, horizon: usize, lower: Vec<f64>, upper: Vec<f64> },

    /// Every particle gives the observation zero likelihood (or the update
    /// would produce non-finite weights): the belief is left as it was.
    #[error("particle depletion: {0}; the belief was left unchanged (more particles, roughening, or a wider noise model help)")]
    ParticleDepletion(String),

    /// The QP backend refused the problem data (should not happen for valid
    /// input; reported rather than panicking).
    #[error("QP solver setup failed: {0}")]
    QpSetup(String),

    /// No collision-free route joins the start and the goal (global start).
    #[error("{0}")]
    NoRoute(String),

    /// A buffer could not be allocated (the system refused the memory): the
    /// operation is abandoned, nothing is changed, the process goes on.
    #[error("out of memory: could not allocate {bytes} bytes ({:.2} GB) for {what}", *bytes as f64 / 1e9)]
    OutOfMemory { what: String, bytes: usize },

    /// A route's start or goal is not in the free space.
    #[error("the {what} ({x}, {y}) is not free: obstacle {obstacle}: {reason}")]
    NotFree { what: String, x: f64, y: f64, obstacle: usize, reason: String },
}

/// Crate-wide result alias.
pub type Result<T> = std::result::Result<T, BeliefPlanError>;

impl BeliefPlanError {
    pub(crate) fn shape(what: impl Into<String>, expected: impl ToString, found: impl ToString) -> Self {
        Self::Shape { what: what.into(), expected: expected.to_string(), found: found.to_string() }
    }

    pub(crate) fn param(name: impl Into<String>, value: impl ToString, reason: impl Into<String>) -> Self {
        Self::InvalidParameter { name: name.into(), value: value.to_string(), reason: reason.into() }
    }
}

/// Checks that every value is finite; names `what` and the first bad index.
pub(crate) fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(BeliefPlanError::NonFinite { what: what.to_string(), index }),
        None => Ok(()),
    }
}

/// An empty vector with room for `n` elements, or [`BeliefPlanError::OutOfMemory`]
/// naming `what` when the allocation fails (instead of aborting the process).
pub(crate) fn try_with_capacity<T>(what: &str, n: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| BeliefPlanError::OutOfMemory { what: what.to_string(), bytes: n.saturating_mul(std::mem::size_of::<T>()) })?;
    Ok(v)
}

/// `n` copies of `value`, allocated fallibly (see [`try_with_capacity`]).
pub(crate) fn try_filled<T: Clone>(what: &str, n: usize, value: T) -> Result<Vec<T>> {
    let mut v = try_with_capacity(what, n)?;
    v.resize(n, value);
    Ok(v)
}

/// A copy of `values`, allocated fallibly (see [`try_with_capacity`]).
#[cfg_attr(not(feature = "python"), allow(dead_code))]
pub(crate) fn try_copy<T: Clone>(what: &str, values: &[T]) -> Result<Vec<T>> {
    let mut v = try_with_capacity(what, values.len())?;
    v.extend_from_slice(values);
    Ok(v)
}

/// Checks a length.
pub(crate) fn check_len(what: &str, expected: usize, found: usize) -> Result<()> {
    if expected == found {
        Ok(())
    } else {
        Err(BeliefPlanError::shape(what, format!("length {expected}"), format!("length {found}")))
    }
}
