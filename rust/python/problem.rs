//! The planning problem.

use std::sync::Arc;

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::callbacks::CallbackErrors;
use super::convert::{mat, to_py, vecn};
use super::geometry::PyConvexPolygon;
use super::models::dynamics_arc;
use super::penalty::PyObstaclePenalty;
use super::sensors::information_arc;
use crate::geometry::{ObstacleMap, RouteSettings};
use crate::problem::PlanningProblem;

/// The planning problem (models, goal, weights, bounds).
#[pyclass(name = "Problem", module = "beliefplan._core", from_py_object)]
#[derive(Clone)]
pub struct PyProblem {
    pub(crate) inner: PlanningProblem,
    /// The error slots of its Python models (checked by the planner's entry points).
    pub(crate) callbacks: CallbackErrors,
}

#[pymethods]
impl PyProblem {
    #[new]
    #[pyo3(signature = (dynamics, sensor, goal, control_weight, u_max=None, control_lower=None, control_upper=None, information_scale=1.0, penalty=None, penalty_weight=1.0, obstacles=None, obstacle_margin=0.1, position=(0, 1), segment_samples=None, goal_indices=None))]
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
        obstacles: Option<Vec<PyRef<'_, PyConvexPolygon>>>,
        obstacle_margin: f64,
        position: (usize, usize),
        segment_samples: Option<usize>,
        goal_indices: Option<Vec<usize>>,
    ) -> PyResult<Self> {
        let mut p =
            PlanningProblem::new(dynamics_arc(dynamics)?, information_arc(sensor)?, vecn(&goal), mat(&control_weight)).map_err(to_py)?;
        if let Some(ix) = goal_indices {
            p = p.with_goal_indices(&ix).map_err(to_py)?;
        }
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
        if let Some(shapes) = obstacles {
            let polygons = shapes.iter().map(|s| s.inner.clone()).collect();
            let routes = RouteSettings { margin: obstacle_margin, ..RouteSettings::default() };
            p = p.with_obstacle_map(ObstacleMap::new(polygons, position, routes).map_err(to_py)?).map_err(to_py)?;
        }
        if let Some(m) = segment_samples {
            p = p.with_segment_samples(m).map_err(to_py)?;
        }
        Ok(Self { inner: p, callbacks: CallbackErrors::of(&[dynamics, sensor]) })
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
    /// The state components the goal constrains.
    #[getter]
    fn goal_indices(&self) -> Vec<usize> {
        self.inner.goal_indices()
    }
    /// The state components that are angles.
    #[getter]
    fn angles(&self) -> Vec<usize> {
        self.inner.angles().to_vec()
    }
    #[getter]
    fn u_max(&self) -> Option<f64> {
        self.inner.u_max()
    }
    /// A copy with the information (belief) term scaled (0: the baseline that ignores it).
    fn with_information_scale(&self, scale: f64) -> PyResult<Self> {
        Ok(Self { inner: self.inner.clone().with_information_scale(scale).map_err(to_py)?, callbacks: self.callbacks.clone() })
    }
    /// A copy with the penalty weight beta (0: the convex problem, 1: with obstacles).
    fn with_penalty_weight(&self, beta: f64) -> PyResult<Self> {
        Ok(Self { inner: self.inner.clone().with_penalty_weight(beta).map_err(to_py)?, callbacks: self.callbacks.clone() })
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
        Ok(Self { inner: p, callbacks: self.callbacks.clone() })
    }
}
