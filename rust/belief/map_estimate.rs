//! The MAP estimate of a particle belief: the mode of a kernel density
//! estimate, never the mean (the mean of a two-mode belief lies between the
//! modes, where there may be no mass at all).
//!
//! By default (1- to 3-D beliefs) the estimate is the mode of a binned
//! Gaussian KDE over all particles ([`super::grid_mode`]): one streaming
//! pass after the [`BeliefSummary`] pass, an error that keeps falling with
//! N, and independent of the particles' order and of the thread count.
//!
//! Otherwise (4-D and more, or `grid = false`) the sampled estimator, at cost
//! O(N log N + M S) with M candidates and a density subsample of S particles:
//! 1. Bandwidth per axis: Silverman's rule on a robust scale
//!    min(std, IQR / 1.349), widened for the Epanechnikov kernel.
//! 2. M candidate points, drawn deterministically in proportion to weight
//!    (systematic selection with offset 1/2, walking the particles sorted by
//!    their coordinates, so that the order they are stored in does not
//!    matter), so every heavy mode gets some.
//! 3. The density of the Epanechnikov KDE at each candidate, from S
//!    particles (all of them when N <= S, else a weight-proportional systematic
//!    subsample, drawn on the same sorted walk).
//! 4. Accelerated mean-shift from the best few candidates on the subsample
//!    (optionally polished over all N particles). With the Epanechnikov
//!    kernel each mean-shift step is the weighted mean of the particles inside
//!    the kernel's ellipsoid: no exponentials.
//!
//! Deterministic: no random numbers, the same belief gives the same estimate.

use nalgebra::DVector;

use super::particle_belief::ParticleBelief;
use super::summary::BeliefSummary;

/// Settings of the MAP (mode) estimator.
#[derive(Debug, Clone)]
pub struct MapEstimator {
    /// Candidate starting points M. Default 16.
    pub candidates: usize,
    /// Particles used for density comparisons S. Default 2048.
    pub density_sample: usize,
    /// Candidates refined by mean-shift on the subsample. Default 2.
    pub refine: usize,
    /// Mean-shift iterations on the subsample. Default 200.
    pub subsample_iterations: usize,
    /// Polishing mean-shift iterations over all particles when N > S.
    /// Default 0: the weight-proportional subsample already represents the
    /// belief; raise it for a mode sharper than the subsample resolves.
    pub full_iterations: usize,
    /// Multiplier on the rule-of-thumb bandwidth. Default 1.
    pub bandwidth_scale: f64,
    /// The binned KDE over all particles ([`super::grid_mode`]) for 1- to
    /// 3-D beliefs. Default true:
    /// its error keeps falling with N, it does not depend on the particles'
    /// order, and it costs one streaming pass (benches/map_accuracy.py);
    /// false: the sampled estimator at every N.
    pub grid: bool,
}

impl Default for MapEstimator {
    fn default() -> Self {
        Self {
            candidates: 16,
            density_sample: 2048,
            refine: 2,
            subsample_iterations: 200,
            full_iterations: 0,
            bandwidth_scale: 1.0,
            grid: true,
        }
    }
}

/// Points with weights, row-major.
struct Cloud<'a> {
    dim: usize,
    points: std::borrow::Cow<'a, [f64]>,
    weights: std::borrow::Cow<'a, [f64]>,
}

/// Calls `$f::<D>` with the dimension as a constant for D <= 4 (so the
/// per-particle loops unroll) and `$f::<0>` (dynamic) otherwise.
macro_rules! dispatch_dim {
    ($dim:expr, $f:ident ( $($arg:expr),* )) => {
        match $dim {
            1 => $f::<1>($($arg),*),
            2 => $f::<2>($($arg),*),
            3 => $f::<3>($($arg),*),
            4 => $f::<4>($($arg),*),
            _ => $f::<0>($($arg),*),
        }
    };
}
pub(crate) use dispatch_dim;

/// Epanechnikov density (unnormalised) at c; D = 0 means `dim` at run time.
fn density_d<const D: usize>(dim: usize, points: &[f64], weights: &[f64], c: &[f64], ih: &[f64]) -> f64 {
    let d = if D == 0 { dim } else { D };
    let (c, ih) = (&c[..d], &ih[..d]);
    let mut total = 0.0;
    for (x, &w) in points.chunks_exact(d).zip(weights) {
        let mut u2 = 0.0;
        for j in 0..d {
            let u = (x[j] - c[j]) * ih[j];
            u2 += u * u;
        }
        if u2 < 1.0 {
            total += w * (1.0 - u2);
        }
    }
    total
}

/// Density at c and the weighted mean of the points inside c's kernel.
fn density_and_mean_d<const D: usize>(dim: usize, points: &[f64], weights: &[f64], c: &[f64], ih: &[f64], mean: &mut [f64]) -> f64 {
    let d = if D == 0 { dim } else { D };
    let (c, ih) = (&c[..d], &ih[..d]);
    let mean = &mut mean[..d];
    mean.iter_mut().for_each(|a| *a = 0.0);
    let mut dens = 0.0;
    let mut wsum = 0.0;
    for (x, &w) in points.chunks_exact(d).zip(weights) {
        let mut u2 = 0.0;
        for j in 0..d {
            let u = (x[j] - c[j]) * ih[j];
            u2 += u * u;
        }
        if u2 < 1.0 {
            dens += w * (1.0 - u2);
            wsum += w;
            for j in 0..d {
                mean[j] += w * x[j];
            }
        }
    }
    if wsum > 0.0 {
        mean.iter_mut().for_each(|a| *a /= wsum);
    } else {
        mean.copy_from_slice(c);
    }
    dens
}

impl Cloud<'_> {
    /// Epanechnikov density (unnormalised) at c with inverse bandwidths `ih`.
    fn density(&self, c: &[f64], ih: &[f64]) -> f64 {
        dispatch_dim!(self.dim, density_d(self.dim, &self.points, &self.weights, c, ih))
    }

    /// Density at c and the kernel-weighted mean of the points in c's kernel
    /// ellipsoid (the mean-shift target), in one pass.
    fn density_and_mean(&self, c: &[f64], ih: &[f64], mean: &mut [f64]) -> f64 {
        dispatch_dim!(self.dim, density_and_mean_d(self.dim, &self.points, &self.weights, c, ih, mean))
    }

    /// Accelerated mean-shift ascent from c. The plain step (to the local
    /// mean) never lowers an Epanechnikov KDE; it crawls when the bandwidth is
    /// small against the mode's width, so the step is stretched (doubling
    /// while the density keeps rising, back to the plain step when it does not).
    fn ascend(&self, c: &mut [f64], ih: &[f64], iterations: usize) {
        let d = self.dim;
        let mut m = vec![0.0; d];
        let mut mt = vec![0.0; d];
        let mut trial = vec![0.0; d];
        let mut f = self.density_and_mean(c, ih, &mut m);
        let mut omega = 1.0f64;
        for _ in 0..iterations {
            let mut shift2 = 0.0;
            for j in 0..d {
                let s = (m[j] - c[j]) * ih[j];
                shift2 += s * s;
            }
            if shift2 * omega * omega < 1e-10 {
                return;
            }
            for j in 0..d {
                trial[j] = c[j] + omega * (m[j] - c[j]);
            }
            let ft = self.density_and_mean(&trial, ih, &mut mt);
            // A stretched step is kept only when it raises the density by
            // more than round-off: on a flat stretch a tie decided by the last
            // bits (the particles' order) would send the ascent elsewhere.
            if ft > f + ROUND_OFF * f.abs() || omega == 1.0 {
                c.copy_from_slice(&trial);
                m.copy_from_slice(&mt);
                f = ft;
                omega = (omega * 2.0).min(1024.0);
            } else {
                omega = 1.0;
            }
        }
    }
}

/// Relative density change below which a stretched mean-shift step counts
/// as no rise ([`Cloud::ascend`]).
const ROUND_OFF: f64 = 1e-12;

/// Indices chosen in proportion to `weights` by systematic selection with
/// offset 1/2 (deterministic), walking the particles in the order `order`.
fn systematic_indices(weights: &[f64], order: &[usize], count: usize) -> Vec<usize> {
    let mut out = Vec::with_capacity(count);
    let mut cum = 0.0;
    let mut i = 0;
    let n = order.len();
    for k in 0..count {
        let target = (k as f64 + 0.5) / count as f64;
        while i < n - 1 && cum + weights[order[i]] <= target {
            cum += weights[order[i]];
            i += 1;
        }
        out.push(order[i]);
    }
    out
}

/// The particles' indices sorted by their coordinates (lexicographically,
/// then by weight): a walk that does not depend on the order they are
/// stored in, so neither does the sampled estimator.
fn canonical_order(belief: &ParticleBelief) -> Vec<usize> {
    let w = belief.weights();
    let mut order: Vec<usize> = (0..belief.len()).collect();
    order.sort_unstable_by(|&a, &b| {
        let (pa, pb) = (belief.particle(a), belief.particle(b));
        pa.iter().zip(pb).map(|(x, y)| x.total_cmp(y)).find(|o| o.is_ne()).unwrap_or(w[a].total_cmp(&w[b]))
    });
    order
}

/// Weighted quantile of values[.] by sorting (used on the subsample only).
fn quantile_spread(values: &mut [f64]) -> f64 {
    values.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    let q = |p: f64| {
        let pos = p * (values.len() - 1) as f64;
        let lo = pos.floor() as usize;
        let hi = pos.ceil() as usize;
        values[lo] + (values[hi] - values[lo]) * (pos - lo as f64)
    };
    q(0.75) - q(0.25)
}

impl MapEstimator {
    /// The mode of `belief`: for 1- to 3-D beliefs the binned Gaussian KDE
    /// over all particles ([`super::grid_mode`]), otherwise the sampled
    /// Epanechnikov estimator of the module docs.
    pub fn estimate(&self, belief: &ParticleBelief) -> DVector<f64> {
        if self.uses_grid(belief) {
            self.estimate_summarised(belief, &BeliefSummary::of(belief))
        } else {
            self.sampled(belief)
        }
    }

    /// True when [`Self::estimate`] takes the binned KDE for `belief`: with
    /// `grid`, for 1- to 3-D beliefs of more than one particle.
    pub fn uses_grid(&self, belief: &ParticleBelief) -> bool {
        self.grid && belief.dim() <= super::grid_mode::MAX_GRID_DIM && belief.len() > 1
    }

    /// [`Self::estimate`] with the belief's [`BeliefSummary`] already at hand
    /// (the plan makes that pass for the scatter anyway). A summary of
    /// another shape than `belief` is not used (the pass is made again).
    pub fn estimate_summarised(&self, belief: &ParticleBelief, summary: &BeliefSummary) -> DVector<f64> {
        if belief.len() == 1 {
            return DVector::from_column_slice(belief.particle(0));
        }
        if summary.len() != belief.len() || summary.dim() != belief.dim() {
            return self.estimate(belief);
        }
        if self.uses_grid(belief) {
            if let Some(m) = super::grid_mode::grid_mode(belief.particles(), belief.weights(), summary, self.bandwidth_scale) {
                return DVector::from_vec(m);
            }
        }
        self.sampled(belief)
    }

    /// The sampled Epanechnikov estimator of the module docs.
    fn sampled(&self, belief: &ParticleBelief) -> DVector<f64> {
        let d = belief.dim();
        let n = belief.len();
        let w = belief.weights();
        if n == 1 {
            return DVector::from_column_slice(belief.particle(0));
        }
        let all = Cloud { dim: d, points: std::borrow::Cow::Borrowed(belief.particles()), weights: std::borrow::Cow::Borrowed(w) };
        // Density subsample.
        let s_count = self.density_sample.max(1);
        let order = canonical_order(belief);
        let sub = if n <= s_count {
            Cloud { dim: d, points: all.points.clone(), weights: all.weights.clone() }
        } else {
            let idx = systematic_indices(w, &order, s_count);
            let mut pts = Vec::with_capacity(s_count * d);
            for &i in &idx {
                pts.extend_from_slice(belief.particle(i));
            }
            Cloud { dim: d, points: std::borrow::Cow::Owned(pts), weights: std::borrow::Cow::Owned(vec![1.0 / s_count as f64; s_count]) }
        };
        // Bandwidth, from the subsample's spread (it represents the belief; when
        // N > S this saves two passes over all particles).
        let (mean, cov) = if n <= s_count {
            let mean = belief.mean();
            let cov = belief.scatter_about(&mean).expect("mean has the belief's dimension");
            (mean, cov)
        } else {
            let b = ParticleBelief::new(sub.points.to_vec(), d, None).expect("subsample of a valid belief");
            let mean = b.mean();
            (mean.clone(), b.scatter_about(&mean).expect("same dimension"))
        };
        // The KDE is built on the subsample: its size sets the bandwidth.
        let n_eff = belief.effective_sample_size().min(s_count as f64);
        let factor = 2.2 * self.bandwidth_scale * (4.0 / ((d as f64 + 2.0) * n_eff)).powf(1.0 / (d as f64 + 4.0));
        let sub_n = sub.points.len() / d;
        let mut column = vec![0.0; sub_n];
        let mut inv_h = vec![0.0; d];
        for j in 0..d {
            let std = cov[(j, j)].max(0.0).sqrt();
            for (k, x) in sub.points.chunks_exact(d).enumerate() {
                column[k] = x[j];
            }
            let iqr = quantile_spread(&mut column) / 1.349;
            let scale = if iqr > 0.0 { std.min(iqr) } else { std };
            let h = (factor * scale).max(1e-9 * mean[j].abs().max(1.0));
            inv_h[j] = 1.0 / h;
        }
        // Candidates and their densities.
        // Candidates: weight-proportional; when N > S, every (S/M)-th point of
        // the (already weight-proportional) subsample, which is the same selection.
        let m = self.candidates.max(1);
        let candidates: Vec<Vec<f64>> = if n <= s_count {
            let mut v = systematic_indices(w, &order, m);
            v.dedup();
            v.iter().map(|&i| belief.particle(i).to_vec()).collect()
        } else {
            let mut v: Vec<usize> = (0..m).map(|k| (((k as f64 + 0.5) * s_count as f64 / m as f64) as usize).min(s_count - 1)).collect();
            v.dedup();
            v.iter().map(|&j| sub.points[j * d..(j + 1) * d].to_vec()).collect()
        };
        let mut scored: Vec<(f64, Vec<f64>)> = candidates.into_iter().map(|c| (sub.density(&c, &inv_h), c)).collect();
        scored.sort_by(|a, b| b.0.partial_cmp(&a.0).expect("finite densities"));
        scored.truncate(self.refine.max(1));
        // Refine on the subsample, keep the densest.
        let mut best: Option<(f64, Vec<f64>)> = None;
        for (_, mut c) in scored {
            sub.ascend(&mut c, &inv_h, self.subsample_iterations);
            let dens = sub.density(&c, &inv_h);
            if best.as_ref().is_none_or(|(bd, _)| dens > *bd) {
                best = Some((dens, c));
            }
        }
        let (_, mut c) = best.expect("at least one candidate");
        // Polish over all particles.
        if n > s_count && self.full_iterations > 0 {
            all.ascend(&mut c, &inv_h, self.full_iterations);
        }
        DVector::from_vec(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    fn mixture(n: usize, seed: u64, modes: &[([f64; 2], f64, f64)]) -> ParticleBelief {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut pts = Vec::with_capacity(2 * n);
        let total: f64 = modes.iter().map(|m| m.1).sum();
        for i in 0..n {
            // Deterministic split by weight.
            let u = (i as f64 + 0.5) / n as f64 * total;
            let mut acc = 0.0;
            let mut k = 0;
            for (j, m) in modes.iter().enumerate() {
                acc += m.1;
                if u < acc {
                    k = j;
                    break;
                }
            }
            let (mu, _, sd) = modes[k];
            let nd = Normal::new(0.0, sd).unwrap();
            pts.push(mu[0] + nd.sample(&mut rng));
            pts.push(mu[1] + nd.sample(&mut rng));
        }
        ParticleBelief::new(pts, 2, None).unwrap()
    }

    #[test]
    fn map_of_two_mode_mixture_is_the_heavier_mode_not_the_mean() {
        let b = mixture(5000, 7, &[([-3.0, 0.0], 0.6, 0.3), ([3.0, 1.0], 0.4, 0.3)]);
        let mean = b.mean();
        assert!((mean[0] + 0.6).abs() < 0.1, "mean {mean}");
        let map = b.map_estimate();
        assert!((map[0] + 3.0).abs() < 0.15 && map[1].abs() < 0.15, "map {map}");
    }

    #[test]
    fn map_follows_weights() {
        // Same particles, weights favouring the second mode.
        let b = mixture(2000, 3, &[([-3.0, 0.0], 0.5, 0.3), ([3.0, 1.0], 0.5, 0.3)]);
        let w: Vec<f64> = (0..b.len()).map(|i| if b.particle(i)[0] > 0.0 { 3.0 } else { 1.0 }).collect();
        let b2 = ParticleBelief::new(b.particles().to_vec(), 2, Some(w)).unwrap();
        let map = b2.map_estimate();
        assert!((map[0] - 3.0).abs() < 0.15 && (map[1] - 1.0).abs() < 0.15, "map {map}");
    }

    #[test]
    fn map_of_gaussian_is_near_its_mean_and_deterministic() {
        let b = mixture(100_000, 11, &[([1.0, -2.0], 1.0, 0.5)]);
        let m1 = b.map_estimate();
        let m2 = b.map_estimate();
        assert_eq!(m1, m2);
        assert!((m1[0] - 1.0).abs() < 0.1 && (m1[1] + 2.0).abs() < 0.1, "map {m1}");
    }

    #[test]
    fn degenerate_beliefs() {
        let one = ParticleBelief::new(vec![1.0, 2.0], 2, None).unwrap();
        assert_eq!(one.map_estimate().as_slice(), &[1.0, 2.0]);
        let same = ParticleBelief::new(vec![1.0, 2.0, 1.0, 2.0, 1.0, 2.0], 2, None).unwrap();
        let m = same.map_estimate();
        assert!((m[0] - 1.0).abs() < 1e-12 && (m[1] - 2.0).abs() < 1e-12, "{m}");
    }

    #[test]
    fn a_summary_of_another_belief_is_not_used() {
        let b = mixture(3000, 5, &[([1.0, -2.0], 1.0, 0.5)]);
        let other = mixture(100, 6, &[([9.0, 9.0], 1.0, 0.5)]);
        let e = MapEstimator::default();
        assert_eq!(e.estimate_summarised(&b, &BeliefSummary::of(&other)), e.estimate(&b));
        assert_eq!(e.estimate_summarised(&b, &BeliefSummary::of(&b)), e.estimate(&b));
    }

    #[test]
    fn systematic_selection_is_weight_proportional() {
        let idx = systematic_indices(&[0.25, 0.0, 0.75], &[0, 1, 2], 8);
        assert_eq!(idx.iter().filter(|&&i| i == 0).count(), 2);
        assert_eq!(idx.iter().filter(|&&i| i == 1).count(), 0);
        assert_eq!(idx.iter().filter(|&&i| i == 2).count(), 6);
    }
}
