//! The true system of a closed-loop simulation: a hidden state stepped with
//! sampled process noise, observed through the sensor's noise.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::StandardNormal;

use crate::belief::GaussianMixture;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::{Dynamics, InformationModel};

/// The simulated robot (its state is what the belief tries to track).
#[derive(Debug, Clone)]
pub struct TrueSystem {
    dynamics: Arc<dyn Dynamics>,
    sensor: Arc<dyn InformationModel>,
    state: DVector<f64>,
    rng: StdRng,
    noise_factor: DMatrix<f64>,
}

impl TrueSystem {
    /// Starts at `state`; `seed` drives process and observation noise.
    pub fn new(dynamics: Arc<dyn Dynamics>, sensor: Arc<dyn InformationModel>, state: DVector<f64>, seed: u64) -> Result<Self> {
        check_len("true state", dynamics.state_dim(), state.len())?;
        check_finite("true state", state.as_slice())?;
        if sensor.state_dim() != dynamics.state_dim() {
            return Err(BeliefPlanError::shape("sensor state dimension", dynamics.state_dim(), sensor.state_dim()));
        }
        let eig = dynamics.process_noise_covariance().clone().symmetric_eigen();
        let noise_factor = &eig.eigenvectors * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()));
        Ok(Self { dynamics, sensor, state, rng: StdRng::seed_from_u64(seed), noise_factor })
    }

    /// Starts at a state drawn from `initial` (the initial belief's
    /// distribution) with `seed`, which then drives the noise.
    pub fn sample_from(
        dynamics: Arc<dyn Dynamics>,
        sensor: Arc<dyn InformationModel>,
        initial: &GaussianMixture,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = StdRng::seed_from_u64(seed);
        let state = initial.sample_one(&mut rng);
        let mut s = Self::new(dynamics, sensor, state, 0)?;
        s.rng = rng;
        Ok(s)
    }

    pub fn state(&self) -> &DVector<f64> {
        &self.state
    }

    /// Applies `u` with a process-noise draw; returns the new state.
    pub fn step(&mut self, u: &[f64]) -> Result<&DVector<f64>> {
        check_len("control", self.dynamics.control_dim(), u.len())?;
        check_finite("control", u)?;
        let nw = self.dynamics.noise_dim();
        let xi = DVector::from_iterator(nw, (0..nw).map(|_| self.rng.sample::<f64, _>(StandardNormal)));
        let w = &self.noise_factor * xi;
        let mut out = DVector::zeros(self.state.len());
        self.dynamics.step_with_noise(&self.state, &DVector::from_column_slice(u), &w, &mut out);
        if let Some(i) = out.iter().position(|v| !v.is_finite()) {
            return Err(BeliefPlanError::NonFinite { what: "true state after the step (the motion model diverged)".into(), index: i });
        }
        for &i in self.dynamics.angles() {
            out[i] = crate::models::angle::wrap_angle(out[i]);
        }
        self.state = out;
        Ok(&self.state)
    }

    /// An observation of the current state with the sensor's noise.
    pub fn observe(&mut self) -> DVector<f64> {
        let nz = self.sensor.observation_dim();
        let xi: Vec<f64> = (0..nz).map(|_| self.rng.sample::<f64, _>(StandardNormal)).collect();
        let mut z = DVector::zeros(nz);
        self.sensor.sample_observation(&self.state, &xi, &mut z);
        z
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{LightDarkSensor, LinearDynamics};

    #[test]
    fn noise_has_the_model_statistics_and_seeds_repeat() {
        let dyn_ = Arc::new(LinearDynamics::light_dark(0.01).unwrap());
        let sensor = Arc::new(LightDarkSensor::paper());
        let mut s = TrueSystem::new(dyn_.clone(), sensor.clone(), DVector::from_vec(vec![4.0, 0.0]), 3).unwrap();
        // Observations at x1 = 4: variance 1 / 9.
        let zs: Vec<f64> = (0..20_000).map(|_| s.observe()[0]).collect();
        let mean = zs.iter().sum::<f64>() / zs.len() as f64;
        let var = zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / zs.len() as f64;
        assert!((mean - 4.0).abs() < 0.01 && (var - 1.0 / 9.0).abs() < 0.005, "mean {mean} var {var}");
        // Steps: x' = x + u + w, Var w = 0.01.
        let mut steps = Vec::new();
        for _ in 0..20_000 {
            let before = s.state().clone();
            let after = s.step(&[0.0, 0.0]).unwrap().clone();
            steps.push(after[1] - before[1]);
        }
        let v = steps.iter().map(|d| d * d).sum::<f64>() / steps.len() as f64;
        assert!((v - 0.01).abs() < 0.0005, "step variance {v}");
        let a = TrueSystem::sample_from(dyn_.clone(), sensor.clone(), &GaussianMixture::light_dark(), 9).unwrap();
        let b = TrueSystem::sample_from(dyn_.clone(), sensor.clone(), &GaussianMixture::light_dark(), 9).unwrap();
        assert_eq!(a.state(), b.state());
        assert!(s.step(&[f64::NAN, 0.0]).is_err());
        assert!(TrueSystem::new(dyn_, sensor, DVector::zeros(3), 1).is_err());
    }
}
