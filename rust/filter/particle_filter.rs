//! The bootstrap particle filter of the closed loop: predict through the
//! motion model with sampled process noise, weight by the observation
//! likelihood (log-weights), resample when the effective sample size drops.
//!
//! Reproducible: the filter owns a seeded RNG; the prediction draws its noise
//! in fixed chunks of particles, each from an RNG seeded by (filter draw,
//! chunk index), so the result is the same with one thread or many.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{rngs::SmallRng, rngs::StdRng, Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;

use super::resampling::{resample_indices_into, ResamplingScheme};
use crate::belief::ParticleBelief;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::angle::wrap_angle;
use crate::models::{Dynamics, InformationModel};

/// Particles per chunk of parallel work (and per RNG stream).
const CHUNK: usize = 4096;

/// Settings of the particle filter.
///
/// | field | default | meaning |
/// |---|---|---|
/// | `ess_threshold` | 0.5 | resample when ESS / N falls below it; in (0, 1], 1 resamples every step |
/// | `scheme` | systematic | resampling scheme |
/// | `roughening` | 0 | after resampling, jitter with std `roughening * spread_j * N^(-1/d)` per axis (Gordon et al.); 0 is off |
/// | `parallel_threshold` | 20000 | use rayon from this many particles on |
#[derive(Debug, Clone, PartialEq)]
pub struct FilterSettings {
    pub ess_threshold: f64,
    pub scheme: ResamplingScheme,
    pub roughening: f64,
    pub parallel_threshold: usize,
}

impl Default for FilterSettings {
    fn default() -> Self {
        Self { ess_threshold: 0.5, scheme: ResamplingScheme::Systematic, roughening: 0.0, parallel_threshold: 20_000 }
    }
}

impl FilterSettings {
    pub fn validate(&self) -> Result<()> {
        if !(self.ess_threshold > 0.0 && self.ess_threshold <= 1.0) {
            return Err(BeliefPlanError::param("ess_threshold", self.ess_threshold, "must be in (0, 1]"));
        }
        if !(self.roughening >= 0.0 && self.roughening.is_finite()) {
            return Err(BeliefPlanError::param("roughening", self.roughening, "must be finite and >= 0"));
        }
        Ok(())
    }
}

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    /// ESS / N after weighting, before any resampling.
    pub ess_fraction: f64,
    /// Whether the particles were resampled.
    pub resampled: bool,
    /// log of the average likelihood, log sum_i w_i p(z | x_i) (up to the Gaussian constant).
    pub log_evidence: f64,
}

/// The particle filter (owns its models and a seeded RNG).
#[derive(Debug, Clone)]
pub struct ParticleFilter {
    dynamics: Arc<dyn Dynamics>,
    sensor: Arc<dyn InformationModel>,
    settings: FilterSettings,
    rng: StdRng,
    noise_factor: DMatrix<f64>,
    // Buffers kept between steps (no per-step allocation of N-sized arrays).
    indices: Vec<usize>,
    gather: Vec<f64>,
    saved: Vec<f64>,
    loglik: Vec<f64>,
    noise: Vec<f64>,
}

impl ParticleFilter {
    pub fn new(dynamics: Arc<dyn Dynamics>, sensor: Arc<dyn InformationModel>, settings: FilterSettings, seed: u64) -> Result<Self> {
        settings.validate()?;
        if sensor.state_dim() != dynamics.state_dim() {
            return Err(BeliefPlanError::shape("sensor state dimension", dynamics.state_dim(), sensor.state_dim()));
        }
        let q = dynamics.process_noise_covariance();
        let eig = q.clone().symmetric_eigen();
        let noise_factor = &eig.eigenvectors * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()));
        Ok(Self {
            dynamics,
            sensor,
            settings,
            rng: StdRng::seed_from_u64(seed),
            noise_factor,
            indices: Vec::new(),
            gather: Vec::new(),
            saved: Vec::new(),
            loglik: Vec::new(),
            noise: Vec::new(),
        })
    }

    pub fn settings(&self) -> &FilterSettings {
        &self.settings
    }

    fn check_belief(&self, belief: &ParticleBelief) -> Result<()> {
        check_len("belief dimension", self.dynamics.state_dim(), belief.dim())
    }

    /// Prediction: x_i <- f(x_i, u, w_i), w_i ~ N(0, Q), for every particle.
    /// The noise is drawn chunk by chunk (one RNG stream per chunk), then the
    /// particles are stepped per chunk, or in one call when the model asks
    /// for it ([`Dynamics::steps_in_one_batch`]): the same result either way.
    pub fn predict(&mut self, belief: &mut ParticleBelief, u: &[f64]) -> Result<()> {
        self.check_belief(belief)?;
        check_len("control", self.dynamics.control_dim(), u.len())?;
        check_finite("control", u)?;
        let d = belief.dim();
        let nw = self.dynamics.noise_dim();
        let base: u64 = self.rng.random();
        let n = belief.len();
        let parallel = n >= self.settings.parallel_threshold;
        let factor = &self.noise_factor;
        let draw = |(chunk_index, chunk): (usize, &mut [f64])| {
            // A fast generator per chunk (Xoshiro256++), seeded from the filter's own stream.
            let mut rng = SmallRng::seed_from_u64(base ^ (chunk_index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            // Particle by particle: w = L xi.
            let mut xi = vec![0.0; nw];
            for wp in chunk.chunks_exact_mut(nw) {
                for v in xi.iter_mut() {
                    *v = rng.sample(StandardNormal);
                }
                for (i, wi) in wp.iter_mut().enumerate() {
                    *wi = (0..nw).map(|j| factor[(i, j)] * xi[j]).sum();
                }
            }
        };
        let mut noise = std::mem::take(&mut self.noise);
        noise.clear();
        noise.resize(n * nw, 0.0);
        if parallel {
            noise.par_chunks_mut(CHUNK * nw).enumerate().for_each(draw);
        } else {
            noise.chunks_mut(CHUNK * nw).enumerate().for_each(draw);
        }
        let dynamics = self.dynamics.as_ref();
        let uvec = DVector::from_column_slice(u);
        let step = |(chunk, w): (&mut [f64], &[f64])| {
            dynamics.step_particles(chunk, &uvec, w);
            let angles = dynamics.angles();
            if !angles.is_empty() {
                for p in chunk.chunks_exact_mut(d) {
                    for &i in angles {
                        p[i] = wrap_angle(p[i]);
                    }
                }
            }
        };
        // Keep the particles to restore them if the model diverges (or a later update fails in `step`).
        self.saved.clear();
        self.saved.extend_from_slice(belief.particles());
        let particles = belief.particles_mut();
        if dynamics.steps_in_one_batch() {
            step((particles, &noise));
        } else if parallel {
            particles.par_chunks_mut(CHUNK * d).zip(noise.par_chunks(CHUNK * nw)).for_each(step);
        } else {
            particles.chunks_mut(CHUNK * d).zip(noise.chunks(CHUNK * nw)).for_each(step);
        }
        self.noise = noise;
        if let Some(i) = belief.particles().iter().position(|v| !v.is_finite()) {
            belief.particles_mut().copy_from_slice(&self.saved);
            return Err(BeliefPlanError::NonFinite {
                what: "predicted particles (the motion model diverged; the belief was left unchanged)".into(),
                index: i,
            });
        }
        Ok(())
    }

    /// Log-likelihood of `z` at every particle.
    pub fn log_likelihoods(&self, belief: &ParticleBelief, z: &[f64]) -> Result<Vec<f64>> {
        let mut out = Vec::new();
        self.log_likelihoods_into(belief, z, &mut out)?;
        Ok(out)
    }

    fn log_likelihoods_into(&self, belief: &ParticleBelief, z: &[f64], out: &mut Vec<f64>) -> Result<()> {
        self.check_belief(belief)?;
        check_len("observation", self.sensor.observation_dim(), z.len())?;
        check_finite("observation", z)?;
        let d = belief.dim();
        let sensor = self.sensor.as_ref();
        out.clear();
        out.resize(belief.len(), 0.0);
        let work = |(xs, ls): (&[f64], &mut [f64])| {
            let mut x = DVector::zeros(d);
            for (p, l) in xs.chunks_exact(d).zip(ls.iter_mut()) {
                x.copy_from_slice(p);
                *l = sensor.log_likelihood(&x, z);
            }
        };
        if belief.len() >= self.settings.parallel_threshold && !sensor.single_threaded() {
            belief.particles().par_chunks(CHUNK * d).zip(out.par_chunks_mut(CHUNK)).for_each(work);
        } else {
            belief.particles().chunks(CHUNK * d).zip(out.chunks_mut(CHUNK)).for_each(work);
        }
        Ok(())
    }

    /// Bayesian update with observation `z`, then resampling if ESS / N <
    /// `ess_threshold`. Depletion (every particle gives z zero likelihood, or a
    /// NaN likelihood) is `ParticleDepletion` and leaves the belief unchanged.
    pub fn update(&mut self, belief: &mut ParticleBelief, z: &[f64]) -> Result<UpdateReport> {
        let mut ll = std::mem::take(&mut self.loglik);
        let result = self.update_with(belief, z, &mut ll);
        self.loglik = ll;
        result
    }

    fn update_with(&mut self, belief: &mut ParticleBelief, z: &[f64], ll: &mut Vec<f64>) -> Result<UpdateReport> {
        self.log_likelihoods_into(belief, z, ll)?;
        if let Some(i) = ll.iter().position(|v| v.is_nan() || *v == f64::INFINITY) {
            return Err(BeliefPlanError::ParticleDepletion(format!("the likelihood of particle {i} is not a number")));
        }
        // log evidence = logsumexp(log w + ll)
        let max = belief.log_weights().iter().zip(ll.iter()).map(|(a, b)| a + b).fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return Err(BeliefPlanError::ParticleDepletion("every particle gives the observation zero likelihood".into()));
        }
        let log_evidence = max + belief.log_weights().iter().zip(ll.iter()).map(|(a, b)| (a + b - max).exp()).sum::<f64>().ln();
        belief.add_log_weights(ll).map_err(|e| BeliefPlanError::ParticleDepletion(format!("the weight update failed: {e}")))?;
        let n = belief.len();
        let ess_fraction = belief.effective_sample_size() / n as f64;
        let resampled = ess_fraction < self.settings.ess_threshold;
        if resampled {
            self.resample(belief)?;
        }
        Ok(UpdateReport { ess_fraction, resampled, log_evidence })
    }

    /// Resamples now (N particles, equal weights), then roughens if set.
    pub fn resample(&mut self, belief: &mut ParticleBelief) -> Result<()> {
        let n = belief.len();
        resample_indices_into(belief.weights(), n, self.settings.scheme, &mut self.rng, &mut self.indices);
        belief.resample_with_buffer(&self.indices, &mut self.gather)?;
        if self.settings.roughening > 0.0 {
            let d = belief.dim();
            let mut lo = vec![f64::INFINITY; d];
            let mut hi = vec![f64::NEG_INFINITY; d];
            for p in belief.particles().chunks_exact(d) {
                for j in 0..d {
                    lo[j] = lo[j].min(p[j]);
                    hi[j] = hi[j].max(p[j]);
                }
            }
            let scale = self.settings.roughening * (n as f64).powf(-1.0 / d as f64);
            let sd: Vec<f64> = (0..d).map(|j| scale * (hi[j] - lo[j])).collect();
            let rng = &mut self.rng;
            for p in belief.particles_mut().chunks_exact_mut(d) {
                for j in 0..d {
                    p[j] += sd[j] * rng.sample::<f64, _>(StandardNormal);
                }
            }
        }
        Ok(())
    }

    /// predict(u), then update(z).
    pub fn step(&mut self, belief: &mut ParticleBelief, u: &[f64], z: &[f64]) -> Result<UpdateReport> {
        // Check the observation before moving anything; `predict` keeps the
        // particles, to restore them if the update still fails (depletion).
        check_len("observation", self.sensor.observation_dim(), z.len())?;
        check_finite("observation", z)?;
        self.predict(belief, u)?;
        match self.update(belief, z) {
            Ok(r) => Ok(r),
            Err(e) => {
                belief.particles_mut().copy_from_slice(&self.saved);
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::GaussianMixture;
    use crate::models::LinearDynamics;

    /// Linear-Gaussian sensor z = x + v, v ~ N(0, r I): the Kalman filter is exact.
    #[derive(Debug)]
    struct Position {
        r: f64,
    }
    impl InformationModel for Position {
        fn state_dim(&self) -> usize {
            2
        }
        fn observation_dim(&self) -> usize {
            2
        }
        fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
            z.copy_from(x);
        }
        fn observation_jacobian(&self, _x: &DVector<f64>, h: &mut DMatrix<f64>) {
            h.fill_with_identity();
        }
        fn noise_covariance(&self, _x: &DVector<f64>, r: &mut DMatrix<f64>) {
            r.fill_with_identity();
            *r *= self.r;
        }
        fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
            self.noise_covariance(x, r)
        }
        fn information_weight_gradient(&self, _x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
            dw.iter_mut().for_each(|d| d.fill(0.0));
        }
    }

    fn filter(q: f64, r: f64, seed: u64, settings: FilterSettings) -> ParticleFilter {
        ParticleFilter::new(Arc::new(LinearDynamics::light_dark(q).unwrap()), Arc::new(Position { r }), settings, seed).unwrap()
    }

    #[test]
    fn gaussian_case_matches_the_kalman_filter() {
        // Prior N(m0, P0), x' = x + u + w (Q), z = x' + v (R): compare mean and covariance.
        let (q, r) = (0.04, 0.09);
        let m0 = DVector::from_vec(vec![1.0, -0.5]);
        let p0 = DMatrix::from_row_slice(2, 2, &[0.25, 0.05, 0.05, 0.16]);
        let mut b = GaussianMixture::new(vec![(1.0, m0.clone(), p0.clone())]).unwrap().sample(200_000, 4).unwrap();
        let mut f = filter(q, r, 5, FilterSettings::default());
        let u = [0.3, 0.1];
        let z = [1.5, -0.2];
        f.predict(&mut b, &u).unwrap();
        let report = f.update(&mut b, &z).unwrap();
        // Kalman.
        let mp = &m0 + DVector::from_column_slice(&u);
        let pp = &p0 + DMatrix::identity(2, 2) * q;
        let s = &pp + DMatrix::identity(2, 2) * r;
        let k = &pp * s.try_inverse().unwrap();
        let m = &mp + &k * (DVector::from_column_slice(&z) - &mp);
        let p = (DMatrix::identity(2, 2) - &k) * &pp;
        let (bm, bc) = (b.mean(), b.covariance());
        assert!((bm - &m).amax() < 0.01, "mean {} vs kalman {}", b.mean(), m);
        assert!((bc - &p).amax() < 0.01, "cov {} vs kalman {}", b.covariance(), p);
        assert!(report.ess_fraction > 0.0 && report.ess_fraction <= 1.0);
    }

    #[test]
    fn resamples_only_below_the_ess_threshold() {
        let mut b = GaussianMixture::light_dark().sample(2000, 1).unwrap();
        let mut f = filter(1e-4, 1.0, 2, FilterSettings::default());
        // A vague observation barely changes the weights: no resampling.
        let r1 = f.update(&mut b, &[1.9, 0.25]).unwrap();
        assert!(r1.ess_fraction > 0.5 && !r1.resampled);
        assert!(b.weights().iter().any(|&w| (w - 1.0 / 2000.0).abs() > 1e-9));
        // A sharp one collapses the ESS: resampled to equal weights.
        let mut f2 = filter(1e-4, 1e-3, 2, FilterSettings::default());
        let r2 = f2.update(&mut b, &[1.75, 0.0]).unwrap();
        assert!(r2.resampled && r2.ess_fraction < 0.5);
        assert!(b.weights().iter().all(|&w| (w - 1.0 / 2000.0).abs() < 1e-15));
        assert_eq!(b.len(), 2000);
        // ess_threshold = 1 resamples at every update.
        let mut f3 = filter(1e-4, 1.0, 2, FilterSettings { ess_threshold: 1.0, ..Default::default() });
        assert!(f3.update(&mut b, &[1.9, 0.25]).unwrap().resampled);
    }

    #[test]
    fn same_seed_same_particles_any_thread_count() {
        let run = |parallel_threshold: usize| {
            let mut b = GaussianMixture::light_dark().sample(30_000, 1).unwrap();
            let mut f = filter(0.01, 0.1, 77, FilterSettings { parallel_threshold, ..Default::default() });
            for t in 0..3 {
                f.step(&mut b, &[0.1, -0.1], &[1.9 + 0.1 * t as f64, 0.2]).unwrap();
            }
            b
        };
        let serial = run(usize::MAX);
        let parallel = run(1);
        assert_eq!(serial.particles(), parallel.particles());
        assert_eq!(serial.weights(), parallel.weights());
        let other = {
            let mut b = GaussianMixture::light_dark().sample(30_000, 1).unwrap();
            let mut f = filter(0.01, 0.1, 78, FilterSettings::default());
            f.step(&mut b, &[0.1, -0.1], &[1.9, 0.2]).unwrap();
            b
        };
        assert_ne!(serial.particles(), other.particles());
    }

    #[test]
    fn a_model_that_steps_in_one_batch_gets_one_call_and_the_same_particles() {
        /// Light-dark's motion model, stepped in one batch, counting the calls.
        #[derive(Debug)]
        struct OneBatch(LinearDynamics, std::sync::atomic::AtomicUsize);
        impl Dynamics for OneBatch {
            fn state_dim(&self) -> usize {
                2
            }
            fn control_dim(&self) -> usize {
                2
            }
            fn noise_dim(&self) -> usize {
                2
            }
            fn step(&self, x: &DVector<f64>, u: &DVector<f64>, out: &mut DVector<f64>) {
                self.0.step(x, u, out)
            }
            fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
                self.0.jacobians(x, u, a, b)
            }
            fn noise_input(&self, x: &DVector<f64>, u: &DVector<f64>, g: &mut DMatrix<f64>) {
                self.0.noise_input(x, u, g)
            }
            fn process_noise_covariance(&self) -> &DMatrix<f64> {
                self.0.process_noise_covariance()
            }
            fn step_particles(&self, particles: &mut [f64], u: &DVector<f64>, w: &[f64]) {
                self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                self.0.step_particles(particles, u, w)
            }
            fn steps_in_one_batch(&self) -> bool {
                true
            }
        }
        let n = 3 * CHUNK + 17;
        let model = Arc::new(OneBatch(LinearDynamics::light_dark(0.01).unwrap(), Default::default()));
        let mut one = GaussianMixture::light_dark().sample(n, 1).unwrap();
        let mut chunked = one.clone();
        let settings = FilterSettings { parallel_threshold: 1, ..Default::default() };
        let mut f = ParticleFilter::new(model.clone(), Arc::new(Position { r: 0.1 }), settings.clone(), 7).unwrap();
        f.predict(&mut one, &[0.1, -0.2]).unwrap();
        f.predict(&mut one, &[0.1, -0.2]).unwrap();
        assert_eq!(model.1.load(std::sync::atomic::Ordering::Relaxed), 2, "one call per prediction");
        let mut g = filter(0.01, 0.1, 7, settings);
        g.predict(&mut chunked, &[0.1, -0.2]).unwrap();
        g.predict(&mut chunked, &[0.1, -0.2]).unwrap();
        assert_eq!(one.particles(), chunked.particles());
    }

    #[test]
    fn depletion_and_bad_observations_are_errors_and_leave_the_belief() {
        #[derive(Debug)]
        struct Never;
        impl InformationModel for Never {
            fn state_dim(&self) -> usize {
                2
            }
            fn observation_dim(&self) -> usize {
                2
            }
            fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
                z.copy_from(x);
            }
            fn observation_jacobian(&self, _x: &DVector<f64>, h: &mut DMatrix<f64>) {
                h.fill_with_identity();
            }
            fn noise_covariance(&self, _x: &DVector<f64>, r: &mut DMatrix<f64>) {
                r.fill(0.0); // singular: zero likelihood everywhere off the particle
            }
            fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
                self.noise_covariance(x, r)
            }
            fn information_weight_gradient(&self, _x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
                dw.iter_mut().for_each(|d| d.fill(0.0));
            }
        }
        let mut b = GaussianMixture::light_dark().sample(500, 1).unwrap();
        let before = b.clone();
        let mut f = ParticleFilter::new(Arc::new(LinearDynamics::light_dark(1e-4).unwrap()), Arc::new(Never), FilterSettings::default(), 1)
            .unwrap();
        assert!(matches!(f.step(&mut b, &[0.0, 0.0], &[1.0, 1.0]), Err(BeliefPlanError::ParticleDepletion(_))));
        assert_eq!(b.particles(), before.particles());
        let mut f = filter(1e-4, 0.1, 1, FilterSettings::default());
        assert!(matches!(f.update(&mut b, &[f64::NAN, 0.0]), Err(BeliefPlanError::NonFinite { .. })));
        assert!(matches!(f.update(&mut b, &[1.0]), Err(BeliefPlanError::Shape { .. })));
        assert!(f.predict(&mut b, &[f64::INFINITY, 0.0]).is_err());
        assert_eq!(b.weights(), before.weights());
        // An observation far out in the tail is not depletion: log-weights keep it finite.
        let r = f.update(&mut b, &[40.0, -30.0]).unwrap();
        assert!(r.log_evidence.is_finite() && b.weights().iter().all(|w| w.is_finite()));
    }

    #[test]
    fn settings_are_validated_and_roughening_spreads_duplicates() {
        assert!(FilterSettings { ess_threshold: 0.0, ..Default::default() }.validate().is_err());
        assert!(FilterSettings { ess_threshold: 1.5, ..Default::default() }.validate().is_err());
        assert!(FilterSettings { roughening: -1.0, ..Default::default() }.validate().is_err());
        let mut b = GaussianMixture::light_dark().sample(1000, 1).unwrap();
        let mut f = filter(1e-4, 1e-4, 3, FilterSettings { roughening: 0.2, ..Default::default() });
        f.update(&mut b, &[1.75, 0.0]).unwrap();
        let mut xs: Vec<f64> = b.particles().chunks_exact(2).map(|p| p[0]).collect();
        xs.sort_by(|a, c| a.partial_cmp(c).unwrap());
        xs.dedup();
        assert!(xs.len() > 900, "roughening leaves no exact duplicates ({} distinct)", xs.len());
    }
}
