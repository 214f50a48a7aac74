//! Typed results of the SQP planner: `SqpSolution` and `TwoPhaseSolution`,
//! read-only fields with NumPy arrays for the trajectories.

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::convert::array2;
use crate::solver::two_phase::StartKind;
use crate::solver::{SqpSolution, TwoPhaseSolution};

/// The outcome of one SQP solve (the Rust `SqpSolution`).
#[pyclass(name = "SqpSolution", module = "beliefplan._core", frozen)]
pub struct PySqpSolution {
    /// u_0..u_{K-1}, (K, n_u).
    #[pyo3(get)]
    controls: Py<PyArray2<f64>>,
    /// The MAP trajectory x_0..x_K, (K + 1, n_x).
    #[pyo3(get)]
    states: Py<PyArray2<f64>>,
    /// The objective at `controls`.
    #[pyo3(get)]
    cost: f64,
    /// How the solve ended (`SqpStatus`'s name).
    #[pyo3(get)]
    status: &'static str,
    /// `status == "solved"`.
    #[pyo3(get)]
    success: bool,
    /// Why it is not solved (empty when solved).
    #[pyo3(get)]
    message: String,
    #[pyo3(get)]
    iterations: usize,
    #[pyo3(get)]
    qp_iterations: u32,
    #[pyo3(get)]
    clarabel_solves: usize,
    #[pyo3(get)]
    bound_free_solves: usize,
    #[pyo3(get)]
    ipm_solves: usize,
    #[pyo3(get)]
    exact_curvature_steps: usize,
    #[pyo3(get)]
    kkt_residual: f64,
    #[pyo3(get)]
    constraint_violation: f64,
    #[pyo3(get)]
    complementarity: f64,
    /// The multiplier of x_K = goal, (n_x,).
    #[pyo3(get)]
    terminal_multiplier: Py<PyArray1<f64>>,
    /// "condensed" or "sparse".
    #[pyo3(get)]
    qp_form: &'static str,
    /// Seconds by part: total, setup, assembly, qp, evaluation.
    #[pyo3(get)]
    timings: Py<PyDict>,
    /// Seconds in the solver (`timings["total"]`).
    #[pyo3(get)]
    solve_time: f64,
    /// Seconds of the belief's MAP and scatter before the solve (0 for the
    /// stages of a two-phase solve: see `TwoPhaseSolution.belief_time`).
    #[pyo3(get)]
    belief_time: f64,
}

impl PySqpSolution {
    pub(crate) fn new(py: Python<'_>, s: &SqpSolution, belief_time: f64) -> PyResult<Self> {
        let t = PyDict::new(py);
        let tm = &s.timings;
        for (name, v) in [("total", tm.total), ("setup", tm.setup), ("assembly", tm.assembly), ("qp", tm.qp), ("evaluation", tm.evaluation)]
        {
            t.set_item(name, v)?;
        }
        Ok(Self {
            controls: array2(py, s.controls.clone(), s.horizon, s.control_dim).unbind(),
            states: array2(py, s.states.clone(), s.horizon + 1, s.state_dim).unbind(),
            cost: s.cost,
            status: s.status.name(),
            success: s.status.is_success(),
            message: s.message.clone(),
            iterations: s.iterations,
            qp_iterations: s.qp_iterations,
            clarabel_solves: s.clarabel_solves,
            bound_free_solves: s.bound_free_solves,
            ipm_solves: s.ipm_solves,
            exact_curvature_steps: s.exact_curvature_steps,
            kkt_residual: s.kkt_residual,
            constraint_violation: s.constraint_violation,
            complementarity: s.complementarity,
            terminal_multiplier: PyArray1::from_slice(py, &s.terminal_multiplier).unbind(),
            qp_form: s.qp_form.name(),
            timings: t.unbind(),
            solve_time: s.timings.total,
            belief_time,
        })
    }
}

#[pymethods]
impl PySqpSolution {
    fn __repr__(&self) -> String {
        let message = if self.message.is_empty() { String::new() } else { format!(", message={:?}", self.message) };
        format!(
            "SqpSolution(status='{}'{message}, cost={:?}, iterations={}, kkt_residual={:e}, constraint_violation={:e}, solve_time={:?})",
            self.status, self.cost, self.iterations, self.kkt_residual, self.constraint_violation, self.solve_time
        )
    }
}

/// The outcome of the two-phase solve (the Rust `TwoPhaseSolution`).
#[pyclass(name = "TwoPhaseSolution", module = "beliefplan._core", frozen)]
pub struct PyTwoPhaseSolution {
    /// Phase 1's solution (the convex problem, beta = 0); None when
    /// initial controls were given, or without a penalty, or with beta = 0.
    #[pyo3(get)]
    convex: Option<Py<PySqpSolution>>,
    /// The obstacle problem's solution (the last stage of the continuation).
    #[pyo3(get)]
    solution: Py<PySqpSolution>,
    /// The betas phase 2 solved for (last = the problem's beta).
    #[pyo3(get)]
    penalty_weights: Vec<f64>,
    /// SQP iterations of each of phase 2's solves.
    #[pyo3(get)]
    stage_iterations: Vec<usize>,
    /// Counts over every solve of both phases.
    #[pyo3(get)]
    total_iterations: usize,
    #[pyo3(get)]
    total_qp_iterations: u32,
    #[pyo3(get)]
    total_clarabel_solves: usize,
    #[pyo3(get)]
    total_bound_free_solves: usize,
    #[pyo3(get)]
    total_ipm_solves: usize,
    #[pyo3(get)]
    total_exact_curvature_steps: usize,
    /// Seconds over every solve.
    #[pyo3(get)]
    total_time: f64,
    /// Seconds of the belief's MAP and scatter before the solves.
    #[pyo3(get)]
    belief_time: f64,
    /// Every start's phase 2: dicts with start ("given", "convex" or
    /// "route"), route (its index, or None), length (the route's, or None),
    /// status, cost, iterations, collision_free, penalty (beta sum_t pen_t)
    /// and within_berth (penalty <= the boundary value P_b).
    #[pyo3(get)]
    candidates: Py<PyAny>,
    /// The index in `candidates` of the plan kept.
    #[pyo3(get)]
    chosen: usize,
    /// The plan's MAP path against the problem's obstacles, segment by segment (None without them).
    #[pyo3(get)]
    collision_free: Option<bool>,
    /// Seconds spent finding the global routes.
    #[pyo3(get)]
    route_time: f64,
}

fn candidate_dicts(py: Python<'_>, s: &TwoPhaseSolution) -> PyResult<Py<PyAny>> {
    let list = pyo3::types::PyList::empty(py);
    for c in &s.candidates {
        let d = PyDict::new(py);
        d.set_item("start", c.start.name())?;
        let (route, length, clearance) = match c.start {
            StartKind::Route { index, length, clearance } => (Some(index), Some(length), Some(clearance)),
            _ => (None, None, None),
        };
        d.set_item("route", route)?;
        d.set_item("length", length)?;
        d.set_item("clearance", clearance)?;
        d.set_item("status", c.status.name())?;
        d.set_item("cost", c.cost)?;
        d.set_item("iterations", c.iterations)?;
        d.set_item("collision_free", c.collision_free)?;
        d.set_item("penalty", c.penalty)?;
        d.set_item("within_berth", c.within_berth)?;
        list.append(d)?;
    }
    Ok(list.into_any().unbind())
}

impl PyTwoPhaseSolution {
    pub(crate) fn new(py: Python<'_>, s: &TwoPhaseSolution, belief_time: f64) -> PyResult<Self> {
        let convex = match &s.convex {
            Some(c) => Some(Py::new(py, PySqpSolution::new(py, c, 0.0)?)?),
            None => None,
        };
        Ok(Self {
            convex,
            solution: Py::new(py, PySqpSolution::new(py, &s.solution, 0.0)?)?,
            penalty_weights: s.penalty_weights.clone(),
            stage_iterations: s.stage_iterations.clone(),
            total_iterations: s.total_iterations,
            total_qp_iterations: s.total_qp_iterations,
            total_clarabel_solves: s.total_clarabel_solves,
            total_bound_free_solves: s.total_bound_free_solves,
            total_ipm_solves: s.total_ipm_solves,
            total_exact_curvature_steps: s.total_exact_curvature_steps,
            total_time: s.total_time,
            belief_time,
            candidates: candidate_dicts(py, s)?,
            chosen: s.chosen,
            collision_free: s.collision_free,
            route_time: s.route_time,
        })
    }
}

#[pymethods]
impl PyTwoPhaseSolution {
    fn __repr__(&self) -> String {
        let s = self.solution.get();
        format!(
            "TwoPhaseSolution(status='{}', cost={:?}, convex={}, penalty_weights={:?}, total_iterations={}, total_time={:?})",
            s.status,
            s.cost,
            if self.convex.is_some() { "SqpSolution(...)" } else { "None" },
            self.penalty_weights,
            self.total_iterations,
            self.total_time
        )
    }
}
