//! A weighted particle set: b(x) ~ sum_i w_i delta(x - x^i).

use nalgebra::{DMatrix, DVector};

use rayon::prelude::*;

use super::map_estimate::{dispatch_dim, MapEstimator};

/// Chunk of the deterministic parallel weight update, and the size from which it runs in parallel.
const CHUNK: usize = 4096;
const PARALLEL_MIN: usize = 50_000;
use crate::error::{check_finite, check_len, try_filled, try_with_capacity, BeliefPlanError, Result};

/// N weighted particles in n_x dimensions.
///
/// Particles are stored row-major (particle i is `particles[i*dim..(i+1)*dim]`),
/// the layout of a C-ordered `(N, n_x)` NumPy array. Weights are kept as
/// normalised log-weights (log-sum-exp = 0) so that repeated Bayesian updates
/// never underflow; [`ParticleBelief::weights`] gives them in linear scale.
#[derive(Debug, Clone)]
pub struct ParticleBelief {
    dim: usize,
    particles: Vec<f64>,
    log_weights: Vec<f64>,
    weights: Vec<f64>,
}

impl ParticleBelief {
    /// Particles (row-major, `len = N * dim`) with optional linear weights
    /// (non-negative, not all zero; normalised here). `None` gives equal weights.
    pub fn new(particles: Vec<f64>, dim: usize, weights: Option<Vec<f64>>) -> Result<Self> {
        let n = Self::check_particles(&particles, dim)?;
        let log_weights = match weights {
            None => try_filled("the log-weights", n, -(n as f64).ln())?,
            Some(w) => {
                check_len("weights", n, w.len())?;
                check_finite("weights", &w)?;
                if let Some((index, &value)) = w.iter().enumerate().find(|(_, &v)| v < 0.0) {
                    return Err(BeliefPlanError::NegativeWeight { index, value });
                }
                // Scaled by the largest first, so weights near f64::MAX do not overflow the sum.
                let max = w.iter().cloned().fold(0.0f64, f64::max);
                if !(max > 0.0) {
                    return Err(BeliefPlanError::ZeroTotalWeight);
                }
                let total: f64 = w.iter().map(|&v| v / max).sum();
                let mut lw = try_with_capacity("the log-weights", n)?;
                lw.extend(w.iter().map(|&v| (v / max / total).ln()));
                lw
            }
        };
        let mut b = Self { dim, particles, log_weights, weights: Vec::new() };
        b.normalise()?;
        Ok(b)
    }

    /// Particles with log-weights (any additive constant; -inf allowed for
    /// zero weight, NaN and +inf rejected).
    pub fn from_log_weights(particles: Vec<f64>, dim: usize, log_weights: Vec<f64>) -> Result<Self> {
        let n = Self::check_particles(&particles, dim)?;
        check_len("log-weights", n, log_weights.len())?;
        if let Some(index) = log_weights.iter().position(|v| v.is_nan() || *v == f64::INFINITY) {
            return Err(BeliefPlanError::NonFinite { what: "log-weights".into(), index });
        }
        let mut b = Self { dim, particles, log_weights, weights: Vec::new() };
        b.normalise()?;
        Ok(b)
    }

    /// A belief rebuilt exactly from its parts (`particles`, normalised
    /// `log_weights` and their `weights`, as another belief holds them: a
    /// pickle's round trip), without renormalising; the parts are checked to
    /// be one belief's (lengths, finiteness, weights = exp(log-weights) to
    /// 1e-12, summing to 1 to 1e-9).
    pub fn from_parts(particles: Vec<f64>, dim: usize, log_weights: Vec<f64>, weights: Vec<f64>) -> Result<Self> {
        let n = Self::check_particles(&particles, dim)?;
        check_len("log-weights", n, log_weights.len())?;
        check_len("weights", n, weights.len())?;
        if let Some(index) = log_weights.iter().position(|v| v.is_nan() || *v > 1e-12) {
            return Err(BeliefPlanError::NonFinite { what: "normalised log-weights".into(), index });
        }
        let consistent = log_weights.iter().zip(&weights).all(|(l, w)| (l.exp() - w).abs() <= 1e-12 * w.max(1e-300).max(l.exp()));
        let total: f64 = weights.iter().sum();
        if !consistent || !((total - 1.0).abs() <= 1e-9) {
            return Err(BeliefPlanError::param("weights", total, "are not exp(log-weights) of one normalised belief"));
        }
        Ok(Self { dim, particles, log_weights, weights })
    }

    fn check_particles(particles: &[f64], dim: usize) -> Result<usize> {
        if dim == 0 {
            return Err(BeliefPlanError::param("state dimension", 0, "must be >= 1"));
        }
        if particles.is_empty() {
            return Err(BeliefPlanError::EmptyBelief);
        }
        if !particles.len().is_multiple_of(dim) {
            return Err(BeliefPlanError::shape(
                "particles",
                format!("a multiple of dim = {dim} values"),
                format!("{} values", particles.len()),
            ));
        }
        check_finite("particles", particles)?;
        Ok(particles.len() / dim)
    }

    /// Renormalises the log-weights (log-sum-exp) and refreshes the linear weights.
    fn normalise(&mut self) -> Result<()> {
        let max = self.log_weights.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return Err(BeliefPlanError::ZeroTotalWeight);
        }
        let sum: f64 = self.log_weights.iter().map(|&l| (l - max).exp()).sum();
        let lse = max + sum.ln();
        self.weights.clear();
        let n = self.log_weights.len();
        self.weights
            .try_reserve_exact(n)
            .map_err(|_| BeliefPlanError::OutOfMemory { what: "the weights".into(), bytes: n.saturating_mul(8) })?;
        for l in self.log_weights.iter_mut() {
            *l -= lse;
            self.weights.push(l.exp());
        }
        Ok(())
    }

    /// Adds `delta[i]` to each log-weight and renormalises (a Bayesian update
    /// with log-likelihoods `delta`). On error (all weights zero, NaN) the
    /// belief is left unchanged.
    pub fn add_log_weights(&mut self, delta: &[f64]) -> Result<()> {
        check_len("log-likelihoods", self.len(), delta.len())?;
        if let Some(i) = delta.iter().position(|d| d.is_nan() || *d == f64::INFINITY) {
            return Err(BeliefPlanError::NonFinite { what: "log-likelihoods".into(), index: i });
        }
        // Fixed chunks, combined in order: the same result with any number of
        // threads (rayon only for large sets).
        let parallel = self.len() >= PARALLEL_MIN;
        let chunk_max = |(l, d): (&[f64], &[f64])| l.iter().zip(d).map(|(a, b)| a + b).fold(f64::NEG_INFINITY, f64::max);
        let max = if parallel {
            self.log_weights.par_chunks(CHUNK).zip(delta.par_chunks(CHUNK)).map(chunk_max).collect::<Vec<_>>()
        } else {
            self.log_weights.chunks(CHUNK).zip(delta.chunks(CHUNK)).map(chunk_max).collect::<Vec<_>>()
        }
        .into_iter()
        .fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return Err(BeliefPlanError::ZeroTotalWeight);
        }
        // One exponential per particle: w_i = exp(l_i - max) / sum, log w_i = l_i - max - ln sum.
        let shift = |((l, w), d): ((&mut [f64], &mut [f64]), &[f64])| {
            let mut sum = 0.0;
            for ((l, w), &d) in l.iter_mut().zip(w.iter_mut()).zip(d) {
                *l += d - max;
                *w = l.exp();
                sum += *w;
            }
            sum
        };
        let partial: Vec<f64> = if parallel {
            self.log_weights.par_chunks_mut(CHUNK).zip(self.weights.par_chunks_mut(CHUNK)).zip(delta.par_chunks(CHUNK)).map(shift).collect()
        } else {
            self.log_weights.chunks_mut(CHUNK).zip(self.weights.chunks_mut(CHUNK)).zip(delta.chunks(CHUNK)).map(shift).collect()
        };
        let sum: f64 = partial.iter().sum();
        let inv = 1.0 / sum;
        let ln_sum = sum.ln();
        let scale = |(l, w): (&mut [f64], &mut [f64])| {
            for (l, w) in l.iter_mut().zip(w.iter_mut()) {
                *l -= ln_sum;
                *w *= inv;
            }
        };
        if parallel {
            self.log_weights.par_chunks_mut(CHUNK).zip(self.weights.par_chunks_mut(CHUNK)).for_each(scale);
        } else {
            self.log_weights.chunks_mut(CHUNK).zip(self.weights.chunks_mut(CHUNK)).for_each(scale);
        }
        Ok(())
    }

    /// Replaces the particle set by the particles at `indices` (a resampling),
    /// with equal weights.
    pub fn resample_from(&mut self, indices: &[usize]) -> Result<()> {
        self.resample_with_buffer(indices, &mut Vec::new())
    }

    /// As [`Self::resample_from`], gathering into `buffer`, which then holds
    /// the old particles (a filter that keeps it allocates nothing per step).
    pub fn resample_with_buffer(&mut self, indices: &[usize], buffer: &mut Vec<f64>) -> Result<()> {
        if indices.is_empty() {
            return Err(BeliefPlanError::EmptyBelief);
        }
        let n_old = self.len();
        if let Some(&bad) = indices.iter().find(|&&i| i >= n_old) {
            return Err(BeliefPlanError::param("resampling index", bad, format!("must be < N = {n_old}")));
        }
        let d = self.dim;
        let n = indices.len();
        buffer.clear();
        buffer.resize(n * d, 0.0);
        for (dst, &i) in buffer.chunks_exact_mut(d).zip(indices) {
            dst.copy_from_slice(&self.particles[i * d..(i + 1) * d]);
        }
        std::mem::swap(&mut self.particles, buffer);
        self.log_weights.clear();
        self.log_weights.resize(n, -(n as f64).ln());
        self.weights.clear();
        self.weights.resize(n, 1.0 / n as f64);
        Ok(())
    }

    /// The particle filter's double buffer: swaps the particle storage with
    /// `buffer`, which must hold as many values (N n_x, finite).
    pub(crate) fn swap_particles(&mut self, buffer: &mut Vec<f64>) {
        assert_eq!(buffer.len(), self.particles.len(), "particle buffer length");
        std::mem::swap(&mut self.particles, buffer);
    }

    /// Installs normalised log-weights and their linear weights (exp of
    /// them, summing to 1) by swapping with the caller's buffers (N each).
    pub(crate) fn swap_weights(&mut self, log_weights: &mut Vec<f64>, weights: &mut Vec<f64>) {
        assert!(log_weights.len() == self.len() && weights.len() == self.len(), "weight buffer length");
        std::mem::swap(&mut self.log_weights, log_weights);
        std::mem::swap(&mut self.weights, weights);
    }

    /// Equal weights 1 / N.
    pub(crate) fn set_equal_weights(&mut self) {
        let n = self.len() as f64;
        self.log_weights.fill(-n.ln());
        self.weights.fill(1.0 / n);
    }

    /// Number of particles N.
    pub fn len(&self) -> usize {
        self.log_weights.len()
    }
    /// Always false (a belief has at least one particle).
    pub fn is_empty(&self) -> bool {
        self.log_weights.is_empty()
    }
    /// n_x.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// All particles, row-major.
    pub fn particles(&self) -> &[f64] {
        &self.particles
    }
    /// Mutable particles (for the filter's prediction step).
    pub fn particles_mut(&mut self) -> &mut [f64] {
        &mut self.particles
    }
    /// Particle i.
    pub fn particle(&self, i: usize) -> &[f64] {
        &self.particles[i * self.dim..(i + 1) * self.dim]
    }
    /// Normalised weights (sum 1).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    /// Normalised log-weights (log-sum-exp 0).
    pub fn log_weights(&self) -> &[f64] {
        &self.log_weights
    }

    /// Weighted mean.
    pub fn mean(&self) -> DVector<f64> {
        let d = self.dim;
        DVector::from_vec(dispatch_dim!(d, mean_d(d, &self.particles, &self.weights)))
    }

    /// Weighted scatter about `point`: S = sum_i w_i (x^i - p)(x^i - p)^T.
    /// About the MAP this is the one matrix through which the particles enter
    /// the planner's cost. O(N n_x^2).
    pub fn scatter_about(&self, point: &DVector<f64>) -> Result<DMatrix<f64>> {
        check_len("scatter point", self.dim, point.len())?;
        check_finite("scatter point", point.as_slice())?;
        let d = self.dim;
        let upper = dispatch_dim!(d, scatter_d(d, &self.particles, &self.weights, point.as_slice()));
        let mut m = DMatrix::zeros(d, d);
        for j in 0..d {
            for k in j..d {
                m[(j, k)] = upper[j * d + k];
                m[(k, j)] = upper[j * d + k];
            }
        }
        Ok(m)
    }

    /// Weighted covariance about the mean.
    pub fn covariance(&self) -> DMatrix<f64> {
        self.scatter_about(&self.mean()).expect("mean has the belief's dimension")
    }

    /// Effective sample size 1 / sum w_i^2, in [1, N].
    pub fn effective_sample_size(&self) -> f64 {
        1.0 / self.weights.iter().map(|w| w * w).sum::<f64>()
    }

    /// P(b, r, x_g): the belief mass strictly within distance `radius` of `goal`.
    pub fn goal_probability(&self, goal: &[f64], radius: f64) -> Result<f64> {
        check_len("goal", self.dim, goal.len())?;
        check_finite("goal", goal)?;
        if !(radius > 0.0 && radius.is_finite()) {
            return Err(BeliefPlanError::param("goal radius", radius, "must be finite and > 0"));
        }
        let r2 = radius * radius;
        let p = self
            .particles
            .chunks_exact(self.dim)
            .zip(&self.weights)
            .filter(|(x, _)| x.iter().zip(goal).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() < r2)
            .map(|(_, w)| w)
            .sum::<f64>();
        Ok(p.min(1.0) + 0.0) // + 0.0 turns the empty sum's -0.0 into 0.0
    }

    /// The MAP estimate (the mode of the belief) with default settings.
    pub fn map_estimate(&self) -> DVector<f64> {
        MapEstimator::default().estimate(self)
    }

    /// The MAP estimate by the sampled estimator (`grid = false`; the
    /// default takes the binned KDE in 1 to 3 dimensions, [`MapEstimator::grid`]).
    pub fn map_estimate_sampled(&self) -> DVector<f64> {
        MapEstimator { grid: false, ..MapEstimator::default() }.estimate(self)
    }
}

/// Weighted mean; D = 0 means `dim` at run time (see `dispatch_dim`).
fn mean_d<const D: usize>(dim: usize, particles: &[f64], weights: &[f64]) -> Vec<f64> {
    let d = if D == 0 { dim } else { D };
    let mut m = vec![0.0; d];
    for (x, &w) in particles.chunks_exact(d).zip(weights) {
        for j in 0..d {
            m[j] += w * x[j];
        }
    }
    m
}

/// Upper triangle (row-major d x d) of sum_i w_i (x_i - p)(x_i - p)^T.
fn scatter_d<const D: usize>(dim: usize, particles: &[f64], weights: &[f64], p: &[f64]) -> Vec<f64> {
    let d = if D == 0 { dim } else { D };
    let p = &p[..d];
    let mut s = vec![0.0; d * d];
    let mut dev = vec![0.0; d];
    for (x, &w) in particles.chunks_exact(d).zip(weights) {
        for j in 0..d {
            dev[j] = x[j] - p[j];
        }
        for j in 0..d {
            let wj = w * dev[j];
            for k in j..d {
                s[j * d + k] += wj * dev[k];
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_near_the_largest_float_are_normalised() {
        let b = ParticleBelief::new(vec![0.0, 1.0, 2.0], 1, Some(vec![1e308, 1e308, 0.5e308])).unwrap();
        let w = b.weights();
        assert!((w[0] - 0.4).abs() < 1e-15 && (w[2] - 0.2).abs() < 1e-15, "{w:?}");
    }

    #[test]
    fn weights_normalise_and_log_weights_agree() {
        let b = ParticleBelief::new(vec![0.0, 1.0, 2.0], 1, Some(vec![1.0, 2.0, 1.0])).unwrap();
        assert!((b.weights().iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!((b.weights()[1] - 0.5).abs() < 1e-15);
        for (l, w) in b.log_weights().iter().zip(b.weights()) {
            assert!((l.exp() - w).abs() < 1e-15);
        }
        assert!((b.mean()[0] - 1.0).abs() < 1e-15);
        assert!((b.effective_sample_size() - 1.0 / (0.0625 + 0.25 + 0.0625)).abs() < 1e-12);
    }

    #[test]
    fn log_weight_updates_do_not_underflow() {
        let mut b = ParticleBelief::new(vec![0.0, 1.0], 1, None).unwrap();
        b.add_log_weights(&[-2000.0, -2001.0]).unwrap();
        let e = 1.0f64.exp();
        assert!((b.weights()[0] - e / (1.0 + e)).abs() < 1e-12);
        // All-zero likelihood is an error and leaves the belief unchanged.
        let before = b.weights().to_vec();
        assert_eq!(b.add_log_weights(&[f64::NEG_INFINITY; 2]), Err(BeliefPlanError::ZeroTotalWeight));
        assert_eq!(b.weights(), &before[..]);
        assert!(b.add_log_weights(&[f64::NAN, 0.0]).is_err());
    }

    #[test]
    fn scatter_about_point_includes_offset() {
        let b = ParticleBelief::new(vec![1.0, 0.0, 3.0, 0.0], 2, None).unwrap();
        let s = b.scatter_about(&DVector::from_vec(vec![1.0, 0.0])).unwrap();
        assert!((s[(0, 0)] - 2.0).abs() < 1e-15); // (0 + 4) / 2
        let c = b.covariance();
        assert!((c[(0, 0)] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn goal_probability_counts_mass_in_ball() {
        let b = ParticleBelief::new(vec![0.0, 0.0, 0.4, 0.0, 1.0, 0.0], 2, Some(vec![1.0, 1.0, 2.0])).unwrap();
        assert!((b.goal_probability(&[0.0, 0.0], 0.5).unwrap() - 0.5).abs() < 1e-15);
        assert!(b.goal_probability(&[0.0, 0.0], 0.0).is_err());
        assert!(b.goal_probability(&[0.0], 1.0).is_err());
        assert!(b.goal_probability(&[f64::NAN, 0.0], 1.0).is_err());
    }

    #[test]
    fn bad_input_is_named() {
        assert_eq!(ParticleBelief::new(vec![], 2, None).unwrap_err(), BeliefPlanError::EmptyBelief);
        assert!(matches!(ParticleBelief::new(vec![1.0, 2.0, 3.0], 2, None), Err(BeliefPlanError::Shape { .. })));
        assert!(matches!(ParticleBelief::new(vec![1.0, f64::NAN], 2, None), Err(BeliefPlanError::NonFinite { index: 1, .. })));
        assert!(matches!(
            ParticleBelief::new(vec![1.0, 2.0], 1, Some(vec![1.0, -1.0])),
            Err(BeliefPlanError::NegativeWeight { index: 1, .. })
        ));
        assert_eq!(ParticleBelief::new(vec![1.0, 2.0], 1, Some(vec![0.0, 0.0])).unwrap_err(), BeliefPlanError::ZeroTotalWeight);
        assert!(ParticleBelief::new(vec![1.0, 2.0], 1, Some(vec![1.0])).is_err());
        assert!(ParticleBelief::from_log_weights(vec![1.0, 2.0], 1, vec![f64::NEG_INFINITY; 2]).is_err());
    }
}
