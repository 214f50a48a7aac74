//! Python bindings (`beliefplan._core`): thin wrappers that convert NumPy
//! arrays, release the GIL around the numerical work and map
//! [`BeliefPlanError`] to `ValueError`. No algorithm lives here.

mod geometry;

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::baseline::{PlattModel, PlattPlanner, PlattSettings};
use crate::belief::{GaussianMixture, MapEstimator, ParticleBelief};
use crate::cost::Combination;
use crate::cost::ObstaclePenalty;
use crate::cost::{BeliefCost, BeliefMoments};
use crate::error::BeliefPlanError;
use crate::filter::{FilterSettings, ParticleFilter, ResamplingScheme, TrueSystem, UpdateReport};
use crate::models::{BearingSensor, DarkExtension, Dynamics, InformationModel, Landmark, LightDarkSensor, LinearDynamics, RangeSensor};
use crate::problem::PlanningProblem;
use crate::solver::{QpForm, SqpSettings, SqpSolution, SqpSolver};

fn to_py(e: BeliefPlanError) -> PyErr {
    match e {
        BeliefPlanError::QpSetup(_) => PyRuntimeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn mat(a: &PyReadonlyArray2<'_, f64>) -> DMatrix<f64> {
    let v = a.as_array();
    DMatrix::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)])
}

fn vecn(a: &PyReadonlyArray1<'_, f64>) -> DVector<f64> {
    DVector::from_iterator(a.as_array().len(), a.as_array().iter().copied())
}

fn rows(a: &PyReadonlyArray2<'_, f64>) -> Vec<f64> {
    a.as_array().iter().copied().collect()
}

fn array2<'py>(py: Python<'py>, data: Vec<f64>, n: usize, d: usize) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((n, d), data).expect("shape matches data").into_pyarray(py)
}

fn dmat_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let (r, c) = m.shape();
    array2(py, (0..r).flat_map(|i| (0..c).map(move |j| m[(i, j)])).collect(), r, c)
}

// ---------------------------------------------------------------- beliefs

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

// ---------------------------------------------------------------- filter and plant

fn report_dict<'py>(py: Python<'py>, r: &UpdateReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("ess_fraction", r.ess_fraction)?;
    d.set_item("resampled", r.resampled)?;
    d.set_item("log_evidence", r.log_evidence)?;
    Ok(d)
}

/// The bootstrap particle filter; updates a ParticleBelief in place.
#[pyclass(name = "ParticleFilter", module = "beliefplan._core")]
pub struct PyParticleFilter {
    inner: ParticleFilter,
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
        Ok(Self { inner })
    }
    /// x_i <- f(x_i, u, w_i) for every particle.
    fn predict(&mut self, py: Python<'_>, belief: &mut PyParticleBelief, u: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let u = u.as_array().to_vec();
        let (f, b) = (&mut self.inner, &mut belief.inner);
        py.detach(|| f.predict(b, &u)).map_err(to_py)
    }
    /// Bayesian update with z, resampling when ESS / N < ess_threshold.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        belief: &mut PyParticleBelief,
        z: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let z = z.as_array().to_vec();
        let (f, b) = (&mut self.inner, &mut belief.inner);
        let r = py.detach(|| f.update(b, &z)).map_err(to_py)?;
        report_dict(py, &r)
    }
    /// predict(u) then update(z); on error the belief is left as it was.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        belief: &mut PyParticleBelief,
        u: PyReadonlyArray1<'_, f64>,
        z: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (u, z) = (u.as_array().to_vec(), z.as_array().to_vec());
        let (f, b) = (&mut self.inner, &mut belief.inner);
        let r = py.detach(|| f.step(b, &u, &z)).map_err(to_py)?;
        report_dict(py, &r)
    }
}

/// The simulated true system.
#[pyclass(name = "TrueSystem", module = "beliefplan._core")]
pub struct PyTrueSystem {
    inner: TrueSystem,
}

#[pymethods]
impl PyTrueSystem {
    #[new]
    fn new(dynamics: &Bound<'_, PyAny>, sensor: &Bound<'_, PyAny>, state: PyReadonlyArray1<'_, f64>, seed: u64) -> PyResult<Self> {
        Ok(Self { inner: TrueSystem::new(dynamics_arc(dynamics)?, information_arc(sensor)?, vecn(&state), seed).map_err(to_py)? })
    }
    /// Starts at a state drawn from `mixture` with `seed` (which then drives the noise).
    #[staticmethod]
    fn sample_from(dynamics: &Bound<'_, PyAny>, sensor: &Bound<'_, PyAny>, mixture: &PyGaussianMixture, seed: u64) -> PyResult<Self> {
        Ok(Self { inner: TrueSystem::sample_from(dynamics_arc(dynamics)?, information_arc(sensor)?, &mixture.inner, seed).map_err(to_py)? })
    }
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.state().as_slice())
    }
    /// Applies u with process noise; returns the new state.
    fn step<'py>(&mut self, py: Python<'py>, u: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.inner.step(u.as_slice()?).map_err(to_py)?;
        Ok(PyArray1::from_slice(py, x.as_slice()))
    }
    /// An observation with the sensor's noise.
    fn observe<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let z = self.inner.observe();
        PyArray1::from_slice(py, z.as_slice())
    }
}

/// A Gaussian mixture to sample initial beliefs from.
#[pyclass(name = "GaussianMixture", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyGaussianMixture {
    inner: GaussianMixture,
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

// ---------------------------------------------------------------- models

/// x' = A x + B u + G w, w ~ N(0, Q).
#[pyclass(name = "LinearDynamics", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyLinearDynamics {
    inner: Arc<LinearDynamics>,
}

#[pymethods]
impl PyLinearDynamics {
    #[new]
    fn new(
        a: PyReadonlyArray2<'_, f64>,
        b: PyReadonlyArray2<'_, f64>,
        g: PyReadonlyArray2<'_, f64>,
        q: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        let m = LinearDynamics::new(mat(&a), mat(&b), mat(&g), mat(&q)).map_err(to_py)?;
        Ok(Self { inner: Arc::new(m) })
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    #[getter]
    fn control_dim(&self) -> usize {
        self.inner.control_dim()
    }
    #[getter]
    fn process_noise_covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmat_to_py(py, self.inner.process_noise_covariance())
    }
    /// Noiseless step f(x, u).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray1<'_, f64>,
        u: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (x, u) = (vecn(&x), vecn(&u));
        if x.len() != self.inner.state_dim() || u.len() != self.inner.control_dim() {
            return Err(PyValueError::new_err(format!(
                "step needs x of length {} and u of length {}, got {} and {}",
                self.inner.state_dim(),
                self.inner.control_dim(),
                x.len(),
                u.len()
            )));
        }
        let mut out = DVector::zeros(x.len());
        self.inner.step(&x, &u, &mut out);
        Ok(PyArray1::from_slice(py, out.as_slice()))
    }
}

/// The light-dark sensor: z = x + v, v ~ N(0, I / (1 + gain max(x_axis - offset, 0))).
#[pyclass(name = "LightDarkSensor", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyLightDarkSensor {
    inner: Arc<LightDarkSensor>,
}

#[pymethods]
impl PyLightDarkSensor {
    #[new]
    #[pyo3(signature = (dim=2, axis=0, gain=2.0, offset=0.0, dark_extension="clamp"))]
    fn new(dim: usize, axis: usize, gain: f64, offset: f64, dark_extension: &str) -> PyResult<Self> {
        let ext = match dark_extension {
            "clamp" => DarkExtension::Clamp,
            "tangent" => DarkExtension::Tangent,
            other => return Err(PyValueError::new_err(format!("dark_extension must be 'clamp' or 'tangent', got {other:?}"))),
        };
        let s = LightDarkSensor::new(dim, axis, gain, offset).map_err(to_py)?.with_dark_extension(ext);
        Ok(Self { inner: Arc::new(s) })
    }
    /// Observation noise covariance at x.
    fn noise_covariance<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = self.check(&x)?;
        let mut r = DMatrix::zeros(x.len(), x.len());
        self.inner.noise_covariance(&x, &mut r);
        Ok(dmat_to_py(py, &r))
    }
    /// The information weight W(x) of the belief cost.
    fn information_weight<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = self.check(&x)?;
        let mut w = DMatrix::zeros(x.len(), x.len());
        self.inner.information_weight(&x, &mut w);
        Ok(dmat_to_py(py, &w))
    }
}

impl PyLightDarkSensor {
    fn check(&self, x: &PyReadonlyArray1<'_, f64>) -> PyResult<DVector<f64>> {
        let x = vecn(x);
        if x.len() != self.inner.state_dim() {
            return Err(PyValueError::new_err(format!("x must have length {}, got {}", self.inner.state_dim(), x.len())));
        }
        Ok(x)
    }
}

fn parse_landmarks(
    points: &PyReadonlyArray2<'_, f64>,
    sigma0: &PyReadonlyArray1<'_, f64>,
    sigma1: &PyReadonlyArray1<'_, f64>,
) -> PyResult<Vec<Landmark>> {
    let p = points.as_array();
    let (s0, s1) = (sigma0.as_array(), sigma1.as_array());
    if p.ncols() != 2 {
        return Err(PyValueError::new_err(format!("landmarks must have shape (K, 2), got {:?}", p.shape())));
    }
    if s0.len() != p.nrows() || s1.len() != p.nrows() {
        return Err(PyValueError::new_err(format!(
            "sigma0 and sigma1 need one entry per landmark ({}), got {} and {}",
            p.nrows(),
            s0.len(),
            s1.len()
        )));
    }
    (0..p.nrows()).map(|k| Landmark::new([p[(k, 0)], p[(k, 1)]], s0[k], s1[k]).map_err(to_py)).collect()
}

/// Ranges to landmarks, z_k = |p - L_k| + v_k, Var v_k = sigma0_k^2 + sigma1_k^2 r_k^2; designed weight w r_k^2.
#[pyclass(name = "RangeSensor", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyRangeSensor {
    inner: Arc<RangeSensor>,
}

#[pymethods]
impl PyRangeSensor {
    #[new]
    #[pyo3(signature = (landmarks, sigma0, sigma1, dim=2, position=(0, 1), weight=1.0))]
    fn new(
        landmarks: PyReadonlyArray2<'_, f64>,
        sigma0: PyReadonlyArray1<'_, f64>,
        sigma1: PyReadonlyArray1<'_, f64>,
        dim: usize,
        position: (usize, usize),
        weight: f64,
    ) -> PyResult<Self> {
        let l = parse_landmarks(&landmarks, &sigma0, &sigma1)?;
        Ok(Self { inner: Arc::new(RangeSensor::new(dim, [position.0, position.1], l, weight).map_err(to_py)?) })
    }
    fn information_weight<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        info_weight(py, self.inner.as_ref(), &x)
    }
}

/// Bearings to landmarks (minus a heading when given); designed weight w r_k^power (4: convex on the position).
#[pyclass(name = "BearingSensor", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyBearingSensor {
    inner: Arc<BearingSensor>,
}

#[pymethods]
impl PyBearingSensor {
    #[new]
    #[pyo3(signature = (landmarks, sigma0, sigma1, dim=2, position=(0, 1), heading=None, weight=1.0, power=4))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        landmarks: PyReadonlyArray2<'_, f64>,
        sigma0: PyReadonlyArray1<'_, f64>,
        sigma1: PyReadonlyArray1<'_, f64>,
        dim: usize,
        position: (usize, usize),
        heading: Option<usize>,
        weight: f64,
        power: i32,
    ) -> PyResult<Self> {
        let l = parse_landmarks(&landmarks, &sigma0, &sigma1)?;
        Ok(Self { inner: Arc::new(BearingSensor::new(dim, [position.0, position.1], heading, l, weight, power).map_err(to_py)?) })
    }
    fn information_weight<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        info_weight(py, self.inner.as_ref(), &x)
    }
}

fn info_weight<'py>(py: Python<'py>, s: &dyn InformationModel, x: &PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let x = vecn(x);
    if x.len() != s.state_dim() {
        return Err(PyValueError::new_err(format!("x must have length {}, got {}", s.state_dim(), x.len())));
    }
    let mut w = DMatrix::zeros(x.len(), x.len());
    s.information_weight(&x, &mut w);
    Ok(dmat_to_py(py, &w))
}

/// The obstacle penalty over ellipsoids M exp(-(x - c)^T A (x - c)): their
/// sum (`combination="sum"`, the default: smooth) or the paper's max.
#[pyclass(name = "ObstaclePenalty", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyObstaclePenalty {
    inner: ObstaclePenalty,
}

#[pymethods]
impl PyObstaclePenalty {
    #[new]
    #[pyo3(signature = (dim, combination="sum"))]
    fn new(dim: usize, combination: &str) -> PyResult<Self> {
        let c = match combination {
            "sum" => Combination::Sum,
            "max" => Combination::Max,
            other => return Err(PyValueError::new_err(format!("combination must be 'sum' or 'max', got {other:?}"))),
        };
        Ok(Self { inner: ObstaclePenalty::new(dim).map_err(to_py)?.with_combination(c) })
    }
    /// "sum" or "max".
    #[getter]
    fn combination(&self) -> &'static str {
        match self.inner.combination() {
            Combination::Sum => "sum",
            Combination::Max => "max",
        }
    }
    /// An ellipsoid from centre, semi-axes (along the columns of `axes`, or the
    /// coordinate axes), safety margin and the penalty on the boundary / outside the margin.
    #[pyo3(signature = (center, semi_axes, margin, axes=None, boundary_value=100.0, margin_value=1e-6))]
    fn add_from_geometry(
        &mut self,
        center: PyReadonlyArray1<'_, f64>,
        semi_axes: PyReadonlyArray1<'_, f64>,
        margin: f64,
        axes: Option<PyReadonlyArray2<'_, f64>>,
        boundary_value: f64,
        margin_value: f64,
    ) -> PyResult<()> {
        let a: Vec<f64> = semi_axes.as_array().to_vec();
        self.inner.add_from_geometry(vecn(&center), &a, axes.map(|m| mat(&m)), margin, boundary_value, margin_value).map_err(to_py)
    }
    /// M exp(-(x - c)^T A (x - c)) with A positive definite.
    fn add_ellipsoid(&mut self, center: PyReadonlyArray1<'_, f64>, shape: PyReadonlyArray2<'_, f64>, scale: f64) -> PyResult<()> {
        self.inner.add_ellipsoid(vecn(&center), mat(&shape), scale).map_err(to_py)
    }
    /// f(x).
    fn value(&self, x: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
        let x = vecn(&x);
        if x.len() != crate::cost::StatePenalty::state_dim(&self.inner) {
            return Err(PyValueError::new_err(format!(
                "x must have length {}, got {}",
                crate::cost::StatePenalty::state_dim(&self.inner),
                x.len()
            )));
        }
        Ok(self.inner.value(&x))
    }
    #[getter]
    fn n_ellipsoids(&self) -> usize {
        self.inner.ellipsoids().len()
    }
    /// s in E[f(x)], x ~ N(x_map, s Sigma_t): 0 is the paper's MAP penalty.
    #[getter]
    fn covariance_scale(&self) -> f64 {
        self.inner.covariance_scale()
    }
    #[setter]
    fn set_covariance_scale(&mut self, s: f64) -> PyResult<()> {
        self.inner = self.inner.clone().with_covariance_scale(s).map_err(to_py)?;
        Ok(())
    }
    /// The penalty's expectation under x ~ N(m, covariance), as a penalty of m.
    fn expected_under(&self, covariance: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        Ok(Self { inner: self.inner.expected_under(&mat(&covariance)).map_err(to_py)? })
    }
    fn __len__(&self) -> usize {
        self.inner.ellipsoids().len()
    }
    fn __repr__(&self) -> String {
        format!(
            "ObstaclePenalty(dim={}, ellipsoids={}, combination={:?}, covariance_scale={})",
            crate::cost::StatePenalty::state_dim(&self.inner),
            self.inner.ellipsoids().len(),
            self.inner.combination(),
            self.inner.covariance_scale()
        )
    }
}

fn dynamics_arc(obj: &Bound<'_, PyAny>) -> PyResult<Arc<dyn Dynamics>> {
    if let Ok(d) = obj.extract::<PyRef<'_, PyLinearDynamics>>() {
        return Ok(d.inner.clone());
    }
    Err(PyValueError::new_err(format!("unsupported dynamics model: {}", obj.get_type().name()?)))
}

fn information_arc(obj: &Bound<'_, PyAny>) -> PyResult<Arc<dyn InformationModel>> {
    if let Ok(s) = obj.extract::<PyRef<'_, PyLightDarkSensor>>() {
        return Ok(s.inner.clone());
    }
    if let Ok(s) = obj.extract::<PyRef<'_, PyRangeSensor>>() {
        return Ok(s.inner.clone());
    }
    if let Ok(s) = obj.extract::<PyRef<'_, PyBearingSensor>>() {
        return Ok(s.inner.clone());
    }
    Err(PyValueError::new_err(format!("unsupported sensor model: {}", obj.get_type().name()?)))
}

// ---------------------------------------------------------------- problem

/// The planning problem (models, goal, weights, bounds).
#[pyclass(name = "Problem", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyProblem {
    inner: PlanningProblem,
}

#[pymethods]
impl PyProblem {
    #[new]
    #[pyo3(signature = (dynamics, sensor, goal, control_weight, u_max=None, control_lower=None, control_upper=None, information_scale=1.0, penalty=None, penalty_weight=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        dynamics: &Bound<'_, PyAny>,
        sensor: &Bound<'_, PyAny>,
        goal: PyReadonlyArray1<'_, f64>,
        control_weight: PyReadonlyArray2<'_, f64>,
        u_max: Option<f64>,
        control_lower: Option<PyReadonlyArray1<'_, f64>>,
        control_upper: Option<PyReadonlyArray1<'_, f64>>,
        information_scale: f64,
        penalty: Option<PyRef<'_, PyObstaclePenalty>>,
        penalty_weight: f64,
    ) -> PyResult<Self> {
        let mut p =
            PlanningProblem::new(dynamics_arc(dynamics)?, information_arc(sensor)?, vecn(&goal), mat(&control_weight)).map_err(to_py)?;
        if let Some(u) = u_max {
            p = p.with_control_bound(u).map_err(to_py)?;
        }
        match (control_lower, control_upper) {
            (Some(lo), Some(hi)) => p = p.with_control_box(vecn(&lo), vecn(&hi)).map_err(to_py)?,
            (None, None) => {}
            _ => return Err(PyValueError::new_err("give both control_lower and control_upper, or neither")),
        }
        p = p.with_information_scale(information_scale).map_err(to_py)?;
        if let Some(pen) = penalty {
            p = p.with_penalty(Arc::new(pen.inner.clone())).map_err(to_py)?;
        }
        p = p.with_penalty_weight(penalty_weight).map_err(to_py)?;
        Ok(Self { inner: p })
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    #[getter]
    fn control_dim(&self) -> usize {
        self.inner.control_dim()
    }
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.goal().as_slice())
    }
    #[getter]
    fn u_max(&self) -> Option<f64> {
        self.inner.u_max()
    }
    /// A copy with the information (belief) term scaled (0: the baseline that ignores it).
    fn with_information_scale(&self, scale: f64) -> PyResult<Self> {
        Ok(Self { inner: self.inner.clone().with_information_scale(scale).map_err(to_py)? })
    }
    /// A copy with the penalty weight beta (0: the convex problem, 1: with obstacles).
    fn with_penalty_weight(&self, beta: f64) -> PyResult<Self> {
        Ok(Self { inner: self.inner.clone().with_penalty_weight(beta).map_err(to_py)? })
    }
    #[getter]
    fn penalty_weight(&self) -> f64 {
        self.inner.penalty_weight()
    }
    #[getter]
    fn has_penalty(&self) -> bool {
        !self.inner.penalties().is_empty()
    }
    /// A copy with another goal.
    fn with_goal(&self, goal: PyReadonlyArray1<'_, f64>) -> PyResult<Self> {
        let mut p = self.inner.clone();
        p.set_goal(vecn(&goal)).map_err(to_py)?;
        Ok(Self { inner: p })
    }
}

// ---------------------------------------------------------------- settings

/// SQP settings; every keyword is a field of the Rust `SqpSettings`.
#[pyclass(name = "SqpSettings", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PySqpSettings {
    inner: SqpSettings,
}

#[pymethods]
impl PySqpSettings {
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut s = Self { inner: SqpSettings::default() };
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let key: String = k.extract()?;
                s.set(&key, &v)?;
            }
        }
        s.inner.validate().map_err(to_py)?;
        Ok(s)
    }
    fn __setattr__(&mut self, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let old = self.inner.clone();
        self.set(name, value)?;
        if let Err(e) = self.inner.validate() {
            self.inner = old;
            return Err(to_py(e));
        }
        Ok(())
    }
    fn __getattr__(&self, py: Python<'_>, name: &str) -> PyResult<Py<PyAny>> {
        let s = &self.inner;
        Ok(match name {
            "max_iterations" => s.max_iterations.into_pyobject(py)?.into_any().unbind(),
            "tol_stationarity" => s.tol_stationarity.into_pyobject(py)?.into_any().unbind(),
            "tol_feasibility" => s.tol_feasibility.into_pyobject(py)?.into_any().unbind(),
            "tol_complementarity" => s.tol_complementarity.into_pyobject(py)?.into_any().unbind(),
            "line_search_max_steps" => s.line_search_max_steps.into_pyobject(py)?.into_any().unbind(),
            "armijo" => s.armijo.into_pyobject(py)?.into_any().unbind(),
            "qp_form" => s.qp_form.name().into_pyobject(py)?.into_any().unbind(),
            "bound_screening" => s.bound_screening.into_pyobject(py)?.to_owned().into_any().unbind(),
            "exact_curvature" => s.exact_curvature.into_pyobject(py)?.to_owned().into_any().unbind(),
            "penalty_continuation" => s.penalty_continuation.into_pyobject(py)?.to_owned().into_any().unbind(),
            "continuation_growth" => s.continuation_growth.into_pyobject(py)?.into_any().unbind(),
            "continuation_ratio" => s.continuation_ratio.into_pyobject(py)?.into_any().unbind(),
            "reuse_qp_solver" => s.reuse_qp_solver.into_pyobject(py)?.to_owned().into_any().unbind(),
            "qp_tolerance" => s.qp_tolerance.into_pyobject(py)?.into_any().unbind(),
            "qp_max_iterations" => s.qp_max_iterations.into_pyobject(py)?.into_any().unbind(),
            "time_limit" => s.time_limit.into_pyobject(py)?.into_any().unbind(),
            "verbose" => s.verbose.into_pyobject(py)?.to_owned().into_any().unbind(),
            other => return Err(pyo3::exceptions::PyAttributeError::new_err(format!("SqpSettings has no field {other:?}"))),
        })
    }
    /// The field names.
    #[staticmethod]
    fn fields() -> Vec<&'static str> {
        FIELDS.to_vec()
    }
    fn __repr__(&self) -> String {
        let s = &self.inner;
        format!(
            "SqpSettings(max_iterations={}, tol_stationarity={:e}, tol_feasibility={:e}, tol_complementarity={:e}, \
             line_search_max_steps={}, armijo={}, qp_form='{}', bound_screening={}, exact_curvature={}, penalty_continuation={}, continuation_growth={}, continuation_ratio={}, reuse_qp_solver={}, qp_tolerance={:e}, \
             qp_max_iterations={}, time_limit={}, verbose={})",
            s.max_iterations,
            s.tol_stationarity,
            s.tol_feasibility,
            s.tol_complementarity,
            s.line_search_max_steps,
            s.armijo,
            s.qp_form.name(),
            if s.bound_screening { "True" } else { "False" },
            if s.exact_curvature { "True" } else { "False" },
            if s.penalty_continuation { "True" } else { "False" },
            s.continuation_growth,
            s.continuation_ratio,
            if s.reuse_qp_solver { "True" } else { "False" },
            s.qp_tolerance,
            s.qp_max_iterations,
            s.time_limit.map_or("None".to_string(), |t| t.to_string()),
            if s.verbose { "True" } else { "False" },
        )
    }
    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}

const FIELDS: [&str; 17] = [
    "max_iterations",
    "tol_stationarity",
    "tol_feasibility",
    "tol_complementarity",
    "line_search_max_steps",
    "armijo",
    "qp_form",
    "bound_screening",
    "exact_curvature",
    "penalty_continuation",
    "continuation_growth",
    "continuation_ratio",
    "reuse_qp_solver",
    "qp_tolerance",
    "qp_max_iterations",
    "time_limit",
    "verbose",
];

impl PySqpSettings {
    /// Sets one field; a value of the wrong type or out of range is a ValueError naming the field.
    fn set(&mut self, key: &str, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.set_inner(key, v).map_err(|e| {
            if e.is_instance_of::<PyValueError>(v.py()) {
                e
            } else {
                PyValueError::new_err(format!("invalid SqpSettings.{key} = {}: {e}", v.repr().map_or("?".into(), |r| r.to_string())))
            }
        })
    }

    fn set_inner(&mut self, key: &str, v: &Bound<'_, PyAny>) -> PyResult<()> {
        let s = &mut self.inner;
        match key {
            "max_iterations" => s.max_iterations = v.extract()?,
            "tol_stationarity" => s.tol_stationarity = v.extract()?,
            "tol_feasibility" => s.tol_feasibility = v.extract()?,
            "tol_complementarity" => s.tol_complementarity = v.extract()?,
            "line_search_max_steps" => s.line_search_max_steps = v.extract()?,
            "armijo" => s.armijo = v.extract()?,
            "qp_form" => s.qp_form = v.extract::<String>()?.parse::<QpForm>().map_err(to_py)?,
            "bound_screening" => s.bound_screening = v.extract()?,
            "exact_curvature" => s.exact_curvature = v.extract()?,
            "penalty_continuation" => s.penalty_continuation = v.extract()?,
            "continuation_growth" => s.continuation_growth = v.extract()?,
            "continuation_ratio" => s.continuation_ratio = v.extract()?,
            "reuse_qp_solver" => s.reuse_qp_solver = v.extract()?,
            "qp_tolerance" => s.qp_tolerance = v.extract()?,
            "qp_max_iterations" => s.qp_max_iterations = v.extract()?,
            "time_limit" => s.time_limit = v.extract()?,
            "verbose" => s.verbose = v.extract()?,
            other => {
                return Err(PyValueError::new_err(format!("unknown SqpSettings field {other:?}; the fields are {}", FIELDS.join(", "))))
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------- Platt baseline

/// Platt's convex receding-horizon planner (WAFR 2012, Problem 1), the
/// comparison method of the paper's Table I, on the light-dark domain
/// (A = B = I, precision 1 + 2 x_1, domain x_1 >= 0).
#[pyclass(name = "PlattPlanner", module = "beliefplan._core")]
pub struct PyPlattPlanner {
    inner: PlattPlanner,
}

#[pymethods]
impl PyPlattPlanner {
    #[new]
    #[pyo3(signature = (goal=None, u_max=Some(3.16), alpha=0.4, tolerance=1e-8, max_iterations=200, max_variables=20_000_000, time_limit=None, a=None, b=None, axis=0, gain=2.0, offset=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        goal: Option<PyReadonlyArray1<'_, f64>>,
        u_max: Option<f64>,
        alpha: f64,
        tolerance: f64,
        max_iterations: u32,
        max_variables: usize,
        time_limit: Option<f64>,
        a: Option<PyReadonlyArray2<'_, f64>>,
        b: Option<PyReadonlyArray2<'_, f64>>,
        axis: usize,
        gain: f64,
        offset: f64,
    ) -> PyResult<Self> {
        // Light-dark's precision 1 + gain max(x[axis] - offset, 0): affine,
        // 1 - gain offset + gain x[axis], on the domain x[axis] >= offset.
        let mut model = PlattModel::light_dark();
        if let Some(a) = a {
            model.a = mat(&a);
        }
        if let Some(b) = b {
            model.b = mat(&b);
        }
        let nx = model.a.nrows();
        if let Some(g) = goal {
            model.goal = vecn(&g);
        } else {
            model.goal = DVector::zeros(nx);
        }
        if axis >= nx {
            return Err(PyValueError::new_err(format!("axis must be < n_x = {nx}, got {axis}")));
        }
        model.precision_offset = 1.0 - gain * offset;
        model.precision_slope = DVector::zeros(nx);
        model.precision_slope[axis] = gain;
        model.domain = vec![(axis, offset)];
        model.u_max = u_max;
        let settings = PlattSettings { alpha, tolerance, max_iterations, max_variables, time_limit };
        Ok(Self { inner: PlattPlanner::new(model, settings).map_err(to_py)? })
    }

    /// (variables, equality rows, inequality rows, cone rows) of the QP for N points over K steps.
    fn counts(&self, n: usize, k: usize) -> (usize, usize, usize, usize) {
        self.inner.counts(n, k)
    }

    /// Plans from `belief` (the hypothesis its MAP, or `hypothesis`); a dict of the solution.
    #[pyo3(signature = (belief, horizon, hypothesis=None))]
    fn plan<'py>(
        &self,
        py: Python<'py>,
        belief: &PyParticleBelief,
        horizon: usize,
        hypothesis: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let h = hypothesis.map(|v| vecn(&v));
        let b = &belief.inner;
        let planner = &self.inner;
        let s = py
            .detach(|| match h {
                Some(h) => planner.solve(b, &h, horizon),
                None => planner.plan(b, horizon),
            })
            .map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("status", s.status.name())?;
        d.set_item("success", s.is_success())?;
        d.set_item("solver_status", &s.solver_status)?;
        d.set_item("controls", array2(py, s.controls.clone(), s.horizon, s.control_dim))?;
        d.set_item("states", array2(py, s.hypothesis_states.clone(), s.horizon + 1, s.state_dim))?;
        d.set_item("objective", s.objective)?;
        d.set_item("iterations", s.iterations)?;
        d.set_item("variables", s.variables)?;
        d.set_item("constraint_rows", s.constraint_rows)?;
        d.set_item("equality_constraints", s.equality_constraints)?;
        d.set_item("inequality_constraints", s.inequality_constraints)?;
        d.set_item("cone_rows", s.cone_rows)?;
        d.set_item("nonzeros", s.nonzeros)?;
        d.set_item("paper_variables", s.paper_variables)?;
        d.set_item("paper_constraints", s.paper_constraints)?;
        d.set_item("primal_residual", s.primal_residual)?;
        d.set_item("dual_residual", s.dual_residual)?;
        d.set_item("gap", s.gap)?;
        d.set_item("max_violation", s.max_violation)?;
        d.set_item("matrix_bytes", s.matrix_bytes)?;
        d.set_item("setup_time", s.setup_time)?;
        d.set_item("solve_time", s.solve_time)?;
        Ok(d)
    }
}

// ---------------------------------------------------------------- planner

/// The planner's view of a belief: its MAP and scatter, or the scatter about `start`.
fn moments_of(b: &ParticleBelief, state_dim: usize, start: Option<DVector<f64>>) -> crate::error::Result<BeliefMoments> {
    if b.dim() != state_dim {
        return Err(BeliefPlanError::shape("belief dimension", state_dim, b.dim()));
    }
    match start {
        Some(s) => {
            crate::error::check_len("start", b.dim(), s.len())?;
            BeliefMoments::about(b, s)
        }
        None => Ok(BeliefMoments::from_belief(b, &MapEstimator::default())),
    }
}

/// The belief's MAP and scatter (or its scatter about `start`), then `plan`
/// on them, with the GIL released; returns the plan and the seconds the
/// O(N) belief pass took.
fn plan_released<T: Send>(
    py: Python<'_>,
    solver: &mut SqpSolver,
    belief: &ParticleBelief,
    start: Option<PyReadonlyArray1<'_, f64>>,
    plan: impl FnOnce(&mut SqpSolver, &BeliefMoments) -> crate::error::Result<T> + Send,
) -> PyResult<(T, f64)> {
    let start = start.map(|s| vecn(&s));
    let t0 = std::time::Instant::now();
    py.detach(|| -> crate::error::Result<(T, f64)> {
        let moments = moments_of(belief, solver.problem().state_dim(), start)?;
        let prep = t0.elapsed().as_secs_f64();
        Ok((plan(solver, &moments)?, prep))
    })
    .map_err(to_py)
}

fn solution_dict<'py>(py: Python<'py>, s: &SqpSolution) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("controls", array2(py, s.controls.clone(), s.horizon, s.control_dim))?;
    d.set_item("states", array2(py, s.states.clone(), s.horizon + 1, s.state_dim))?;
    d.set_item("cost", s.cost)?;
    d.set_item("status", s.status.name())?;
    d.set_item("success", s.status.is_success())?;
    d.set_item("message", &s.message)?;
    d.set_item("iterations", s.iterations)?;
    d.set_item("qp_iterations", s.qp_iterations)?;
    d.set_item("clarabel_solves", s.clarabel_solves)?;
    d.set_item("bound_free_solves", s.bound_free_solves)?;
    d.set_item("exact_curvature_steps", s.exact_curvature_steps)?;
    d.set_item("kkt_residual", s.kkt_residual)?;
    d.set_item("constraint_violation", s.constraint_violation)?;
    d.set_item("complementarity", s.complementarity)?;
    d.set_item("terminal_multiplier", PyArray1::from_slice(py, &s.terminal_multiplier))?;
    d.set_item("qp_form", s.qp_form.name())?;
    let t = PyDict::new(py);
    t.set_item("total", s.timings.total)?;
    t.set_item("setup", s.timings.setup)?;
    t.set_item("assembly", s.timings.assembly)?;
    t.set_item("qp", s.timings.qp)?;
    t.set_item("evaluation", s.timings.evaluation)?;
    d.set_item("timings", t)?;
    d.set_item("solve_time", s.timings.total)?;
    Ok(d)
}

/// The SQP planner for one problem; keeps its workspace between plans.
#[pyclass(name = "Planner", module = "beliefplan._core")]
pub struct PyPlanner {
    inner: SqpSolver,
}

#[pymethods]
impl PyPlanner {
    #[new]
    #[pyo3(signature = (problem, settings=None))]
    fn new(problem: &PyProblem, settings: Option<&PySqpSettings>) -> PyResult<Self> {
        let s = settings.map_or_else(SqpSettings::default, |s| s.inner.clone());
        Ok(Self { inner: SqpSolver::new(problem.inner.clone(), s).map_err(to_py)? })
    }

    /// Plans from a belief (its MAP and scatter), or from `start` with the
    /// belief's scatter about it. Returns a dict of the solution's fields.
    #[pyo3(signature = (belief, horizon, initial_controls=None, start=None))]
    fn plan<'py>(
        &mut self,
        py: Python<'py>,
        belief: &PyParticleBelief,
        horizon: usize,
        initial_controls: Option<PyReadonlyArray2<'_, f64>>,
        start: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let u0 = initial_controls.map(|u| rows(&u));
        let (sol, prep) = plan_released(py, &mut self.inner, &belief.inner, start, |solver, m| solver.solve(m, horizon, u0.as_deref()))?;
        let d = solution_dict(py, &sol)?;
        d.set_item("belief_time", prep)?;
        Ok(d)
    }

    /// The two-phase solve (convex problem, then the obstacle problem from its
    /// solution, with the penalty continuation): a dict with `convex` (a
    /// solution dict or None), `solution`, `penalty_weights`,
    /// `stage_iterations`, `total_iterations`, `totals` (counts over every
    /// solve), `total_time`, `belief_time`.
    #[pyo3(signature = (belief, horizon, initial_controls=None, start=None))]
    fn plan_two_phase<'py>(
        &mut self,
        py: Python<'py>,
        belief: &PyParticleBelief,
        horizon: usize,
        initial_controls: Option<PyReadonlyArray2<'_, f64>>,
        start: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let u0 = initial_controls.map(|u| rows(&u));
        let (sol, prep) =
            plan_released(py, &mut self.inner, &belief.inner, start, |solver, m| solver.solve_two_phase(m, horizon, u0.as_deref()))?;
        let d = PyDict::new(py);
        match &sol.convex {
            Some(c) => d.set_item("convex", solution_dict(py, c)?)?,
            None => d.set_item("convex", py.None())?,
        }
        d.set_item("solution", solution_dict(py, &sol.solution)?)?;
        d.set_item("penalty_weights", sol.penalty_weights.clone())?;
        d.set_item("stage_iterations", sol.stage_iterations.clone())?;
        d.set_item("total_iterations", sol.total_iterations)?;
        let totals = PyDict::new(py);
        totals.set_item("iterations", sol.total_iterations)?;
        totals.set_item("qp_iterations", sol.total_qp_iterations)?;
        totals.set_item("clarabel_solves", sol.total_clarabel_solves)?;
        totals.set_item("bound_free_solves", sol.total_bound_free_solves)?;
        totals.set_item("exact_curvature_steps", sol.total_exact_curvature_steps)?;
        d.set_item("totals", totals)?;
        d.set_item("total_time", sol.total_time)?;
        d.set_item("belief_time", prep)?;
        Ok(d)
    }

    #[getter]
    fn settings(&self) -> PySqpSettings {
        PySqpSettings { inner: self.inner.settings().clone() }
    }
}

/// Cost and gradient of `controls` (K x n_u) from the belief's MAP (or
/// `start`); `reference=True` evaluates the literal per-particle sum.
#[pyfunction]
#[pyo3(signature = (problem, belief, controls, start=None, reference=false))]
fn evaluate_cost<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    belief: &PyParticleBelief,
    controls: PyReadonlyArray2<'_, f64>,
    start: Option<PyReadonlyArray1<'_, f64>>,
    reference: bool,
) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
    let k = controls.shape()[0];
    let nu = problem.inner.control_dim();
    if controls.shape()[1] != nu {
        return Err(PyValueError::new_err(format!("controls must have shape (K, {nu}), got {:?}", controls.shape())));
    }
    let u = rows(&controls);
    let start = start.map(|s| vecn(&s));
    let p = &problem.inner;
    let b = &belief.inner;
    let (c, g) = py
        .detach(|| -> crate::error::Result<(f64, Vec<f64>)> {
            let moments = moments_of(b, p.state_dim(), start)?;
            let cost = BeliefCost::new(p, &moments, k, &u)?;
            if reference {
                cost.evaluate_reference(b, &u)
            } else {
                cost.evaluate_with_gradient(&u)
            }
        })
        .map_err(to_py)?;
    Ok((c, array2(py, g, k, nu)))
}

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyParticleBelief>()?;
    m.add_class::<PyGaussianMixture>()?;
    m.add_class::<PyLinearDynamics>()?;
    m.add_class::<PyLightDarkSensor>()?;
    m.add_class::<PyRangeSensor>()?;
    m.add_class::<PyBearingSensor>()?;
    m.add_class::<PyObstaclePenalty>()?;
    m.add_class::<PyProblem>()?;
    m.add_class::<PySqpSettings>()?;
    m.add_class::<PyPlanner>()?;
    m.add_class::<PyParticleFilter>()?;
    m.add_class::<PyTrueSystem>()?;
    m.add_class::<PyPlattPlanner>()?;
    m.add_function(wrap_pyfunction!(evaluate_cost, m)?)?;
    geometry::register(m)?;
    Ok(())
}
