//! Resampling schemes: each draws N indices with E(count_i) = N w_i in O(N).

use rand::Rng;

use crate::error::{BeliefPlanError, Result};

/// Which resampling scheme the filter uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResamplingScheme {
    /// One uniform offset, N evenly spaced points (lowest variance; the default).
    Systematic,
    /// One uniform in each of N strata.
    Stratified,
    /// floor(N w_i) copies, the remainder by systematic resampling of the residual weights.
    Residual,
    /// N independent draws (sorted uniforms by exponential spacings).
    Multinomial,
}

impl ResamplingScheme {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Systematic => "systematic",
            Self::Stratified => "stratified",
            Self::Residual => "residual",
            Self::Multinomial => "multinomial",
        }
    }
}

impl std::str::FromStr for ResamplingScheme {
    type Err = BeliefPlanError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "systematic" => Ok(Self::Systematic),
            "stratified" => Ok(Self::Stratified),
            "residual" => Ok(Self::Residual),
            "multinomial" => Ok(Self::Multinomial),
            other => {
                Err(BeliefPlanError::param("resampling scheme", other, "must be 'systematic', 'stratified', 'residual' or 'multinomial'"))
            }
        }
    }
}

/// Indices for the sorted points `u_k` in [0, 1) (non-decreasing) against the weights' CDF.
fn invert_cdf(weights: &[f64], points: impl Iterator<Item = f64>, out: &mut Vec<usize>) {
    let n = weights.len();
    let mut i = 0;
    let mut cum = weights[0];
    for u in points {
        while u >= cum && i < n - 1 {
            i += 1;
            cum += weights[i];
        }
        out.push(i);
    }
}

/// `count` indices drawn from normalised `weights` by `scheme`.
pub fn resample_indices<R: Rng + ?Sized>(weights: &[f64], count: usize, scheme: ResamplingScheme, rng: &mut R) -> Vec<usize> {
    let mut out = Vec::with_capacity(count);
    resample_indices_into(weights, count, scheme, rng, &mut out);
    out
}

/// As [`resample_indices`], into `out` (cleared; its capacity is reused, so a
/// filter that keeps `out` allocates nothing per step).
pub fn resample_indices_into<R: Rng + ?Sized>(weights: &[f64], count: usize, scheme: ResamplingScheme, rng: &mut R, out: &mut Vec<usize>) {
    out.clear();
    if weights.is_empty() || count == 0 {
        return;
    }
    let m = count as f64;
    match scheme {
        ResamplingScheme::Systematic => {
            let u0: f64 = rng.random();
            invert_cdf(weights, (0..count).map(|k| (k as f64 + u0) / m), out);
        }
        ResamplingScheme::Stratified => {
            let draws: Vec<f64> = (0..count).map(|k| (k as f64 + rng.random::<f64>()) / m).collect();
            invert_cdf(weights, draws.into_iter(), out);
        }
        ResamplingScheme::Multinomial => {
            // Sorted uniforms from normalised cumulative exponential spacings.
            let mut e: Vec<f64> = (0..=count).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
            let total: f64 = e.iter().sum();
            let mut acc = 0.0;
            for v in e.iter_mut() {
                acc += *v;
                *v = acc / total;
            }
            e.pop();
            invert_cdf(weights, e.into_iter(), out);
        }
        ResamplingScheme::Residual => {
            let mut residual = Vec::with_capacity(weights.len());
            for (i, &w) in weights.iter().enumerate() {
                let copies = (m * w).floor() as usize;
                out.extend(std::iter::repeat_n(i, copies));
                residual.push(m * w - copies as f64);
            }
            let rest = count.saturating_sub(out.len());
            if rest > 0 {
                let total: f64 = residual.iter().sum();
                if total > 0.0 {
                    residual.iter_mut().for_each(|r| *r /= total);
                    let u0: f64 = rng.random();
                    invert_cdf(&residual, (0..rest).map(|k| (k as f64 + u0) / rest as f64), out);
                } else {
                    out.extend(std::iter::repeat_n(weights.len() - 1, rest));
                }
            }
            out.truncate(count);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};

    const SCHEMES: [ResamplingScheme; 4] =
        [ResamplingScheme::Systematic, ResamplingScheme::Stratified, ResamplingScheme::Residual, ResamplingScheme::Multinomial];

    #[test]
    fn every_scheme_is_unbiased() {
        // E[count_i] = N w_i: average counts over many resamplings.
        let w = [0.05, 0.3, 0.15, 0.5];
        let n = 40;
        let reps = 4000;
        for scheme in SCHEMES {
            let mut rng = StdRng::seed_from_u64(9);
            let mut counts = [0.0; 4];
            for _ in 0..reps {
                let idx = resample_indices(&w, n, scheme, &mut rng);
                assert_eq!(idx.len(), n);
                for i in idx {
                    counts[i] += 1.0;
                }
            }
            for (c, wi) in counts.iter().zip(&w) {
                let mean = c / reps as f64;
                assert!((mean - n as f64 * wi).abs() < 0.15, "{scheme:?}: mean count {mean} vs {}", n as f64 * wi);
            }
        }
    }

    #[test]
    fn low_variance_schemes_keep_floor_copies() {
        // Systematic and residual always give floor(N w) or ceil(N w) / at least floor(N w) copies.
        let w = [0.125, 0.375, 0.5];
        let mut rng = StdRng::seed_from_u64(1);
        for scheme in [ResamplingScheme::Systematic, ResamplingScheme::Residual] {
            for _ in 0..100 {
                let idx = resample_indices(&w, 8, scheme, &mut rng);
                let c: Vec<usize> = (0..3).map(|i| idx.iter().filter(|&&j| j == i).count()).collect();
                assert_eq!(c, vec![1, 3, 4], "{scheme:?}");
            }
        }
    }

    #[test]
    fn zero_weight_particles_are_never_drawn() {
        let w = [0.0, 0.5, 0.0, 0.5, 0.0];
        let mut rng = StdRng::seed_from_u64(2);
        for scheme in SCHEMES {
            let idx = resample_indices(&w, 1000, scheme, &mut rng);
            assert!(idx.iter().all(|&i| i == 1 || i == 3), "{scheme:?}");
        }
    }

    #[test]
    fn names_round_trip() {
        for scheme in SCHEMES {
            assert_eq!(scheme.name().parse::<ResamplingScheme>().unwrap(), scheme);
        }
        assert!("bootstrap".parse::<ResamplingScheme>().is_err());
    }
}
