//! How one SQP step is computed: the kinds of step, and the order in which
//! the solver tries them.
//!
//! 1. With `bound_screening`, the QP without the bounds by Riccati: first
//!    with the penalties' exact curvature blended toward its PSD projection,
//!    H_psd + tau (H_exact - H_psd) for the largest tau in [`BLEND_TAUS`]
//!    whose every Q_uu is positive definite (when `exact_curvature` and the
//!    curvatures differ), then with the PSD model. A solution strictly inside
//!    the control set is the bounded QP's solution too.
//! 2. When a convex blend's solution leaves the set: that blended QP with the
//!    bounds, condensed, by Clarabel (while such steps keep a long step length).
//! 3. The PSD QP with the bounds, in the settings' form, by Clarabel.

/// The blends of the exact curvature tried, largest first.
pub const BLEND_TAUS: [f64; 4] = [1.0, 0.5, 0.25, 0.1];

/// One step's kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepKind {
    /// Riccati on the PSD model; no bound active.
    BoundFree,
    /// Riccati on the exact-curvature blend `tau`; no bound active.
    BoundFreeExact { tau: f64 },
    /// Clarabel, condensed, on the exact-curvature blend `tau` with the bounds.
    ExactQp { tau: f64 },
    /// Clarabel on the PSD model with the bounds, in the settings' form.
    Qp,
}

impl StepKind {
    /// Whether the step used the exact (indefinite) curvature.
    pub fn uses_exact_curvature(&self) -> bool {
        matches!(self, StepKind::BoundFreeExact { .. } | StepKind::ExactQp { .. })
    }
    /// Whether Clarabel solved the step's QP.
    pub fn uses_clarabel(&self) -> bool {
        matches!(self, StepKind::ExactQp { .. } | StepKind::Qp)
    }
    pub fn name(&self) -> &'static str {
        match self {
            StepKind::BoundFree => "bound-free",
            StepKind::BoundFreeExact { .. } => "bound-free-exact",
            StepKind::ExactQp { .. } => "exact-qp",
            StepKind::Qp => "qp",
        }
    }
}

impl std::fmt::Display for StepKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepKind::BoundFreeExact { tau } | StepKind::ExactQp { tau } => write!(f, "{} (tau {tau})", self.name()),
            _ => f.write_str(self.name()),
        }
    }
}
