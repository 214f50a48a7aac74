//! Gaussian mixtures: the initial beliefs of the scenarios, sampled into
//! particle sets with a seed.

use nalgebra::{DMatrix, DVector};
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::StandardNormal;

use super::particle_belief::ParticleBelief;
use crate::error::{check_finite, check_len, try_with_capacity, BeliefPlanError, Result};

/// The most particles [`GaussianMixture::sample`] draws (memory: 8 n_x bytes each).
pub const MAX_PARTICLES: usize = 100_000_000;

/// A mixture sum_k pi_k N(mean_k, cov_k).
#[derive(Debug, Clone)]
pub struct GaussianMixture {
    weights: Vec<f64>,
    means: Vec<DVector<f64>>,
    chols: Vec<DMatrix<f64>>,
    covs: Vec<DMatrix<f64>>,
}

impl GaussianMixture {
    /// Components (weight, mean, covariance); weights are normalised,
    /// covariances must be symmetric positive semi-definite.
    pub fn new(components: Vec<(f64, DVector<f64>, DMatrix<f64>)>) -> Result<Self> {
        if components.is_empty() {
            return Err(BeliefPlanError::param("mixture components", 0, "need at least one component"));
        }
        let dim = components[0].1.len();
        if dim == 0 {
            return Err(BeliefPlanError::param("mixture dimension", 0, "must be >= 1"));
        }
        let mut weights = Vec::new();
        let mut means = Vec::new();
        let mut chols = Vec::new();
        let mut covs = Vec::new();
        for (k, (w, m, c)) in components.into_iter().enumerate() {
            if !(w >= 0.0 && w.is_finite()) {
                return Err(BeliefPlanError::param(format!("mixture weight {k}"), w, "must be finite and >= 0"));
            }
            check_len(&format!("mixture mean {k}"), dim, m.len())?;
            check_finite(&format!("mixture mean {k}"), m.as_slice())?;
            if c.nrows() != dim || c.ncols() != dim {
                return Err(BeliefPlanError::shape(
                    format!("mixture covariance {k}"),
                    format!("{dim}x{dim}"),
                    format!("{}x{}", c.nrows(), c.ncols()),
                ));
            }
            check_finite(&format!("mixture covariance {k}"), c.as_slice())?;
            crate::models::dynamics::check_psd(&format!("mixture covariance {k}"), &c)?;
            // Factor via the symmetric eigendecomposition (works for PSD, singular included).
            let eig = c.clone().symmetric_eigen();
            let sq = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
            let l = &eig.eigenvectors * DMatrix::from_diagonal(&sq);
            // Finite entries can still overflow in the factorisation or in a
            // sample (mean + L z, |z| up to ~10): refused here, not by `sample`.
            let reach_finite = (0..dim).all(|i| (m[i].abs() + 10.0 * l.row(i).iter().map(|v| v.abs()).sum::<f64>()).is_finite());
            if !reach_finite {
                return Err(BeliefPlanError::param(
                    format!("mixture covariance {k}"),
                    c.amax(),
                    "is too large: its factor or its samples overflow f64",
                ));
            }
            weights.push(w);
            means.push(m);
            chols.push(l);
            covs.push(c);
        }
        let total: f64 = weights.iter().sum();
        if !(total > 0.0) {
            return Err(BeliefPlanError::ZeroTotalWeight);
        }
        weights.iter_mut().for_each(|w| *w /= total);
        Ok(Self { weights, means, chols, covs })
    }

    /// The paper's light-dark initial belief: equal mixture of N((1.75, 0), 0.0625 I)
    /// and N((2, 0.5), 0.0625 I).
    pub fn light_dark() -> Self {
        let c = DMatrix::identity(2, 2) * 0.0625;
        Self::new(vec![(0.5, DVector::from_vec(vec![1.75, 0.0]), c.clone()), (0.5, DVector::from_vec(vec![2.0, 0.5]), c)])
            .expect("valid constants")
    }

    pub fn dim(&self) -> usize {
        self.means[0].len()
    }
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    pub fn means(&self) -> &[DVector<f64>] {
        &self.means
    }
    pub fn covariances(&self) -> &[DMatrix<f64>] {
        &self.covs
    }

    /// Draws one state.
    pub fn sample_one<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let mut k = self.weights.len() - 1;
        for (i, w) in self.weights.iter().enumerate() {
            acc += w;
            if u < acc {
                k = i;
                break;
            }
        }
        let d = self.dim();
        let z = DVector::from_iterator(d, (0..d).map(|_| rng.sample::<f64, _>(StandardNormal)));
        &self.means[k] + &self.chols[k] * z
    }

    /// N equally weighted particles drawn with `seed` (same seed, same particles).
    pub fn sample(&self, n: usize, seed: u64) -> Result<ParticleBelief> {
        if n == 0 {
            return Err(BeliefPlanError::EmptyBelief);
        }
        if n > MAX_PARTICLES {
            return Err(BeliefPlanError::param("number of particles", n, format!("must be at most {MAX_PARTICLES}")));
        }
        let mut rng = StdRng::seed_from_u64(seed);
        let d = self.dim();
        let mut pts = try_with_capacity(&format!("{n} particles of dimension {d}"), n.saturating_mul(d))?;
        for _ in 0..n {
            pts.extend(self.sample_one(&mut rng).iter());
        }
        ParticleBelief::new(pts, d, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_is_seeded_and_matches_moments() {
        let g = GaussianMixture::light_dark();
        let a = g.sample(20_000, 5).unwrap();
        let b = g.sample(20_000, 5).unwrap();
        let c = g.sample(20_000, 6).unwrap();
        assert_eq!(a.particles(), b.particles());
        assert_ne!(a.particles(), c.particles());
        let m = a.mean();
        assert!((m[0] - 1.875).abs() < 0.01 && (m[1] - 0.25).abs() < 0.01, "mean {m}");
        // Var of x1: 0.0625 + 0.125^2 = 0.078125.
        let cov = a.covariance();
        assert!((cov[(0, 0)] - 0.078125).abs() < 0.003, "cov {cov}");
    }

    #[test]
    fn rejects_bad_components() {
        assert!(GaussianMixture::new(vec![]).is_err());
        let i = DMatrix::identity(2, 2);
        assert!(GaussianMixture::new(vec![(1.0, DVector::zeros(2), -i.clone())]).is_err());
        assert!(GaussianMixture::new(vec![(0.0, DVector::zeros(2), i.clone())]).is_err());
        assert!(GaussianMixture::new(vec![(1.0, DVector::zeros(3), i.clone())]).is_err());
        assert!(GaussianMixture::light_dark().sample(0, 1).is_err());
        // Finite, PSD, but its factor overflows (the eigenvalue 2e308): refused, naming it.
        let huge = DMatrix::from_element(2, 2, 1e308);
        let e = GaussianMixture::new(vec![(1.0, DVector::zeros(2), huge)]).unwrap_err().to_string();
        assert!(e.contains("mixture covariance 0") && e.contains("overflow"), "{e}");
        // As large as still samples: accepted, and its samples are finite.
        let big = DMatrix::identity(2, 2) * 1e300;
        let g = GaussianMixture::new(vec![(1.0, DVector::from_vec(vec![1e150, 0.0]), big)]).unwrap();
        assert!(g.sample(100, 3).unwrap().particles().iter().all(|v| v.is_finite()));
    }
}
