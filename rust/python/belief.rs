//! Particle beliefs and the Gaussian mixtures initial beliefs are sampled from.

use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::convert::{array2, dmat_to_py, rows, to_py, vecn};
use crate::belief::{GaussianMixture, ParticleBelief};

/// A weighted particle set (Rust core). Use `beliefplan.ParticleBelief`.
#[pyclass(name = "ParticleBelief", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyParticleBelief {
    pub(crate) inner: ParticleBelief,
}

#[pymethods]
impl PyParticleBelief {
    #[new]
    #[pyo3(signature = (particles, weights=None, log_weights=None))]
    fn new(
        particles: PyReadonlyArray2<'_, f64>,
        weights: Option<PyReadonlyArray1<'_, f64>>,
        log_weights: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Self> {
        let d = particles.shape()[1];
        let p = rows(&particles);
        let inner = match (weights, log_weights) {
            (Some(_), Some(_)) => return Err(PyValueError::new_err("give weights or log_weights, not both")),
            (None, Some(l)) => ParticleBelief::from_log_weights(p, d, l.as_array().to_vec()),
            (w, None) => ParticleBelief::new(p, d, w.map(|w| w.as_array().to_vec())),
        }
        .map_err(to_py)?;
        Ok(Self { inner })
    }
    #[getter]
    fn particles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.particles().to_vec(), self.inner.len(), self.inner.dim())
    }
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.weights())
    }
    #[getter]
    fn log_weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.log_weights())
    }
    #[getter]
    fn n_particles(&self) -> usize {
        self.inner.len()
    }
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn __len__(&self) -> usize {
        self.inner.len()
    }
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.mean().as_slice())
    }
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmat_to_py(py, &self.inner.covariance())
    }
    fn scatter_about<'py>(&self, py: Python<'py>, point: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let s = self.inner.scatter_about(&vecn(&point)).map_err(to_py)?;
        Ok(dmat_to_py(py, &s))
    }
    fn effective_sample_size(&self) -> f64 {
        self.inner.effective_sample_size()
    }
    fn map_estimate<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let m = py.detach(|| self.inner.map_estimate());
        PyArray1::from_slice(py, m.as_slice())
    }
    fn goal_probability(&self, goal: PyReadonlyArray1<'_, f64>, radius: f64) -> PyResult<f64> {
        self.inner.goal_probability(goal.as_slice()?, radius).map_err(to_py)
    }
}

/// A Gaussian mixture to sample initial beliefs from.
#[pyclass(name = "GaussianMixture", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyGaussianMixture {
    pub(crate) inner: GaussianMixture,
}

#[pymethods]
impl PyGaussianMixture {
    /// `weights` (k), `means` (k, d), `covariances` (k*d, d) stacked row blocks.
    #[new]
    fn new(weights: PyReadonlyArray1<'_, f64>, means: PyReadonlyArray2<'_, f64>, covariances: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let w = weights.as_array();
        let m = means.as_array();
        let c = covariances.as_array();
        let (k, d) = (m.nrows(), m.ncols());
        if w.len() != k {
            return Err(PyValueError::new_err(format!("mixture weights have {} entries but means have {k} rows", w.len())));
        }
        if c.nrows() != k * d || c.ncols() != d {
            return Err(PyValueError::new_err(format!("mixture covariances must stack to ({}, {d}), got {:?}", k * d, c.shape())));
        }
        let comps = (0..k)
            .map(|i| (w[i], DVector::from_iterator(d, (0..d).map(|j| m[(i, j)])), DMatrix::from_fn(d, d, |a, b| c[(i * d + a, b)])))
            .collect();
        Ok(Self { inner: GaussianMixture::new(comps).map_err(to_py)? })
    }
    /// N equally weighted particles drawn with `seed`.
    fn sample(&self, py: Python<'_>, n: usize, seed: u64) -> PyResult<PyParticleBelief> {
        let b = py.detach(|| self.inner.sample(n, seed)).map_err(to_py)?;
        Ok(PyParticleBelief { inner: b })
    }
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
}
