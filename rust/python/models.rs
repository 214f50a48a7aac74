//! Dynamics models.

use std::sync::Arc;

use nalgebra::DVector;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::convert::{dmat_to_py, finite_vecn, mat, to_py};
use crate::models::{Dynamics, LinearDynamics};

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
        let (x, u) = (finite_vecn("x", &x)?, finite_vecn("u", &u)?);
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

/// The Rust model behind a Python dynamics object.
pub(crate) fn dynamics_arc(obj: &Bound<'_, PyAny>) -> PyResult<Arc<dyn Dynamics>> {
    if let Ok(d) = obj.extract::<PyRef<'_, PyLinearDynamics>>() {
        return Ok(d.inner.clone());
    }
    Err(PyValueError::new_err(format!("unsupported dynamics model: {}", obj.get_type().name()?)))
}
