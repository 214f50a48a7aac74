//! The paper's obstacle penalty function (OPF): ellipsoids cover the
//! obstacles and f(x) = max_i M_i exp(-(x - c_i)^T A_i (x - c_i)) joins the
//! cost at every MAP state, without adding a variable.
//!
//! The paper's form is axis-aligned, A_i = diag(alpha_i); [`ObstaclePenalty`]
//! also takes rotated ellipsoids (any positive definite A_i). Parameters from
//! what a user knows ([`ObstaclePenalty::add_from_geometry`]): centre,
//! semi-axes, axes directions and a safety margin delta. With
//! A = kappa R diag(1 / a_j^2) R^T and M = P_b e^kappa the penalty is P_b on
//! the ellipsoid's boundary and at most eps everywhere outside the ellipsoid
//! inflated by delta, for kappa = ln(P_b / eps) / (r^2 - 1), r = min_j (a_j + delta) / a_j.
//!
//! The penalty is not convex; its exact Hessian f (4 A d d^T A - 2 A)
//! (d = x - c) is returned as it is. The cost projects each stage's Hessian
//! onto the PSD cone for the QP (which must stay convex); the SQP's
//! bound-free step uses the exact curvature when the reduced problem stays
//! convex with it (Newton's local rate where the projection gave a linear
//! one), and the line search judges the true function.

use nalgebra::{DMatrix, DVector};

use super::box_grid::BoxGrid;
use super::penalty::StatePenalty;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::dynamics::{check_pd, check_psd};

/// One ellipsoid's penalty M exp(-(x - c)^T A (x - c)), stored as ln M.
#[derive(Debug, Clone)]
pub struct PenaltyEllipsoid {
    pub center: DVector<f64>,
    pub shape: DMatrix<f64>,
    pub log_scale: f64,
    /// The exponent on the covered boundary, (x - c)^T A (x - c) = kappa
    /// there: A = kappa E^{-1} for the covering ellipsoid {d^T E^{-1} d <= 1}
    /// (1 for an ellipsoid given by its shape, whose boundary is at M / e).
    pub kappa: f64,
}

impl PenaltyEllipsoid {
    /// The axis-aligned box (lo, hi per coordinate, appended to `out`)
    /// outside which the term is negligible (q >= ln M - [`NEGLIGIBLE_LOG`]):
    /// the box of that level set, c_i -+ sqrt(L (A^{-1})_ii); unbounded when
    /// A is not invertible.
    /// Coordinates A does not weigh at all (a zero row: an infinite semi-axis,
    /// a heading beside the position) are unbounded and left out of the inverse.
    fn push_box(&self, out: &mut Vec<f64>) {
        let level = (self.log_scale - NEGLIGIBLE_LOG).max(0.0);
        let n = self.center.len();
        let used: Vec<usize> = (0..n).filter(|&i| (0..n).any(|j| self.shape[(i, j)] != 0.0)).collect();
        let sub = DMatrix::from_fn(used.len(), used.len(), |a, b| self.shape[(used[a], used[b])]);
        let inv = if used.is_empty() { None } else { sub.cholesky().map(|c| c.inverse()) };
        let reach = |i: usize| match (used.iter().position(|&u| u == i), inv.as_ref()) {
            (Some(k), Some(m)) => (level * m[(k, k)].max(0.0)).sqrt(),
            _ => f64::INFINITY,
        };
        out.extend((0..n).map(|i| self.center[i] - reach(i)));
        out.extend((0..n).map(|i| self.center[i] + reach(i)));
    }
}

/// How the ellipsoids' penalties combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Combination {
    /// The paper's max_i: not differentiable where two ellipsoids tie
    /// (along a wall covered by overlapping ellipses), which stalls line searches.
    Max,
    /// sum_i: smooth everywhere and at least the max (as conservative). The default.
    #[default]
    Sum,
}

/// The obstacle penalty over its ellipsoids.
#[derive(Debug, Clone, Default)]
pub struct ObstaclePenalty {
    dim: usize,
    ellipsoids: Vec<PenaltyEllipsoid>,
    /// Each ellipsoid's box of non-negligible values, contiguous (lo then hi,
    /// 2 n_x values per ellipsoid; [`PenaltyEllipsoid::push_box`]).
    boxes: Vec<f64>,
    /// The boxes bucketed in the plane of coordinates 0 and 1, built on first
    /// use (none below [`GRID_MIN_ELLIPSOIDS`] ellipsoids or in one dimension).
    grid: std::sync::OnceLock<Option<BoxGrid>>,
    combination: Combination,
    covariance_scale: f64,
    /// The smallest semi-axis of a covering ellipsoid (from its geometry), or
    /// for ellipsoids given by their shape the e-folding length 1/sqrt(lambda_max(A)).
    min_feature: f64,
    /// The smallest penalty on a covering ellipsoid's boundary (P_b from its
    /// geometry; M / e for an ellipsoid given by its shape).
    min_boundary: f64,
    /// The smallest margin value (the penalty at a covering's margin, the
    /// level its author calls negligible); infinite when no covering was
    /// given by its geometry.
    min_margin: f64,
}

impl ObstaclePenalty {
    /// An empty penalty over n_x-dimensional states (value 0 until ellipsoids are added).
    pub fn new(dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(BeliefPlanError::param("obstacle penalty dimension", 0, "must be >= 1"));
        }
        Ok(Self {
            dim,
            ellipsoids: Vec::new(),
            boxes: Vec::new(),
            grid: std::sync::OnceLock::new(),
            combination: Combination::default(),
            covariance_scale: 0.0,
            min_feature: f64::INFINITY,
            min_boundary: f64::INFINITY,
            min_margin: f64::INFINITY,
        })
    }

    fn push(&mut self, e: PenaltyEllipsoid) {
        e.push_box(&mut self.boxes);
        self.ellipsoids.push(e);
        self.grid = std::sync::OnceLock::new();
    }

    fn grid(&self) -> Option<&BoxGrid> {
        self.grid
            .get_or_init(|| {
                let n = self.dim;
                (n >= 2 && self.ellipsoids.len() >= GRID_MIN_ELLIPSOIDS).then(|| {
                    BoxGrid::build(self.ellipsoids.len(), |i| {
                        let b = &self.boxes[2 * n * i..2 * n * (i + 1)];
                        ([b[0], b[1]], [b[n], b[n + 1]])
                    })
                })
            })
            .as_ref()
    }

    /// Calls `f(i)` for every ellipsoid i whose box meets the box from `lo`
    /// to `hi` (all coordinates), through the grid when there is one, until
    /// `f` returns true; returns whether it did.
    fn any_near(&self, lo: &[f64], hi: &[f64], mut f: impl FnMut(usize) -> bool) -> bool {
        match self.grid() {
            Some(g) => g.any([lo[0], lo[1]], [hi[0], hi[1]], |i| self.reaches(i, lo, hi) && f(i)),
            None => (0..self.ellipsoids.len()).any(|i| self.reaches(i, lo, hi) && f(i)),
        }
    }

    /// Whether ellipsoid `i`'s box meets the box from `lo` to `hi`.
    #[inline]
    fn reaches(&self, i: usize, lo: &[f64], hi: &[f64]) -> bool {
        let n = lo.len();
        let b = &self.boxes[2 * n * i..2 * n * (i + 1)];
        (0..n).all(|j| lo[j] <= b[n + j] && hi[j] >= b[j])
    }

    /// A berth that grows with the belief's spread: at a stage with predicted
    /// spread Sigma_t about the MAP the planner uses the penalty of the
    /// obstacles grown by s Sigma_t ([`Self::grown_by`]): every covering
    /// ellipsoid grown by sqrt(s) standard deviations of the spread in every
    /// direction, whatever its size and sharpness. `s = 0` (the default) is
    /// the paper's MAP penalty; `s = 4` keeps the MAP's two-sigma ellipsoid
    /// off the coverings. The plan then keeps a clearance that grows with the
    /// uncertainty, so the true state (not only the estimate) stays out of the
    /// obstacles. (The penalty's expectation under N(x_map, s Sigma_t),
    /// [`Self::expected_under`], grows each ellipsoid by sqrt(2 kappa s) standard deviations
    /// instead: 2 to 13 on one map's coverings, large obstacles' far more than
    /// thin walls', and its value in a narrow gap 1e5 to 1e13.)
    pub fn with_covariance_scale(mut self, s: f64) -> Result<Self> {
        if !(s >= 0.0 && s.is_finite()) {
            return Err(BeliefPlanError::param("obstacle covariance scale", s, "must be finite and >= 0"));
        }
        self.covariance_scale = s;
        Ok(self)
    }

    pub fn covariance_scale(&self) -> f64 {
        self.covariance_scale
    }

    /// A penalty with this one's settings and no ellipsoids yet (the berth's
    /// own scale 0), for the ellipsoids transformed by the spread `c`, once
    /// `c` is checked: n_x x n_x, finite, positive semi-definite (`what` names it).
    fn empty_for_spread(&self, what: &str, c: &DMatrix<f64>) -> Result<Self> {
        let n = self.dim;
        if c.nrows() != n || c.ncols() != n {
            return Err(BeliefPlanError::shape(what, format!("{n}x{n}"), format!("{}x{}", c.nrows(), c.ncols())));
        }
        check_finite(what, c.as_slice())?;
        check_psd(what, c)?;
        Ok(Self {
            dim: n,
            ellipsoids: Vec::with_capacity(self.ellipsoids.len()),
            boxes: Vec::with_capacity(self.boxes.len()),
            grid: std::sync::OnceLock::new(),
            combination: self.combination,
            covariance_scale: 0.0,
            min_feature: self.min_feature,
            min_boundary: self.min_boundary,
            min_margin: self.min_margin,
        })
    }

    /// The penalty's expectation under x ~ N(m, C) as a penalty of m:
    /// E[M e^{-(x-c)^T A (x-c)}] = M det(I + 2 A C)^{-1/2} e^{-(m-c)^T A' (m-c)},
    /// A' = (I + 2 A C)^{-1} A = (A^{-1} + 2 C)^{-1}: each ellipsoid widens by
    /// the spread and its peak drops. Exact for the sum; for the max, the max
    /// of the expectations.
    pub fn expected_under(&self, c: &DMatrix<f64>) -> Result<Self> {
        // One PSD test of the spread; each A' = (A^{-1} + 2 C)^{-1} is then PSD
        // (singular where A is: a coordinate A does not weigh stays unweighed).
        let mut out = self.empty_for_spread("covariance", c)?;
        let n = self.dim;
        let mut m = DMatrix::<f64>::zeros(n, n);
        for e in &self.ellipsoids {
            // m = I + 2 A C.
            m.gemm(2.0, &e.shape, c, 0.0);
            for i in 0..n {
                m[(i, i)] += 1.0;
            }
            let lu = m.clone().lu();
            let det = lu.determinant();
            let shape = lu
                .solve(&e.shape)
                .ok_or_else(|| BeliefPlanError::param("covariance", "I + 2 A C singular", "must be positive semi-definite"))?;
            let shape = 0.5 * (&shape + shape.transpose());
            if !(det > 0.0 && det.is_finite()) || shape.iter().any(|v| !v.is_finite()) {
                return Err(BeliefPlanError::param("covariance", "I + 2 A C not positive", "must be positive semi-definite"));
            }
            let log_scale = e.log_scale - 0.5 * det.ln();
            out.push(PenaltyEllipsoid { center: e.center.clone(), shape, log_scale, kappa: e.kappa - 0.5 * det.ln() });
        }
        Ok(out)
    }

    /// The penalty of the obstacles grown by a spread `c` (a covariance):
    /// each covering ellipsoid {d^T E^{-1} d <= 1} becomes the ellipsoid
    /// E' = (1 + 1/p) E + (1 + p) C that contains its Minkowski sum with the
    /// ellipsoid {d^T C^{-1} d <= 1}, with 1/p^2 = tr(E^{-1} C) / n_E (n_E
    /// the axes E bounds; exact for a circle and an isotropic C), and keeps its
    /// kappa and peak: the penalty is P_b on the grown boundary, and the
    /// margin beyond it stays the covering's. With C = k^2 Sigma a MAP state
    /// on the grown boundary has its k-sigma ellipsoid touching the obstacle's
    /// covering. An axis E leaves unbounded (a heading) stays unweighed.
    pub fn grown_by(&self, c: &DMatrix<f64>) -> Result<Self> {
        self.grown_clear_of(c, None)
    }

    /// [`Self::grown_by`], but no grown covering raises the penalty at the
    /// point `clear` (its entries where the mask is true; the goal, which the
    /// plan must reach) above the larger of the ungrown covering's value there
    /// and the margin value (the negligible level; P_b when no covering was
    /// given by its geometry): a covering the full spread would grow over it
    /// is grown by the largest fraction of the spread that keeps that bound. A covering that
    /// weighs a component outside the mask is grown in full (the point is no
    /// point there: the plan can leave along that component).
    pub fn grown_clear_of(&self, c: &DMatrix<f64>, clear: Option<(&DVector<f64>, &[bool])>) -> Result<Self> {
        let mut out = self.empty_for_spread("spread", c)?;
        let n = self.dim;
        for e in &self.ellipsoids {
            let Some(grown) = Self::grown_shape(e, c, 1.0)? else {
                out.push(e.clone());
                continue;
            };
            let limit = clear.and_then(|(point, mask)| {
                // Only a covering over the masked components holds a point of them.
                let weighs_free = (0..n).any(|i| !mask[i] && (0..n).any(|j| e.shape[(i, j)] != 0.0));
                (!weighs_free).then(|| {
                    let mut d = point - &e.center;
                    (0..n).filter(|&i| !mask[i]).for_each(|i| d[i] = 0.0);
                    d
                })
            });
            // The exponent the point's penalty M exp(-q) must keep: q at the
            // margin value, or the ungrown covering's own where that is lower.
            let level = if self.min_margin.is_finite() { e.log_scale - self.min_margin.ln() } else { e.kappa };
            let shape = match limit {
                Some(d) => {
                    let (q0, q1) = (d.dot(&(&e.shape * &d)), d.dot(&(&grown * &d)));
                    if q1 >= level.min(q0) {
                        grown
                    } else if q0 <= level {
                        // The point is within the ungrown covering's margin: no growth.
                        e.shape.clone()
                    } else {
                        // d^T A'(lambda C) d falls as lambda grows: bisect for
                        // the largest fraction that keeps it at the level.
                        let (mut lo, mut hi) = (0.0f64, 1.0f64);
                        let mut best = e.shape.clone();
                        for _ in 0..40 {
                            let mid = 0.5 * (lo + hi);
                            match Self::grown_shape(e, c, mid)? {
                                Some(a) if d.dot(&(&a * &d)) >= level => {
                                    lo = mid;
                                    best = a;
                                }
                                _ => hi = mid,
                            }
                        }
                        best
                    }
                }
                _ => grown,
            };
            out.push(PenaltyEllipsoid { center: e.center.clone(), shape, log_scale: e.log_scale, kappa: e.kappa });
        }
        Ok(out)
    }

    /// The shape A' of `e` grown by `fraction` of the spread `c` (see
    /// [`Self::grown_by`]); `None` when the spread adds nothing to it.
    fn grown_shape(e: &PenaltyEllipsoid, c: &DMatrix<f64>, fraction: f64) -> Result<Option<DMatrix<f64>>> {
        let n = c.nrows();
        // E^{-1} = A / kappa; n_E = the rows A weighs.
        let ac = &e.shape * c * fraction;
        let bounded = (0..n).filter(|&i| (0..n).any(|j| e.shape[(i, j)] != 0.0)).count().max(1);
        let ratio = (ac.trace() / e.kappa / bounded as f64).max(0.0);
        if !(ratio > 0.0) {
            return Ok(None);
        }
        // p = (size of E / size of C)^(1/2) per axis: exact for circles.
        let p = 1.0 / ratio.sqrt();
        let (alpha, beta) = (1.0 + 1.0 / p, 1.0 + p);
        // A' = kappa E'^{-1} = (1 / alpha) (I + beta / (alpha kappa) A C)^{-1} A.
        let mut m = ac * (beta / (alpha * e.kappa));
        for i in 0..n {
            m[(i, i)] += 1.0;
        }
        let shape =
            m.lu().solve(&e.shape).ok_or_else(|| BeliefPlanError::param("spread", "I + A C singular", "must be positive semi-definite"))?
                / alpha;
        let shape = 0.5 * (&shape + shape.transpose());
        if shape.iter().any(|v| !v.is_finite()) {
            return Err(BeliefPlanError::param("spread", "the grown shape is not finite", "must be positive semi-definite"));
        }
        Ok(Some(shape))
    }

    /// Chooses max (the paper) or sum (smooth; the default).
    pub fn with_combination(mut self, combination: Combination) -> Self {
        self.combination = combination;
        self
    }

    pub fn combination(&self) -> Combination {
        self.combination
    }

    pub fn ellipsoids(&self) -> &[PenaltyEllipsoid] {
        &self.ellipsoids
    }

    /// M exp(-(x - c)^T A (x - c)) with A symmetric positive definite, M > 0.
    pub fn add_ellipsoid(&mut self, center: DVector<f64>, shape: DMatrix<f64>, scale: f64) -> Result<()> {
        check_len("obstacle centre", self.dim, center.len())?;
        check_finite("obstacle centre", center.as_slice())?;
        if shape.nrows() != self.dim || shape.ncols() != self.dim {
            return Err(BeliefPlanError::shape(
                "obstacle shape matrix",
                format!("{0}x{0}", self.dim),
                format!("{}x{}", shape.nrows(), shape.ncols()),
            ));
        }
        check_finite("obstacle shape matrix", shape.as_slice())?;
        check_pd("obstacle shape matrix", &shape)?;
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(BeliefPlanError::param("obstacle penalty scale M", scale, "must be finite and > 0"));
        }
        let lambda_max = shape.symmetric_eigenvalues().max();
        self.min_feature = self.min_feature.min(1.0 / lambda_max.sqrt());
        self.min_boundary = self.min_boundary.min(scale / std::f64::consts::E);
        self.push(PenaltyEllipsoid { center, shape, log_scale: scale.ln(), kappa: 1.0 });
        Ok(())
    }

    /// The paper's axis-aligned form M exp(-sum_j alpha_j (x_j - c_j)^2), alpha_j > 0.
    pub fn add_axis_aligned(&mut self, center: DVector<f64>, alpha: &[f64], scale: f64) -> Result<()> {
        check_len("obstacle alpha", self.dim, alpha.len())?;
        if let Some((j, &a)) = alpha.iter().enumerate().find(|(_, &a)| !(a > 0.0 && a.is_finite())) {
            return Err(BeliefPlanError::param(format!("obstacle alpha[{j}]"), a, "must be finite and > 0"));
        }
        self.add_ellipsoid(center, DMatrix::from_diagonal(&DVector::from_column_slice(alpha)), scale)
    }

    /// An ellipsoid from its geometry: `semi_axes` a_j > 0 along the columns
    /// of `axes` (orthonormal; `None` for the coordinate axes), a safety
    /// `margin` delta > 0, the penalty `boundary_value` P_b on the ellipsoid
    /// and at most `margin_value` eps (0 < eps < P_b) outside the inflated one.
    pub fn add_from_geometry(
        &mut self,
        center: DVector<f64>,
        semi_axes: &[f64],
        axes: Option<DMatrix<f64>>,
        margin: f64,
        boundary_value: f64,
        margin_value: f64,
    ) -> Result<()> {
        let n = self.dim;
        check_len("obstacle semi-axes", n, semi_axes.len())?;
        // An infinite semi-axis: the penalty does not depend on that direction
        // (a heading beside the position); at least one must be finite.
        if let Some((j, &a)) = semi_axes.iter().enumerate().find(|(_, &a)| !(a > 0.0)) {
            return Err(BeliefPlanError::param(format!("obstacle semi-axis {j}"), a, "must be > 0 (infinite: unbounded along it)"));
        }
        if !semi_axes.iter().any(|a| a.is_finite()) {
            return Err(BeliefPlanError::param("obstacle semi-axes", "all infinite", "at least one must be finite"));
        }
        if !(margin > 0.0 && margin.is_finite()) {
            return Err(BeliefPlanError::param("obstacle margin", margin, "must be finite and > 0"));
        }
        if !(margin_value > 0.0 && boundary_value > margin_value && boundary_value.is_finite()) {
            return Err(BeliefPlanError::param(
                "obstacle penalty values",
                format!("boundary {boundary_value}, margin {margin_value}"),
                "need 0 < margin value < boundary value",
            ));
        }
        let r = axes.unwrap_or_else(|| DMatrix::identity(n, n));
        if r.nrows() != n || r.ncols() != n {
            return Err(BeliefPlanError::shape("obstacle axes", format!("{n}x{n}"), format!("{}x{}", r.nrows(), r.ncols())));
        }
        check_finite("obstacle axes", r.as_slice())?;
        if (r.transpose() * &r - DMatrix::identity(n, n)).amax() > 1e-9 {
            return Err(BeliefPlanError::param("obstacle axes", "R^T R != I", "the axes must be orthonormal columns"));
        }
        let ratio = semi_axes.iter().filter(|a| a.is_finite()).map(|a| (a + margin) / a).fold(f64::INFINITY, f64::min);
        let kappa = (boundary_value / margin_value).ln() / (ratio * ratio - 1.0);
        let inv_sq = DVector::from_iterator(n, semi_axes.iter().map(|a| if a.is_finite() { kappa / (a * a) } else { 0.0 }));
        let shape = &r * DMatrix::from_diagonal(&inv_sq) * r.transpose();
        let shape = 0.5 * (&shape + shape.transpose());
        check_finite("obstacle centre", center.as_slice())?;
        check_len("obstacle centre", n, center.len())?;
        self.min_feature = self.min_feature.min(semi_axes.iter().copied().filter(|a| a.is_finite()).fold(f64::INFINITY, f64::min));
        self.min_boundary = self.min_boundary.min(boundary_value);
        self.min_margin = self.min_margin.min(margin_value);
        self.push(PenaltyEllipsoid { center, shape, log_scale: boundary_value.ln() + kappa, kappa });
        Ok(())
    }

    /// (index, log of its penalty) of the ellipsoid with the largest penalty at x.
    fn active(&self, x: &DVector<f64>) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (i, e) in self.ellipsoids.iter().enumerate() {
            let lv = e.log_scale - Self::quadratic(e, x);
            if best.is_none_or(|(_, b)| lv > b) {
                best = Some((i, lv));
            }
        }
        best
    }

    /// f(x).
    pub fn value(&self, x: &DVector<f64>) -> f64 {
        match self.combination {
            Combination::Max => self.active(x).map_or(0.0, |(_, lv)| lv.exp()),
            Combination::Sum => self.ellipsoids.iter().map(|e| (e.log_scale - Self::quadratic(e, x)).exp()).sum(),
        }
    }

    /// f at each row of `points` (M rows of n_x, row-major): the plots' penalty field in one call.
    pub fn values(&self, points: &[f64], dim: usize) -> Result<Vec<f64>> {
        let n = self.state_dim();
        if dim != n || !points.len().is_multiple_of(n) {
            return Err(BeliefPlanError::shape("penalty points", format!("(M, {n})"), format!("{} values in rows of {dim}", points.len())));
        }
        let mut x = DVector::zeros(n);
        Ok(points
            .chunks_exact(n)
            .map(|p| {
                x.copy_from_slice(p);
                self.value(&x)
            })
            .collect())
    }

    /// (x - c)^T A (x - c), without allocating.
    fn quadratic(e: &PenaltyEllipsoid, x: &DVector<f64>) -> f64 {
        let n = x.len();
        let mut q = 0.0;
        for j in 0..n {
            let dj = x[j] - e.center[j];
            let mut adj = 0.0;
            for i in 0..n {
                adj += e.shape[(j, i)] * (x[i] - e.center[i]);
            }
            q += dj * adj;
        }
        q
    }

    /// Adds w f_e(x) times (gradient, exact Hessian) of one ellipsoid's
    /// exponent to `grad`, `hess`: grad -= 2 f A d, hess += f (4 A d d^T A - 2 A).
    fn accumulate(e: &PenaltyEllipsoid, x: &DVector<f64>, f: f64, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) {
        let n = x.len();
        // A d, on the stack for the usual small state dimensions.
        let mut stack = [0.0f64; 16];
        let mut heap = Vec::new();
        let ad: &mut [f64] = if n <= 16 {
            &mut stack[..n]
        } else {
            heap.resize(n, 0.0);
            &mut heap
        };
        for (i, adi) in ad.iter_mut().enumerate() {
            let mut v = 0.0;
            for j in 0..n {
                v += e.shape[(i, j)] * (x[j] - e.center[j]);
            }
            *adi = v;
        }
        for i in 0..n {
            grad[i] -= 2.0 * f * ad[i];
            for j in 0..n {
                hess[(i, j)] += f * (4.0 * ad[i] * ad[j] - 2.0 * e.shape[(i, j)]);
            }
        }
    }
}

impl ObstaclePenalty {
    /// min over s in [0, 1] of (p(s) - c)^T A (p(s) - c), p(s) = a + s (b - a).
    fn segment_min_quadratic(e: &PenaltyEllipsoid, a: &DVector<f64>, b: &DVector<f64>) -> f64 {
        let n = a.len();
        // q(s) = q0 + 2 s l + s^2 h with r = a - c, d = b - a: q0 = r'Ar, l = d'Ar, h = d'Ad.
        let (mut q0, mut l, mut h) = (0.0, 0.0, 0.0);
        for j in 0..n {
            let (rj, dj) = (a[j] - e.center[j], b[j] - a[j]);
            let (mut ar, mut ad) = (0.0, 0.0);
            for i in 0..n {
                ar += e.shape[(j, i)] * (a[i] - e.center[i]);
                ad += e.shape[(j, i)] * (b[i] - a[i]);
            }
            q0 += rj * ar;
            l += dj * ar;
            h += dj * ad;
        }
        let s = if h > 0.0 { (-l / h).clamp(0.0, 1.0) } else { 0.0 };
        (q0 + 2.0 * s * l + s * s * h).max(0.0)
    }
}

/// Ellipsoids from which on the penalty buckets their boxes in a grid.
const GRID_MIN_ELLIPSOIDS: usize = 8;

/// Below this log-penalty a term of the cost's penalty is skipped: e^-46 ~
/// 1e-20, against a belief cost of order 1e-2 and more and a margin value of
/// 1e-6, below the round-off of the cost, its gradient (the stiffest ellipse
/// multiplies it by |2 A d|, at most ~1e4 on the built-in and generated
/// maps) and its Hessian. Most ellipses of a large map are that far from
/// most states, and their exponential and derivatives are then not computed
/// (`value` still sums every term).
const NEGLIGIBLE_LOG: f64 = -46.0;

impl StatePenalty for ObstaclePenalty {
    fn state_dim(&self) -> usize {
        self.dim
    }
    /// Each ellipsoid's peak along the segment, M e^{-min_s q(s)} in closed
    /// form; their sum (or max) bounds the penalty at every point of it.
    fn segment_bound(&self, a: &DVector<f64>, b: &DVector<f64>) -> f64 {
        let peaks = self.ellipsoids.iter().map(|e| (e.log_scale - Self::segment_min_quadratic(e, a, b)).exp());
        match self.combination {
            Combination::Sum => peaks.sum(),
            Combination::Max => peaks.fold(0.0, f64::max),
        }
    }
    /// In the log domain: the largest peak log(M) - min_s q(s) decides unless
    /// it lies within log(count) below log(threshold) (sum) ; only then are
    /// the peaks exponentiated and summed. Most segments are decided without
    /// an exponential.
    fn segment_bound_exceeds(&self, a: &DVector<f64>, b: &DVector<f64>, threshold: f64) -> bool {
        if self.ellipsoids.is_empty() {
            return 0.0 > threshold;
        }
        if !(threshold > 0.0) {
            return self.segment_bound(a, b) > threshold;
        }
        let log_t = threshold.ln();
        let mut top = f64::NEG_INFINITY;
        // An ellipsoid whose box misses the segment's is negligible along it
        // (its peak below e^NEGLIGIBLE_LOG, ~1e-20: the decision is the bound's
        // to round-off).
        let n = a.len();
        let (mut lo, mut hi) = ([0.0f64; 8], [0.0f64; 8]);
        if n > 8 {
            return self.segment_bound(a, b) > threshold;
        }
        for i in 0..n {
            (lo[i], hi[i]) = (a[i].min(b[i]), a[i].max(b[i]));
        }
        let exceeds = self.any_near(&lo[..n], &hi[..n], |i| {
            let e = &self.ellipsoids[i];
            let lv = e.log_scale - Self::segment_min_quadratic(e, a, b);
            top = top.max(lv);
            lv > log_t // one peak alone exceeds it (sum and max alike)
        });
        if exceeds {
            return true;
        }
        match self.combination {
            Combination::Max => false,
            // The sum is at most count * e^top.
            Combination::Sum if top + (self.ellipsoids.len() as f64).ln() <= log_t => false,
            Combination::Sum => self.segment_bound(a, b) > threshold,
        }
    }
    fn penalty(&self, x: &DVector<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        grad.fill(0.0);
        hess.fill(0.0);
        if self.combination == Combination::Sum {
            let mut total = 0.0;
            let p = x.as_slice();
            self.any_near(p, p, |i| {
                let e = &self.ellipsoids[i];
                let lv = e.log_scale - Self::quadratic(e, x);
                if lv > NEGLIGIBLE_LOG {
                    let f = lv.exp();
                    Self::accumulate(e, x, f, grad, hess);
                    total += f;
                }
                false
            });
            return total;
        }
        let Some((i, lv)) = self.active(x) else {
            return 0.0;
        };
        if lv <= NEGLIGIBLE_LOG {
            return 0.0;
        }
        let f = lv.exp();
        Self::accumulate(&self.ellipsoids[i], x, f, grad, hess);
        f
    }

    fn feature_size(&self) -> Option<f64> {
        self.min_feature.is_finite().then_some(self.min_feature)
    }

    fn segment_threshold(&self) -> f64 {
        if self.min_boundary.is_finite() {
            self.min_boundary
        } else {
            1.0
        }
    }

    fn berth_scale(&self) -> f64 {
        if self.ellipsoids.is_empty() {
            0.0
        } else {
            self.covariance_scale
        }
    }

    fn under_covariance(&self, sigma: &DMatrix<f64>, clear: Option<(&DVector<f64>, &[bool])>) -> Option<std::sync::Arc<dyn StatePenalty>> {
        if self.covariance_scale == 0.0 || self.ellipsoids.is_empty() {
            return None;
        }
        // A spread that is not PSD (round-off) falls back to the MAP penalty.
        self.grown_clear_of(&(self.covariance_scale * sigma), clear)
            .ok()
            .map(|p| std::sync::Arc::new(p) as std::sync::Arc<dyn StatePenalty>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(a: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(a)
    }

    /// The closed-form segment bound is at least the penalty at every point
    /// of the segment (dense sampling), and tight where the segment's
    /// nearest point to a lone ellipse is sampled.
    #[test]
    fn segment_bound_bounds_the_penalty_along_the_segment() {
        let mut p = ObstaclePenalty::new(2).unwrap();
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let r = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        p.add_from_geometry(v(&[1.0, 1.0]), &[0.5, 0.1], Some(r), 0.1, 100.0, 1e-6).unwrap();
        p.add_from_geometry(v(&[2.0, 0.0]), &[0.2, 0.2], None, 0.1, 100.0, 1e-6).unwrap();
        let mut seed = 1u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 1.0
        };
        for _ in 0..200 {
            let (a, b) = (v(&[next(), next()]), v(&[next(), next()]));
            let bound = p.segment_bound(&a, &b);
            let densest = (0..=2000).map(|i| p.value(&(&a + (i as f64 / 2000.0) * (&b - &a)))).fold(0.0, f64::max);
            assert!(densest <= bound * (1.0 + 1e-9), "sampled {densest} above the bound {bound}");
        }
        // The log-domain decision agrees with the bound's value at every
        // threshold above the negligible level (e^-46 ~ 1e-20, where terms are pruned).
        for comb in [Combination::Sum, Combination::Max] {
            let q = p.clone().with_combination(comb);
            for _ in 0..200 {
                let (a, b) = (v(&[next(), next()]), v(&[next(), next()]));
                let bound = q.segment_bound(&a, &b);
                let near = if bound > 1e-15 { [bound * 0.999, bound * 1.001] } else { [1e-15, 1e-14] };
                for t in [1e-12, 1e-6, 1e-2, 1.0, 50.0, 100.0, 1e4, near[0], near[1]] {
                    assert_eq!(q.segment_bound_exceeds(&a, &b, t), bound > t, "{comb:?} bound {bound} threshold {t}");
                }
            }
        }
        let mut lone = ObstaclePenalty::new(2).unwrap();
        lone.add_from_geometry(v(&[0.0, 0.0]), &[0.3, 0.3], None, 0.1, 100.0, 1e-6).unwrap();
        let (a, b) = (v(&[-1.0, 0.2]), v(&[1.0, 0.2]));
        let at_nearest = lone.value(&v(&[0.0, 0.2]));
        assert!((lone.segment_bound(&a, &b) / at_nearest - 1.0).abs() < 1e-12);
    }

    /// The cost's penalty (negligible terms pruned by their boxes, then by
    /// value) equals the full sum `value` to round-off, near and far, also
    /// under a spread and in three dimensions.
    #[test]
    fn pruned_penalty_matches_the_full_sum() {
        for n in [2usize, 3] {
            let mut p = ObstaclePenalty::new(n).unwrap();
            for k in 0..40 {
                let mut c = DVector::zeros(n);
                c[0] = (k % 8) as f64 * 0.7;
                c[1] = (k / 8) as f64 * 0.9;
                if n == 2 {
                    let semi = [0.2 + 0.05 * (k % 3) as f64, 0.1 + 0.04 * (k % 5) as f64];
                    p.add_from_geometry(c, &semi, None, 0.1, 100.0, 1e-6).unwrap();
                } else {
                    // A heading-like third coordinate the penalty hardly depends on.
                    let diag = [30.0 + (k % 3) as f64, 50.0 + 7.0 * (k % 5) as f64, 1e-9];
                    p.add_axis_aligned(c, &diag, 1e8).unwrap();
                }
            }
            let wide = p.expected_under(&(0.05 * DMatrix::<f64>::identity(n, n))).unwrap();
            for q in [&p, &wide] {
                let (mut g, mut h) = (DVector::zeros(n), DMatrix::zeros(n, n));
                for i in 0..400 {
                    let mut x = DVector::zeros(n);
                    x[0] = -3.0 + 0.031 * i as f64;
                    x[1] = -2.0 + 0.023 * ((i * 7) % 400) as f64;
                    let (fast, full) = (q.penalty(&x, &mut g, &mut h), q.value(&x));
                    assert!((fast - full).abs() <= 1e-18 + 1e-14 * full, "n {n} x {x:?}: {fast} vs {full}");
                    // Segments through the grid: the test agrees with the full bound.
                    let mut y = x.clone();
                    y[0] += 0.4 * ((i % 7) as f64 - 3.0) / 3.0;
                    y[1] += 0.3 * ((i % 5) as f64 - 2.0) / 2.0;
                    let bound = q.segment_bound(&x, &y);
                    for t in [1e-6, 1.0, 100.0] {
                        if (bound / t - 1.0).abs() > 1e-9 {
                            assert_eq!(q.segment_bound_exceeds(&x, &y, t), bound > t, "n {n} segment {x:?} {y:?} threshold {t}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn geometry_sets_boundary_and_margin_values() {
        let mut p = ObstaclePenalty::new(2).unwrap().with_combination(Combination::Max);
        p.add_from_geometry(v(&[1.0, 2.0]), &[2.0, 0.5], None, 0.2, 100.0, 1e-6).unwrap();
        // On the boundary along each axis: P_b.
        assert!((p.value(&v(&[3.0, 2.0])) / 100.0 - 1.0).abs() < 1e-9);
        assert!((p.value(&v(&[1.0, 2.5])) / 100.0 - 1.0).abs() < 1e-9);
        // At the margin along the axis with the smallest (a + delta) / a (the
        // long one, 2.2 / 2): eps; along the other (0.7 / 0.5): below.
        assert!((p.value(&v(&[3.2, 2.0])) / 1e-6 - 1.0).abs() < 1e-6);
        assert!(p.value(&v(&[1.0, 2.7])) < 1e-6);
        // Anywhere outside the inflated ellipse: <= eps.
        for k in 0..64 {
            let th = k as f64 * std::f64::consts::TAU / 64.0;
            let x = v(&[1.0 + 2.2 * th.cos() * 1.001, 2.0 + 0.7 * th.sin() * 1.001]);
            assert!(p.value(&x) <= 1e-6 * (1.0 + 1e-9));
        }
    }

    #[test]
    fn rotated_ellipse_follows_its_axes() {
        let (c, s) = (std::f64::consts::FRAC_PI_4.cos(), std::f64::consts::FRAC_PI_4.sin());
        let r = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        let mut p = ObstaclePenalty::new(2).unwrap().with_combination(Combination::Max);
        p.add_from_geometry(v(&[0.0, 0.0]), &[2.0, 0.5], Some(r), 0.2, 100.0, 1e-6).unwrap();
        // (2 cos 45, 2 sin 45) is on the long axis's end.
        assert!((p.value(&v(&[2.0 * c, 2.0 * s])) / 100.0 - 1.0).abs() < 1e-9);
        assert!(p.value(&v(&[2.0, 0.0])) < 1e-3, "off the rotated axis the same distance is outside");
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        for comb in [Combination::Max, Combination::Sum] {
            let mut p = ObstaclePenalty::new(2).unwrap().with_combination(comb);
            p.add_axis_aligned(v(&[0.0, 0.0]), &[2.0, 0.5], 10.0).unwrap();
            p.add_from_geometry(v(&[3.0, 1.0]), &[1.0, 1.0], None, 0.5, 50.0, 1e-4).unwrap();
            let mut g = DVector::zeros(2);
            let mut h = DMatrix::zeros(2, 2);
            let (mut gd, mut hd) = (DVector::zeros(2), DMatrix::zeros(2, 2));
            for x in [[0.3, 0.4], [-0.8, 1.1], [2.5, 0.6], [3.4, 1.7]] {
                let x = v(&x);
                p.penalty(&x, &mut g, &mut h);
                for k in 0..2 {
                    let eps = 1e-7;
                    let mut xp = x.clone();
                    xp[k] += eps;
                    let fp = p.penalty(&xp, &mut gd, &mut hd);
                    xp[k] -= 2.0 * eps;
                    let fm = p.penalty(&xp, &mut gd, &mut hd);
                    let fd = (fp - fm) / (2.0 * eps);
                    assert!((fd - g[k]).abs() < 1e-5 * (1.0 + fd.abs()), "x {x}: {} vs {fd}", g[k]);
                }
                // The Hessian is the exact one (indefinite away from the centre):
                // central differences of the gradient.
                p.penalty(&x, &mut g, &mut h);
                for k in 0..2 {
                    let eps = 1e-6;
                    let mut xp = x.clone();
                    xp[k] += eps;
                    p.penalty(&xp, &mut gd, &mut hd);
                    let gp = gd.clone();
                    xp[k] -= 2.0 * eps;
                    p.penalty(&xp, &mut gd, &mut hd);
                    for i in 0..2 {
                        let fd = (gp[i] - gd[i]) / (2.0 * eps);
                        assert!((fd - h[(i, k)]).abs() < 1e-5 * (1.0 + fd.abs()), "x {x}: H[{i},{k}] {} vs {fd}", h[(i, k)]);
                    }
                }
                assert!((h[(0, 1)] - h[(1, 0)]).abs() <= 1e-12 * h.amax().max(1.0));
            }
            // The max picks the larger ellipsoid's penalty; the sum adds the other's.
            let x = v(&[0.1, 0.1]);
            let a = 10.0 * (-(2.0 * 0.01 + 0.5 * 0.01f64)).exp();
            if comb == Combination::Max {
                assert!((p.value(&x) - a).abs() < 1e-12);
            } else {
                assert!(p.value(&x) > a && p.value(&x) < a * (1.0 + 1e-6));
            }
        }
    }

    #[test]
    fn expectation_under_a_gaussian_matches_quadrature() {
        let mut p = ObstaclePenalty::new(2).unwrap();
        p.add_from_geometry(v(&[0.0, 0.0]), &[0.5, 0.3], None, 0.2, 100.0, 1e-6).unwrap();
        p.add_from_geometry(v(&[1.0, 0.5]), &[0.4, 0.4], None, 0.2, 100.0, 1e-6).unwrap();
        let c = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.02]);
        let e = p.expected_under(&c).unwrap();
        let ci = c.clone().try_inverse().unwrap();
        let norm = 1.0 / (std::f64::consts::TAU * c.determinant().sqrt());
        // E f(x) = integral of f times the Gaussian density, on a fine grid
        // (the penalty is heavy-tailed: sampling would need millions of draws).
        let (lo, n) = (-1.6, 801);
        let h = 3.2 / (n - 1) as f64;
        for m in [[0.6, 0.0], [0.5, 0.6], [0.0, 0.0], [-0.4, 0.3]] {
            let mut acc = 0.0;
            for i in 0..n {
                for j in 0..n {
                    let x = v(&[lo + i as f64 * h, lo + j as f64 * h]);
                    let d = &x - v(&m);
                    acc += p.value(&x) * norm * (-0.5 * d.dot(&(&ci * &d))).exp();
                }
            }
            let quad = acc * h * h;
            let exact = e.value(&v(&m));
            assert!((quad - exact).abs() <= 1e-6 * exact, "at {m:?}: quadrature {quad}, closed form {exact}");
        }
        // Outside the margin the expected penalty is far above the MAP penalty: a wider berth.
        let x = v(&[0.75, -0.4]);
        assert!(e.value(&x) > 1e3 * p.value(&x).max(1e-300));
        // Zero spread: the penalty itself.
        let z = p.expected_under(&DMatrix::zeros(2, 2)).unwrap();
        assert!((z.value(&x) - p.value(&x)).abs() <= 1e-12 * p.value(&x).max(1e-300));
        assert!(p.expected_under(&DMatrix::zeros(3, 3)).is_err());
        assert!(p.clone().with_covariance_scale(-1.0).is_err());
        assert!(p.under_covariance(&c, None).is_none(), "scale 0: the paper's MAP penalty");
        assert!(p.clone().with_covariance_scale(1.0).unwrap().under_covariance(&c, None).is_some());
    }

    #[test]
    fn expectation_with_an_unweighed_heading_is_the_planar_one() {
        // A unicycle's (x, y, heading): the obstacle does not weigh the heading
        // (an infinite semi-axis), and the berth must not be dropped for it.
        let mut planar = ObstaclePenalty::new(2).unwrap();
        planar.add_from_geometry(v(&[0.0, 0.0]), &[0.5, 0.3], None, 0.2, 100.0, 1e-6).unwrap();
        let mut p = ObstaclePenalty::new(3).unwrap();
        p.add_from_geometry(v(&[0.0, 0.0, 0.0]), &[0.5, 0.3, f64::INFINITY], None, 0.2, 100.0, 1e-6).unwrap();
        let c3 = DMatrix::from_row_slice(3, 3, &[0.04, 0.01, 0.002, 0.01, 0.02, 0.001, 0.002, 0.001, 0.5]);
        let c2 = c3.view((0, 0), (2, 2)).into_owned();
        let (e3, e2) = (p.expected_under(&c3).unwrap(), planar.expected_under(&c2).unwrap());
        for m in [[0.6, 0.0], [0.5, 0.6], [0.0, 0.0]] {
            let (a, b) = (e3.value(&v(&[m[0], m[1], 2.5])), e2.value(&v(&m)));
            assert!((a - b).abs() <= 1e-9 * b, "at {m:?}: {a} against the planar {b}");
        }
        let under = p.clone().with_covariance_scale(1.0).unwrap().under_covariance(&c3, None);
        assert!(under.is_some(), "the berth is kept on a 3-D state");
        let x = v(&[0.75, -0.4, 1.0]);
        let (mut g, mut h) = (DVector::zeros(3), DMatrix::zeros(3, 3));
        assert!(under.unwrap().penalty(&x, &mut g, &mut h) > 10.0 * p.value(&x).max(1e-300));
        let grown = (p.grown_by(&c3).unwrap(), planar.grown_by(&c2).unwrap());
        for m in [[0.6, 0.0], [0.5, 0.6], [0.0, 0.0]] {
            let (a, b) = (grown.0.value(&v(&[m[0], m[1], -3.0])), grown.1.value(&v(&m)));
            assert!((a - b).abs() <= 1e-9 * b, "grown at {m:?}: {a} against the planar {b}");
        }
        assert!(p.grown_by(&not_psd_3()).is_err());
        let not_psd = DMatrix::from_row_slice(3, 3, &[0.04, 0.0, 0.0, 0.0, -0.02, 0.0, 0.0, 0.0, 0.5]);
        assert!(p.expected_under(&not_psd).is_err());
    }

    fn not_psd_3() -> DMatrix<f64> {
        DMatrix::from_row_slice(3, 3, &[0.04, 0.0, 0.0, 0.0, -0.02, 0.0, 0.0, 0.0, 0.5])
    }

    #[test]
    fn growing_by_the_spread_moves_the_boundary_out_by_its_standard_deviations() {
        let (a, margin, pb) = (0.5, 0.2, 100.0);
        let mut p = ObstaclePenalty::new(2).unwrap();
        p.add_from_geometry(v(&[1.0, -2.0]), &[a, a], None, margin, pb, 1e-6).unwrap();
        let peak = p.value(&v(&[1.0, -2.0]));
        for sd in [0.05, 0.3, 1.0] {
            // An isotropic spread: the circle grows by exactly 2 sd (C = (2 sd)^2 I).
            let g = p.grown_by(&(4.0 * sd * sd * DMatrix::<f64>::identity(2, 2))).unwrap();
            for angle in [0.0, 1.0, 2.5] {
                let r = a + 2.0 * sd;
                let x = v(&[1.0 + r * f64::cos(angle), -2.0 + r * f64::sin(angle)]);
                assert!((g.value(&x) - pb).abs() <= 1e-9 * pb, "sd {sd}: {} on the grown boundary", g.value(&x));
            }
            assert!((g.value(&v(&[1.0, -2.0])) - peak).abs() <= 1e-9 * peak, "the peak is kept");
        }
        // An elongated spread grows the covering more along its long axis,
        // and the grown ellipse contains the Minkowski sum (the support along
        // each direction is at least the sum of the two supports).
        let c = DMatrix::from_row_slice(2, 2, &[0.09, 0.0, 0.0, 0.01]);
        let g = p.grown_by(&c).unwrap();
        for (dx, dy, support) in [(1.0, 0.0, a + 0.3), (0.0, 1.0, a + 0.1)] {
            let x = v(&[1.0 + dx * support, -2.0 + dy * support]);
            assert!(g.value(&x) >= pb * (1.0 - 1e-9), "along ({dx}, {dy}): {} < P_b at the summed support", g.value(&x));
        }
        // No spread: the penalty itself.
        let z = p.grown_by(&DMatrix::zeros(2, 2)).unwrap();
        let x = v(&[1.6, -1.7]);
        assert!((z.value(&x) - p.value(&x)).abs() <= 1e-12 * p.value(&x));
        assert!(p.grown_by(&DMatrix::zeros(3, 3)).is_err());
        // The berth the cost uses is the grown penalty.
        let q = p.clone().with_covariance_scale(4.0).unwrap();
        let c = 0.01 * DMatrix::<f64>::identity(2, 2);
        let under = q.under_covariance(&c, None).unwrap();
        let (mut gr, mut h) = (DVector::zeros(2), DMatrix::zeros(2, 2));
        let on = v(&[1.0 + a + 0.2, -2.0]);
        assert!((under.penalty(&on, &mut gr, &mut h) - pb).abs() <= 1e-9 * pb);
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut p = ObstaclePenalty::new(2).unwrap();
        assert!(p.add_from_geometry(v(&[0.0, 0.0]), &[1.0, 0.0], None, 0.1, 100.0, 1e-6).is_err());
        assert!(p.add_from_geometry(v(&[0.0, 0.0]), &[1.0, 1.0], None, 0.0, 100.0, 1e-6).is_err());
        assert!(p.add_from_geometry(v(&[0.0, 0.0]), &[1.0, 1.0], None, 0.1, 1e-6, 1e-3).is_err());
        assert!(p.add_from_geometry(v(&[0.0, 0.0]), &[1.0, 1.0], Some(DMatrix::from_element(2, 2, 1.0)), 0.1, 100.0, 1e-6).is_err());
        assert!(p.add_axis_aligned(v(&[0.0, 0.0]), &[1.0, -1.0], 1.0).is_err());
        assert!(p.add_ellipsoid(v(&[0.0]), DMatrix::identity(2, 2), 1.0).is_err());
        assert!(p.add_ellipsoid(v(&[0.0, f64::NAN]), DMatrix::identity(2, 2), 1.0).is_err());
        assert!(p.add_ellipsoid(v(&[0.0, 0.0]), -DMatrix::identity(2, 2), 1.0).is_err());
        assert!(ObstaclePenalty::new(0).is_err());
        assert_eq!(p.value(&v(&[0.0, 0.0])), 0.0, "nothing added after the errors");
    }

    /// A goal the full berth would raise the penalty at keeps it at the
    /// margin value (the growth cut, not dropped); a covering whose margin
    /// holds the goal already is not grown; one far from it grows in full; a
    /// covering that weighs a component the goal leaves free grows in full.
    #[test]
    fn the_berth_never_raises_the_penalty_at_the_goal() {
        let (boundary, margin) = (100.0, 1e-6);
        let mut p = ObstaclePenalty::new(3).unwrap();
        // A circle of radius 0.5 at the origin and one far away (x, y only), margin 0.2.
        p.add_from_geometry(v(&[0.0, 0.0, 0.0]), &[0.5, 0.5, f64::INFINITY], None, 0.2, boundary, margin).unwrap();
        p.add_from_geometry(v(&[20.0, 0.0, 0.0]), &[0.5, 0.5, f64::INFINITY], None, 0.2, boundary, margin).unwrap();
        let sd = 0.3;
        let c = DMatrix::from_diagonal(&v(&[sd * sd * 16.0, sd * sd * 16.0, 1.0]));
        let mask = [true, true, false];
        let goal = v(&[1.2, 0.0, 7.0]); // 0.5 beyond the margin; a 4-sd berth is 1.2
        let full = p.grown_by(&c).unwrap();
        let clear = p.grown_clear_of(&c, Some((&goal, &mask))).unwrap();
        let at = |pen: &ObstaclePenalty, x: &DVector<f64>| pen.value(x);
        assert!(at(&p, &goal) < margin, "outside the ungrown margin");
        assert!(at(&full, &goal) > 1e3 * margin, "the full berth raises it");
        let g = at(&clear, &goal);
        assert!((g / margin - 1.0).abs() < 1e-6, "at the margin value: {g}");
        // Still grown: the berth toward the goal's side is wider than the covering's.
        let toward = v(&[0.8, 0.0, 0.0]);
        assert!(at(&clear, &toward) > 10.0 * at(&p, &toward));
        // Away from the goal the cut covering is the same ellipse, so the same cut there too;
        // the far circle grows in full.
        assert_eq!(clear.ellipsoids()[1].shape, full.ellipsoids()[1].shape);
        // A goal within the covering's margin: that covering is not grown.
        let near = v(&[0.6, 0.0, 0.0]);
        assert_eq!(p.grown_clear_of(&c, Some((&near, &mask))).unwrap().ellipsoids()[0].shape, p.ellipsoids()[0].shape);
        // A covering weighing the free heading grows in full.
        let mut h = ObstaclePenalty::new(3).unwrap();
        h.add_from_geometry(v(&[0.0, 0.0, 0.0]), &[0.5, 0.5, 0.5], None, 0.2, boundary, margin).unwrap();
        assert_eq!(
            h.grown_clear_of(&c, Some((&goal, &mask))).unwrap().ellipsoids()[0].shape,
            h.grown_by(&c).unwrap().ellipsoids()[0].shape
        );
        // Through the trait, with the covariance scale.
        let scaled = p.clone().with_covariance_scale(16.0).unwrap();
        let sigma = DMatrix::from_diagonal(&v(&[sd * sd, sd * sd, 1.0 / 16.0]));
        let at_goal = |pen: std::sync::Arc<dyn StatePenalty>| {
            let (mut g, mut hs) = (DVector::zeros(3), DMatrix::zeros(3, 3));
            pen.penalty(&goal, &mut g, &mut hs)
        };
        assert!(at_goal(scaled.under_covariance(&sigma, Some((&goal, &mask))).unwrap()) <= 1.0001 * margin);
        assert!(at_goal(scaled.under_covariance(&sigma, None).unwrap()) > 1e3 * margin);
    }
}
