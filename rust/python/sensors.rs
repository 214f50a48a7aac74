//! Observation models (sensors) and the batched information field.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::callbacks::CallbackErrors;
use super::convert::{dmat_to_py, rows, to_py, vecn};
use crate::models::{BearingSensor, DarkExtension, InformationModel, Landmark, LightDarkSensor, RangeBearingSensor, RangeSensor};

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
        let x = super::convert::finite_vecn("x", x)?;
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

/// Range and bearing (relative to the heading) to each landmark, z = [ranges, bearings];
/// designed weights range_weight r_k^2 and bearing_weight r_k^power.
#[pyclass(name = "RangeBearingSensor", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyRangeBearingSensor {
    inner: Arc<RangeBearingSensor>,
}

#[pymethods]
impl PyRangeBearingSensor {
    #[new]
    #[pyo3(signature = (landmarks, sigma0, sigma1, dim=3, position=(0, 1), heading=2, range_weight=1.0, bearing_weight=1.0, power=4))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        landmarks: PyReadonlyArray2<'_, f64>,
        sigma0: PyReadonlyArray1<'_, f64>,
        sigma1: PyReadonlyArray1<'_, f64>,
        dim: usize,
        position: (usize, usize),
        heading: usize,
        range_weight: f64,
        bearing_weight: f64,
        power: i32,
    ) -> PyResult<Self> {
        let l = parse_landmarks(&landmarks, &sigma0, &sigma1)?;
        let s = RangeBearingSensor::new(dim, [position.0, position.1], heading, l, range_weight, bearing_weight, power).map_err(to_py)?;
        Ok(Self { inner: Arc::new(s) })
    }
    fn information_weight<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        info_weight(py, self.inner.as_ref(), &x)
    }
    /// The noiseless observation h(x) (ranges, then bearings in (-pi, pi]).
    fn observe<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = super::convert::finite_vecn("x", &x)?;
        if x.len() != self.inner.state_dim() {
            return Err(PyValueError::new_err(format!("x must have length {}, got {}", self.inner.state_dim(), x.len())));
        }
        let mut z = DVector::zeros(self.inner.observation_dim());
        self.inner.observe(&x, &mut z);
        Ok(PyArray1::from_slice(py, z.as_slice()))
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

/// The Rust model behind a Python sensor object.
pub(crate) fn information_arc(obj: &Bound<'_, PyAny>) -> PyResult<Arc<dyn InformationModel>> {
    if let Ok(s) = obj.extract::<PyRef<'_, PyLightDarkSensor>>() {
        return Ok(s.inner.clone());
    }
    if let Ok(s) = obj.extract::<PyRef<'_, PyRangeSensor>>() {
        return Ok(s.inner.clone());
    }
    if let Ok(s) = obj.extract::<PyRef<'_, PyBearingSensor>>() {
        return Ok(s.inner.clone());
    }
    if let Ok(s) = obj.extract::<PyRef<'_, PyRangeBearingSensor>>() {
        return Ok(s.inner.clone());
    }
    if let Ok(s) = obj.cast::<super::callbacks::PyPythonSensor>() {
        return Ok(s.get().inner.clone());
    }
    Err(PyValueError::new_err(format!("unsupported sensor model: {}", obj.get_type().name()?)))
}

/// -log10 trace W(x) (floored at 1e-300 inside the log) at each row of
/// `points` (M, n_x) for `sensor`: the plots' information field in one call.
#[pyfunction]
pub(crate) fn information_field<'py>(
    py: Python<'py>,
    sensor: &Bound<'py, PyAny>,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let model = information_arc(sensor)?;
    let dim = points.shape()[1];
    let p = rows(&points);
    let values = CallbackErrors::of(&[sensor])
        .guard(py, || py.detach(|| crate::models::information_field(model.as_ref(), &p, dim)).map_err(to_py))?;
    Ok(PyArray1::from_vec(py, values))
}
