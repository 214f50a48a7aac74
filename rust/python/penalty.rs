//! The obstacle penalty.

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::convert::{finite_rows, finite_vecn, mat, to_py, vecn};
use crate::cost::{Combination, ObstaclePenalty, StatePenalty};

/// The obstacle penalty over ellipsoids M exp(-(x - c)^T A (x - c)): their
/// sum (`combination="sum"`, the default: smooth) or the paper's max.
#[pyclass(name = "ObstaclePenalty", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyObstaclePenalty {
    pub(crate) inner: ObstaclePenalty,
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
        let x = finite_vecn("x", &x)?;
        if x.len() != StatePenalty::state_dim(&self.inner) {
            return Err(PyValueError::new_err(format!("x must have length {}, got {}", StatePenalty::state_dim(&self.inner), x.len())));
        }
        Ok(self.inner.value(&x))
    }
    /// f at each row of `points` (M, n_x): the plots' penalty field in one call.
    fn values<'py>(&self, py: Python<'py>, points: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let dim = points.shape()[1];
        let p = finite_rows("points", &points)?;
        let v = py.detach(|| self.inner.values(&p, dim)).map_err(to_py)?;
        Ok(PyArray1::from_vec(py, v))
    }
    #[getter]
    fn n_ellipsoids(&self) -> usize {
        self.inner.ellipsoids().len()
    }
    /// The berth: each covering grown by s Sigma_t (sqrt(s) standard deviations); 0 is the paper's MAP penalty.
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
    /// The penalty of the obstacles grown by the spread `covariance` (the
    /// berth the planner uses: each covering ellipsoid grown to contain its
    /// Minkowski sum with the spread's ellipsoid, P_b on the grown boundary).
    fn grown_by(&self, covariance: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        Ok(Self { inner: self.inner.grown_by(&mat(&covariance)).map_err(to_py)? })
    }
    fn __len__(&self) -> usize {
        self.inner.ellipsoids().len()
    }
    fn __repr__(&self) -> String {
        format!(
            "ObstaclePenalty(dim={}, ellipsoids={}, combination={:?}, covariance_scale={})",
            StatePenalty::state_dim(&self.inner),
            self.inner.ellipsoids().len(),
            self.inner.combination(),
            self.inner.covariance_scale()
        )
    }
}
