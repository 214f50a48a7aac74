//! State penalties added to the belief cost at every MAP state (the paper's
//! obstacle penalty function is one, [`crate::cost::ObstaclePenalty`]).

use nalgebra::{DMatrix, DVector};

/// A smooth penalty pen(x) >= 0 of the MAP state.
///
/// `penalty` returns the value and writes the gradient and the symmetric
/// Hessian, exact and possibly indefinite: the cost hands the QP the PSD
/// projection of each stage's Hessian (the QP must stay convex where pen is
/// not), and the SQP's bound-free step uses the exact curvature whenever the
/// reduced problem stays convex with it (`SqpSettings::exact_curvature`).
pub trait StatePenalty: Send + Sync + std::fmt::Debug {
    /// n_x.
    fn state_dim(&self) -> usize;
    /// pen(x), with `grad` (n_x) and the symmetric `hess` (n_x x n_x) written.
    fn penalty(&self, x: &DVector<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64;

    /// The penalty to use at a stage whose predicted spread about the MAP is
    /// `sigma` (Sigma_t = Phi_t S Phi_t^T), as a penalty of the MAP state;
    /// `None` (the default): this penalty itself, at the MAP, as the paper does.
    /// [`crate::cost::ObstaclePenalty`] returns the penalty of its obstacles
    /// grown by s Sigma_t when given a covariance scale s > 0 (the berth),
    /// none of them grown over the point `clear` (the goal the plan must
    /// reach, on the components its mask marks) when one is given.
    fn under_covariance(
        &self,
        _sigma: &DMatrix<f64>,
        _clear: Option<(&DVector<f64>, &[bool])>,
    ) -> Option<std::sync::Arc<dyn StatePenalty>> {
        None
    }

    /// The berth's covariance scale s: [`Self::under_covariance`] grows the
    /// penalty by s Sigma_t, so a state keeps about sqrt(s) standard
    /// deviations of the predicted spread from it. 0 (the default): no berth.
    fn berth_scale(&self) -> f64 {
        0.0
    }

    /// The size of the smallest feature this penalty resolves (for an
    /// obstacle penalty, its narrowest covering ellipsoid's smallest
    /// semi-axis): the cost samples each segment between consecutive MAP
    /// states at half this spacing, so that no step can jump over it.
    /// `None` (the default): the penalty is evaluated at the MAP states only.
    fn feature_size(&self) -> Option<f64> {
        None
    }

    /// The value above which the penalty at a segment's interior sample
    /// counts (for an obstacle penalty, its boundary value P_b: a sample
    /// counts only inside a covering ellipsoid). The cost adds
    /// (pen - threshold)^3 / (pen + threshold)^2 / m there, which is zero, with its first two derivatives,
    /// wherever the segment stays clear, so the paper's cost and
    /// its convergence are unchanged for every path that does not cut an obstacle.
    fn segment_threshold(&self) -> f64 {
        1.0
    }

    /// An upper bound of the penalty over the segment from `a` to `b`
    /// (`f64::INFINITY`, the default: none known). Where it is at most the
    /// [`Self::segment_threshold`] no sample of the segment counts, so the
    /// cost skips them: exact, and most segments of a plan are far from
    /// every obstacle.
    fn segment_bound(&self, _a: &DVector<f64>, _b: &DVector<f64>) -> f64 {
        f64::INFINITY
    }

    /// Whether [`Self::segment_bound`] exceeds `threshold` (an implementation
    /// may decide it without the bound's full value).
    fn segment_bound_exceeds(&self, a: &DVector<f64>, b: &DVector<f64>, threshold: f64) -> bool {
        self.segment_bound(a, b) > threshold
    }
}
