//! Python bindings (`beliefplan._core`): thin wrappers, one file per concept,
//! that convert NumPy arrays and Python values, release the GIL around the
//! numerical work and map [`crate::error::BeliefPlanError`] to Python
//! exceptions. The algorithms live in the core crate.

mod belief;
mod callbacks;
mod convert;
mod filter;
mod geometry;
mod models;
mod penalty;
mod planner;
mod platt;
mod problem;
mod sensors;
mod settings;
mod solution;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The names of the statuses a solve reports (the stub's `_SqpStatus` is checked against it).
    let statuses: Vec<&str> = crate::solver::SqpStatus::REPORTED.iter().map(|s| s.name()).collect();
    m.add("SQP_STATUSES", statuses)?;
    m.add_class::<belief::PyParticleBelief>()?;
    m.add_class::<belief::PyGaussianMixture>()?;
    m.add_class::<models::PyLinearDynamics>()?;
    m.add_class::<models::PyUnicycleDynamics>()?;
    m.add_class::<callbacks::PyPythonDynamics>()?;
    m.add_class::<sensors::PyLightDarkSensor>()?;
    m.add_class::<sensors::PyRangeSensor>()?;
    m.add_class::<sensors::PyBearingSensor>()?;
    m.add_class::<sensors::PyRangeBearingSensor>()?;
    m.add_class::<callbacks::PyPythonSensor>()?;
    m.add_class::<penalty::PyObstaclePenalty>()?;
    m.add_class::<problem::PyProblem>()?;
    m.add_class::<settings::PySqpSettings>()?;
    m.add_class::<solution::PySqpSolution>()?;
    m.add_class::<solution::PyTwoPhaseSolution>()?;
    m.add_class::<planner::PyPlanner>()?;
    m.add_class::<filter::PyParticleFilter>()?;
    m.add_class::<filter::PyTrueSystem>()?;
    m.add_class::<platt::PyPlattPlanner>()?;
    m.add_class::<platt::PyPlattSolution>()?;
    m.add_function(wrap_pyfunction!(planner::evaluate_cost, m)?)?;
    m.add_function(wrap_pyfunction!(sensors::information_field, m)?)?;
    geometry::register(m)?;
    Ok(())
}
