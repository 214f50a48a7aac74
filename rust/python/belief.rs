//! Particle beliefs and the Gaussian mixtures initial beliefs are sampled from.

use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use std::sync::RwLock;

use super::convert::{array2, dmat_to_py, read, rows, to_py, vecn, write};
use crate::belief::{GaussianMixture, ParticleBelief};
use crate::error::try_copy;

/// A weighted particle set (Rust core). Use `beliefplan.ParticleBelief`.
///
/// Shared between threads behind a read-write lock: a filter update takes it
/// for writing, plans and getters for reading, each with the GIL released
/// while it waits and computes (a guard never spans a GIL release), so
/// threads sharing a belief take turns instead of failing.
#[pyclass(name = "ParticleBelief", module = "beliefplan._core", frozen, from_py_object)]
pub struct PyParticleBelief {
    inner: RwLock<ParticleBelief>,
}

impl Clone for PyParticleBelief {
    fn clone(&self) -> Self {
        Self::from_inner(read(&self.inner).clone())
    }
}

impl PyParticleBelief {
    pub(crate) fn from_inner(b: ParticleBelief) -> Self {
        Self { inner: RwLock::new(b) }
    }

    /// The belief for reading (take it inside `py.detach`, or briefly).
    pub(crate) fn read(&self) -> std::sync::RwLockReadGuard<'_, ParticleBelief> {
        read(&self.inner)
    }

    /// The belief for writing (take it inside `py.detach`).
    pub(crate) fn write(&self) -> std::sync::RwLockWriteGuard<'_, ParticleBelief> {
        write(&self.inner)
    }

    /// `f` on the belief, read-locked with the GIL released.
    fn with<R: Send>(&self, py: Python<'_>, f: impl FnOnce(&ParticleBelief) -> R + Send) -> R {
        py.detach(|| f(&self.read()))
    }
}

#[pymethods]
impl PyParticleBelief {
    #[new]
    #[pyo3(signature = (particles, weights=None, log_weights=None))]
    fn new(
        py: Python<'_>,
        particles: PyReadonlyArray2<'_, f64>,
        weights: Option<PyReadonlyArray1<'_, f64>>,
        log_weights: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Self> {
        let d = particles.shape()[1];
        // The copy and the checks run with the GIL released (0.1 s at N = 2e6).
        let p = match particles.as_slice() {
            Ok(s) => py.detach(|| try_copy("a copy of the particles", s)).map_err(to_py)?,
            Err(_) => rows(&particles),
        };
        let copy = |a: PyReadonlyArray1<'_, f64>, what: &str| match a.as_slice() {
            Ok(s) => try_copy(what, s).map_err(to_py),
            Err(_) => Ok(a.as_array().to_vec()),
        };
        let (w, lw) = match (weights, log_weights) {
            (Some(_), Some(_)) => return Err(PyValueError::new_err("give weights or log_weights, not both")),
            (w, l) => {
                (w.map(|w| copy(w, "a copy of the weights")).transpose()?, l.map(|l| copy(l, "a copy of the log-weights")).transpose()?)
            }
        };
        let inner = py
            .detach(|| match lw {
                Some(l) => ParticleBelief::from_log_weights(p, d, l),
                None => ParticleBelief::new(p, d, w),
            })
            .map_err(to_py)?;
        Ok(Self::from_inner(inner))
    }
    /// Rebuilds a belief exactly from (particles, log_weights, weights) as
    /// another holds them (pickling; `ParticleBelief::from_parts`).
    #[staticmethod]
    fn _restore(
        py: Python<'_>,
        particles: PyReadonlyArray2<'_, f64>,
        log_weights: PyReadonlyArray1<'_, f64>,
        weights: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Self> {
        let d = particles.shape()[1];
        let (p, l, w) = (rows(&particles), log_weights.as_array().to_vec(), weights.as_array().to_vec());
        let inner = py.detach(|| ParticleBelief::from_parts(p, d, l, w)).map_err(to_py)?;
        Ok(Self::from_inner(inner))
    }
    #[getter]
    fn particles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let (p, n, d) = self.with(py, |b| (b.particles().to_vec(), b.len(), b.dim()));
        array2(py, p, n, d)
    }
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let w = self.with(py, |b| b.weights().to_vec());
        PyArray1::from_vec(py, w)
    }
    #[getter]
    fn log_weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let w = self.with(py, |b| b.log_weights().to_vec());
        PyArray1::from_vec(py, w)
    }
    #[getter]
    fn n_particles(&self, py: Python<'_>) -> usize {
        self.with(py, |b| b.len())
    }
    #[getter]
    fn dim(&self, py: Python<'_>) -> usize {
        self.with(py, |b| b.dim())
    }
    fn __len__(&self, py: Python<'_>) -> usize {
        self.with(py, |b| b.len())
    }
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let m = self.with(py, |b| b.mean());
        PyArray1::from_slice(py, m.as_slice())
    }
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c = self.with(py, |b| b.covariance());
        dmat_to_py(py, &c)
    }
    #[pyo3(signature = (point, angles=Vec::new()))]
    fn scatter_about<'py>(
        &self,
        py: Python<'py>,
        point: PyReadonlyArray1<'_, f64>,
        angles: Vec<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let point = vecn(&point);
        let s = self.with(py, |b| b.scatter_about_on(&point, &angles)).map_err(to_py)?;
        Ok(dmat_to_py(py, &s))
    }
    fn effective_sample_size(&self, py: Python<'_>) -> f64 {
        self.with(py, |b| b.effective_sample_size())
    }
    #[pyo3(signature = (grid=true, angles=Vec::new()))]
    fn map_estimate<'py>(&self, py: Python<'py>, grid: bool, angles: Vec<usize>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let estimator = crate::belief::MapEstimator { grid, ..crate::belief::MapEstimator::default() };
        let m = self.with(py, |b| estimator.estimate_on(b, &angles)).map_err(to_py)?;
        Ok(PyArray1::from_slice(py, m.as_slice()))
    }
    #[pyo3(signature = (goal, radius, indices=None, angles=Vec::new()))]
    fn goal_probability(
        &self,
        py: Python<'_>,
        goal: PyReadonlyArray1<'_, f64>,
        radius: f64,
        indices: Option<Vec<usize>>,
        angles: Vec<usize>,
    ) -> PyResult<f64> {
        let goal = goal.as_array().to_vec();
        let n = goal.len();
        if let Some(ix) = &indices {
            crate::models::angle::check_angles("goal indices", ix, n).map_err(to_py)?;
        }
        let mask: Vec<bool> = indices.map_or_else(Vec::new, |ix| (0..n).map(|i| ix.contains(&i)).collect());
        self.with(py, |b| b.goal_probability_on(&goal, radius, &mask, &angles)).map_err(to_py)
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
        Ok(PyParticleBelief::from_inner(b))
    }
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
}
