//! The particle filter and the simulated true system.

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::belief::{PyGaussianMixture, PyParticleBelief};
use std::sync::Mutex;

use super::callbacks::CallbackErrors;
use super::convert::{lock, to_py, vecn};
use super::models::dynamics_arc;
use super::sensors::information_arc;
use crate::filter::{FilterSettings, ParticleFilter, ResamplingScheme, TrueSystem, UpdateReport};

/// The report of one update as a dict: `ess_fraction` (ESS / N after
/// weighting, before any resampling), `resampled`, `log_evidence`.
fn report_dict<'py>(py: Python<'py>, r: &UpdateReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("ess_fraction", r.ess_fraction)?;
    d.set_item("resampled", r.resampled)?;
    d.set_item("log_evidence", r.log_evidence)?;
    Ok(d)
}

/// The bootstrap particle filter; updates a ParticleBelief in place.
/// Threads sharing a filter (or a belief) take turns: the filter's lock,
/// then the belief's write lock, both taken with the GIL released.
#[pyclass(name = "ParticleFilter", module = "beliefplan._core", frozen)]
pub struct PyParticleFilter {
    inner: Mutex<ParticleFilter>,
    callbacks: CallbackErrors,
}

#[pymethods]
impl PyParticleFilter {
    #[new]
    #[pyo3(signature = (dynamics, sensor, seed=0, ess_threshold=0.5, scheme="systematic", roughening=0.0, parallel_threshold=20000))]
    fn new(
        dynamics: &Bound<'_, PyAny>,
        sensor: &Bound<'_, PyAny>,
        seed: u64,
        ess_threshold: f64,
        scheme: &str,
        roughening: f64,
        parallel_threshold: usize,
    ) -> PyResult<Self> {
        let settings =
            FilterSettings { ess_threshold, scheme: scheme.parse::<ResamplingScheme>().map_err(to_py)?, roughening, parallel_threshold };
        let inner = ParticleFilter::new(dynamics_arc(dynamics)?, information_arc(sensor)?, settings, seed).map_err(to_py)?;
        Ok(Self { inner: Mutex::new(inner), callbacks: CallbackErrors::of(&[dynamics, sensor]) })
    }
    /// x_i <- f(x_i, u, w_i) for every particle.
    fn predict(&self, py: Python<'_>, belief: &PyParticleBelief, u: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let u = u.as_array().to_vec();
        self.callbacks.guard(py, || py.detach(|| lock(&self.inner).predict(&mut belief.write(), &u)).map_err(to_py))
    }
    /// Bayesian update with z, resampling when ESS / N < ess_threshold.
    fn update<'py>(&self, py: Python<'py>, belief: &PyParticleBelief, z: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyDict>> {
        let z = z.as_array().to_vec();
        let r = self.callbacks.guard(py, || py.detach(|| lock(&self.inner).update(&mut belief.write(), &z)).map_err(to_py))?;
        report_dict(py, &r)
    }
    /// predict(u) then update(z); on error the belief is left as it was.
    fn step<'py>(
        &self,
        py: Python<'py>,
        belief: &PyParticleBelief,
        u: PyReadonlyArray1<'_, f64>,
        z: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (u, z) = (u.as_array().to_vec(), z.as_array().to_vec());
        let r = self.callbacks.guard(py, || py.detach(|| lock(&self.inner).step(&mut belief.write(), &u, &z)).map_err(to_py))?;
        report_dict(py, &r)
    }
}

/// The simulated true system.
#[pyclass(name = "TrueSystem", module = "beliefplan._core")]
pub struct PyTrueSystem {
    inner: TrueSystem,
    callbacks: CallbackErrors,
}

#[pymethods]
impl PyTrueSystem {
    #[new]
    fn new(dynamics: &Bound<'_, PyAny>, sensor: &Bound<'_, PyAny>, state: PyReadonlyArray1<'_, f64>, seed: u64) -> PyResult<Self> {
        let inner = TrueSystem::new(dynamics_arc(dynamics)?, information_arc(sensor)?, vecn(&state), seed).map_err(to_py)?;
        Ok(Self { inner, callbacks: CallbackErrors::of(&[dynamics, sensor]) })
    }
    /// Starts at a state drawn from `mixture` with `seed` (which then drives the noise).
    #[staticmethod]
    fn sample_from(dynamics: &Bound<'_, PyAny>, sensor: &Bound<'_, PyAny>, mixture: &PyGaussianMixture, seed: u64) -> PyResult<Self> {
        let inner = TrueSystem::sample_from(dynamics_arc(dynamics)?, information_arc(sensor)?, &mixture.inner, seed).map_err(to_py)?;
        Ok(Self { inner, callbacks: CallbackErrors::of(&[dynamics, sensor]) })
    }
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.state().as_slice())
    }
    /// Applies u with process noise; returns the new state.
    fn step<'py>(&mut self, py: Python<'py>, u: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let u = u.as_array().to_vec();
        let (inner, callbacks) = (&mut self.inner, &self.callbacks);
        let x = callbacks.guard(py, || inner.step(&u).cloned().map_err(to_py))?;
        Ok(PyArray1::from_slice(py, x.as_slice()))
    }
    /// An observation with the sensor's noise.
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (inner, callbacks) = (&mut self.inner, &self.callbacks);
        let z = callbacks.guard(py, || Ok(inner.observe()))?;
        Ok(PyArray1::from_slice(py, z.as_slice()))
    }
}
