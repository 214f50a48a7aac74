//! Platt's baseline planner and its typed result.

use numpy::{PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use super::belief::PyParticleBelief;
use super::convert::{array2, item_by_name, mat, to_py, vecn};
use crate::baseline::{PlattModel, PlattPlanner, PlattSettings, PlattSolution};

/// A Platt plan and what it cost (the Rust `PlattSolution`); `plan["status"]`
/// reads a field by name too (the result was a dict).
#[pyclass(name = "PlattSolution", module = "beliefplan._core", frozen)]
pub struct PyPlattSolution {
    /// "solved", "almost_solved", "max_iterations", "infeasible" or "numerical_error".
    #[pyo3(get)]
    status: &'static str,
    /// `status == "solved"` or `"almost_solved"`.
    #[pyo3(get)]
    success: bool,
    /// Clarabel's own status name.
    #[pyo3(get)]
    solver_status: String,
    /// u_0..u_{K-1}, (K, n_u).
    #[pyo3(get)]
    controls: Py<PyArray2<f64>>,
    /// The hypothesis path x_0..x_K, (K + 1, n_x).
    #[pyo3(get)]
    states: Py<PyArray2<f64>>,
    /// (1/N) sum y^i_K + alpha sum |u|^2 at the solution.
    #[pyo3(get)]
    objective: f64,
    /// Clarabel's iterations.
    #[pyo3(get)]
    iterations: u32,
    /// Counts of the QP as built.
    #[pyo3(get)]
    variables: usize,
    #[pyo3(get)]
    constraint_rows: usize,
    #[pyo3(get)]
    equality_constraints: usize,
    #[pyo3(get)]
    inequality_constraints: usize,
    #[pyo3(get)]
    cone_rows: usize,
    #[pyo3(get)]
    nonzeros: usize,
    /// The paper's counts: K n_u + N and N (K - 1) + 1.
    #[pyo3(get)]
    paper_variables: usize,
    #[pyo3(get)]
    paper_constraints: usize,
    /// Clarabel's primal and dual residuals and relative gap.
    #[pyo3(get)]
    primal_residual: f64,
    #[pyo3(get)]
    dual_residual: f64,
    #[pyo3(get)]
    gap: f64,
    /// Largest violation of any constraint at the returned point, from the model.
    #[pyo3(get)]
    max_violation: f64,
    /// Bytes of the QP's matrices.
    #[pyo3(get)]
    matrix_bytes: usize,
    /// Seconds building the QP, and in Clarabel.
    #[pyo3(get)]
    setup_time: f64,
    #[pyo3(get)]
    solve_time: f64,
}

impl PyPlattSolution {
    fn new(py: Python<'_>, s: &PlattSolution) -> Self {
        Self {
            status: s.status.name(),
            success: s.is_success(),
            solver_status: s.solver_status.clone(),
            controls: array2(py, s.controls.clone(), s.horizon, s.control_dim).unbind(),
            states: array2(py, s.hypothesis_states.clone(), s.horizon + 1, s.state_dim).unbind(),
            objective: s.objective,
            iterations: s.iterations,
            variables: s.variables,
            constraint_rows: s.constraint_rows,
            equality_constraints: s.equality_constraints,
            inequality_constraints: s.inequality_constraints,
            cone_rows: s.cone_rows,
            nonzeros: s.nonzeros,
            paper_variables: s.paper_variables,
            paper_constraints: s.paper_constraints,
            primal_residual: s.primal_residual,
            dual_residual: s.dual_residual,
            gap: s.gap,
            max_violation: s.max_violation,
            matrix_bytes: s.matrix_bytes,
            setup_time: s.setup_time,
            solve_time: s.solve_time,
        }
    }
}

#[pymethods]
impl PyPlattSolution {
    /// `plan["controls"]`: the fields by name.
    fn __getitem__<'py>(slf: &Bound<'py, Self>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        item_by_name(slf.as_any(), key)
    }
    fn __repr__(&self) -> String {
        format!(
            "PlattSolution(status='{}', solver_status='{}', objective={:?}, iterations={}, variables={}, solve_time={:?})",
            self.status, self.solver_status, self.objective, self.iterations, self.variables, self.solve_time
        )
    }
}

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
    #[pyo3(signature = (goal=None, u_max=Some(3.16), alpha=0.4, tolerance=1e-8, max_iterations=200, max_variables=20_000_000, time_limit=None, a=None, b=None, axis=0, gain=2.0, offset=0.0, max_memory_mb=8192.0))]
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
        max_memory_mb: f64,
    ) -> PyResult<Self> {
        let (a, b, goal) = (a.map(|a| mat(&a)), b.map(|b| mat(&b)), goal.map(|g| vecn(&g)));
        let model = PlattModel::light_dark_with(a, b, goal, axis, gain, offset, u_max).map_err(to_py)?;
        let settings = PlattSettings { alpha, tolerance, max_iterations, max_variables, max_memory_mb, time_limit };
        Ok(Self { inner: PlattPlanner::new(model, settings).map_err(to_py)? })
    }

    /// (variables, equality rows, inequality rows, cone rows) of the QP for N points over K steps.
    fn counts(&self, n: usize, k: usize) -> (usize, usize, usize, usize) {
        self.inner.counts(n, k)
    }

    /// Plans from `belief` (the hypothesis its MAP, or `hypothesis`).
    #[pyo3(signature = (belief, horizon, hypothesis=None))]
    fn plan(
        &self,
        py: Python<'_>,
        belief: &PyParticleBelief,
        horizon: usize,
        hypothesis: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<PyPlattSolution> {
        let h = hypothesis.map(|v| vecn(&v));
        let planner = &self.inner;
        let s = py
            .detach(|| {
                let b = belief.read();
                match h {
                    Some(h) => planner.solve(&b, &h, horizon),
                    None => planner.plan(&b, horizon),
                }
            })
            .map_err(to_py)?;
        Ok(PyPlattSolution::new(py, &s))
    }
}
