//! Dynamics models.

use std::sync::Arc;

use nalgebra::DVector;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::convert::{dmat_to_py, finite_vecn, mat, to_py, vecn};
use crate::models::{Dynamics, LinearDynamics, UnicycleDynamics};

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
    fn angles(&self) -> Vec<usize> {
        Vec::new()
    }
    /// A (n_x x n_x).
    #[getter]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmat_to_py(py, self.inner.a())
    }
    /// B (n_x x n_u).
    #[getter]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmat_to_py(py, self.inner.b())
    }
    /// G (n_x x noise_dim).
    #[getter]
    fn g<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmat_to_py(py, self.inner.g())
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
        let out = checked_step(self.inner.as_ref(), &x, &u)?;
        Ok(PyArray1::from_slice(py, out.as_slice()))
    }
}

/// Noiseless step of `model` after shape and finiteness checks.
fn checked_step(model: &dyn Dynamics, x: &PyReadonlyArray1<'_, f64>, u: &PyReadonlyArray1<'_, f64>) -> PyResult<DVector<f64>> {
    let (x, u) = (finite_vecn("x", x)?, finite_vecn("u", u)?);
    if x.len() != model.state_dim() || u.len() != model.control_dim() {
        return Err(PyValueError::new_err(format!(
            "step needs x of length {} and u of length {}, got {} and {}",
            model.state_dim(),
            model.control_dim(),
            x.len(),
            u.len()
        )));
    }
    let mut out = DVector::zeros(x.len());
    model.step(&x, &u, &mut out);
    Ok(out)
}

/// Two matrices for Python (the Jacobians A, B).
type MatrixPair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// A unicycle: state (x, y, theta), control (v, omega), x' = x + dt v cos(theta),
/// y' = y + dt v sin(theta), theta' = theta + dt omega, plus N(0, Q) on the state.
#[pyclass(name = "UnicycleDynamics", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyUnicycleDynamics {
    inner: Arc<UnicycleDynamics>,
}

#[pymethods]
impl PyUnicycleDynamics {
    #[new]
    fn new(dt: f64, q: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        Ok(Self { inner: Arc::new(UnicycleDynamics::new(dt, mat(&q)).map_err(to_py)?) })
    }
    #[getter]
    fn state_dim(&self) -> usize {
        3
    }
    #[getter]
    fn control_dim(&self) -> usize {
        2
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    #[getter]
    fn angles(&self) -> Vec<usize> {
        self.inner.angles().to_vec()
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
        let out = checked_step(self.inner.as_ref(), &x, &u)?;
        Ok(PyArray1::from_slice(py, out.as_slice()))
    }
    /// (A, B) = (df/dx, df/du) at (x, u).
    fn jacobians<'py>(&self, py: Python<'py>, x: PyReadonlyArray1<'_, f64>, u: PyReadonlyArray1<'_, f64>) -> PyResult<MatrixPair<'py>> {
        checked_step(self.inner.as_ref(), &x, &u)?;
        let (mut a, mut b) = (nalgebra::DMatrix::zeros(3, 3), nalgebra::DMatrix::zeros(3, 2));
        self.inner.jacobians(&vecn(&x), &vecn(&u), &mut a, &mut b);
        Ok((dmat_to_py(py, &a), dmat_to_py(py, &b)))
    }
}

/// The Rust model behind a Python dynamics object.
pub(crate) fn dynamics_arc(obj: &Bound<'_, PyAny>) -> PyResult<Arc<dyn Dynamics>> {
    if let Ok(d) = obj.extract::<PyRef<'_, PyLinearDynamics>>() {
        return Ok(d.inner.clone());
    }
    if let Ok(d) = obj.extract::<PyRef<'_, PyUnicycleDynamics>>() {
        return Ok(d.inner.clone());
    }
    if let Ok(d) = obj.cast::<super::callbacks::PyPythonDynamics>() {
        return Ok(d.get().inner.clone());
    }
    Err(PyValueError::new_err(format!("unsupported dynamics model: {}", obj.get_type().name()?)))
}
