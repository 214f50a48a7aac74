//! The SQP planner and the cost evaluation.

use numpy::{PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::belief::PyParticleBelief;
use std::sync::Mutex;

use super::callbacks::CallbackErrors;
use super::convert::{array2, lock, rows, to_py, vecn};
use super::problem::PyProblem;
use super::settings::PySqpSettings;
use super::solution::{PySqpSolution, PyTwoPhaseSolution};
use crate::belief::{planning_moments, ParticleBelief};
use crate::cost::{BeliefCost, BeliefMoments};
use crate::solver::{SqpSettings, SqpSolver};

/// `plan` on the belief's planning moments (`planning_moments`), with the
/// GIL released (the solver's and the belief's locks taken there); returns
/// the plan and the seconds the O(N) belief pass took.
fn plan_released<T: Send>(
    py: Python<'_>,
    solver: &Mutex<SqpSolver>,
    belief: &PyParticleBelief,
    start: Option<PyReadonlyArray1<'_, f64>>,
    plan: impl FnOnce(&mut SqpSolver, &BeliefMoments) -> crate::error::Result<T> + Send,
) -> PyResult<(T, f64)> {
    let start = start.map(|s| vecn(&s));
    py.detach(|| -> crate::error::Result<(T, f64)> {
        let mut guard = lock(solver);
        let solver: &mut SqpSolver = &mut guard;
        let b = belief.read();
        let b: &ParticleBelief = &b;
        let t0 = std::time::Instant::now();
        let moments = planning_moments(b, solver.problem().state_dim(), start, solver.problem().angles())?;
        let prep = t0.elapsed().as_secs_f64();
        Ok((plan(solver, &moments)?, prep))
    })
    .map_err(to_py)
}

/// The SQP planner for one problem; keeps its workspace between plans.
/// Threads sharing a planner take turns (a lock, waited for with the GIL released).
#[pyclass(name = "Planner", module = "beliefplan._core", frozen)]
pub struct PyPlanner {
    inner: Mutex<SqpSolver>,
    callbacks: CallbackErrors,
}

#[pymethods]
impl PyPlanner {
    #[new]
    #[pyo3(signature = (problem, settings=None))]
    fn new(problem: &PyProblem, settings: Option<&PySqpSettings>) -> PyResult<Self> {
        let s = settings.map_or_else(SqpSettings::default, |s| s.inner.clone());
        Ok(Self { inner: Mutex::new(SqpSolver::new(problem.inner.clone(), s).map_err(to_py)?), callbacks: problem.callbacks.clone() })
    }

    /// Plans from a belief (its MAP and scatter), or from `start` with the
    /// belief's scatter about it.
    #[pyo3(signature = (belief, horizon, initial_controls=None, start=None))]
    fn plan(
        &self,
        py: Python<'_>,
        belief: &PyParticleBelief,
        horizon: usize,
        initial_controls: Option<PyReadonlyArray2<'_, f64>>,
        start: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<PySqpSolution> {
        let u0 = initial_controls.map(|u| rows(&u));
        let (sol, prep) = self
            .callbacks
            .guard(py, || plan_released(py, &self.inner, belief, start, |solver, m| solver.solve(m, horizon, u0.as_deref())))?;
        PySqpSolution::new(py, &sol, prep)
    }

    /// The two-phase solve (convex problem, then the obstacle problem from its
    /// solution, with the penalty continuation).
    #[pyo3(signature = (belief, horizon, initial_controls=None, start=None))]
    fn plan_two_phase(
        &self,
        py: Python<'_>,
        belief: &PyParticleBelief,
        horizon: usize,
        initial_controls: Option<PyReadonlyArray2<'_, f64>>,
        start: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<PyTwoPhaseSolution> {
        let u0 = initial_controls.map(|u| rows(&u));
        let (sol, prep) = self
            .callbacks
            .guard(py, || plan_released(py, &self.inner, belief, start, |solver, m| solver.solve_two_phase(m, horizon, u0.as_deref())))?;
        PyTwoPhaseSolution::new(py, &sol, prep)
    }

    #[getter]
    fn settings(&self, py: Python<'_>) -> PySqpSettings {
        let inner = py.detach(|| lock(&self.inner).settings().clone());
        PySqpSettings { inner }
    }
}

/// Cost and gradient of `controls` (K x n_u) from the belief's MAP (or
/// `start`); `reference=True` evaluates the literal per-particle sum. The
/// spread is propagated along the rollout of `nominal` (K x n_u; `controls`
/// by default), held fixed: for nonlinear dynamics the gradient is the one
/// the SQP uses, with the linearisation held at the nominal.
#[pyfunction]
#[pyo3(signature = (problem, belief, controls, start=None, reference=false, nominal=None))]
pub(crate) fn evaluate_cost<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    belief: &PyParticleBelief,
    controls: PyReadonlyArray2<'_, f64>,
    start: Option<PyReadonlyArray1<'_, f64>>,
    reference: bool,
    nominal: Option<PyReadonlyArray2<'_, f64>>,
) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
    let k = controls.shape()[0];
    let nu = problem.inner.control_dim();
    if controls.shape()[1] != nu {
        return Err(PyValueError::new_err(format!("controls must have shape (K, {nu}), got {:?}", controls.shape())));
    }
    if let Some(n) = &nominal {
        if n.shape() != controls.shape() {
            return Err(PyValueError::new_err(format!(
                "nominal must have the controls' shape {:?}, got {:?}",
                controls.shape(),
                n.shape()
            )));
        }
    }
    let u = rows(&controls);
    let nominal = nominal.map(|n| rows(&n));
    let start = start.map(|s| vecn(&s));
    let p = &problem.inner;
    let (c, g) = problem.callbacks.guard(py, || {
        py.detach(|| -> crate::error::Result<(f64, Vec<f64>)> {
            let b: &ParticleBelief = &belief.read();
            let moments = planning_moments(b, p.state_dim(), start, p.angles())?;
            let cost = BeliefCost::new(p, &moments, k, nominal.as_deref().unwrap_or(&u))?;
            if reference {
                cost.evaluate_reference(b, &u)
            } else {
                cost.evaluate_with_gradient(&u)
            }
        })
        .map_err(to_py)
    })?;
    Ok((c, array2(py, g, k, nu)))
}
