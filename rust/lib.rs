//! # beliefplan
//!
//! Feedback motion planning under non-Gaussian uncertainty, after
//! Rafieisakhaei, Tamjidi, Chakravorty and Kumar (ICRA 2016).
//!
//! A belief is a weighted particle set ([`belief::ParticleBelief`]). The
//! planner chooses K controls minimising
//!
//! ```text
//! J(u) = sum_{t=1..K} [ trace(W(x_t) Phi_t S Phi_t^T) + beta pen(x_t) ] + sum_t u_t^T V u_t
//! s.t.   x_K = x_goal,  |u_t|_2 <= u_max
//! ```
//!
//! where x_t is the MAP trajectory, W(x) = H^T R H the information weight of
//! the sensor, and S the scatter of the particles about the MAP. The particles
//! enter only through S, so one O(N n_x^2) pass prepares a solve whose cost is
//! independent of N ([`cost::BeliefCost`]). [`solver::SqpSolver`] solves it by
//! SQP with Clarabel QPs.
//!
//! ```
//! use std::sync::Arc;
//! use nalgebra::{DMatrix, DVector};
//! use beliefplan::{models::*, problem::PlanningProblem, cost::BeliefMoments, solver::*};
//!
//! let problem = PlanningProblem::new(
//!     Arc::new(LinearDynamics::light_dark(1e-4).unwrap()),
//!     Arc::new(LightDarkSensor::paper()),
//!     DVector::zeros(2),                    // goal
//!     DMatrix::identity(2, 2) * 0.065,      // V
//! ).unwrap().with_control_bound(3.16).unwrap();
//! let moments = BeliefMoments::new(
//!     DVector::from_vec(vec![1.8, 0.2]),
//!     DMatrix::identity(2, 2) * 0.1,
//! ).unwrap();
//! let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
//! let plan = solver.solve(&moments, 20, None).unwrap();
//! assert_eq!(plan.status, SqpStatus::Solved);
//! assert!(plan.state(20).iter().all(|v| v.abs() < 1e-8));
//! ```

// `!(v > 0.0)` rather than `v <= 0.0` is the project's NaN-rejecting test of
// a parameter (NaN fails every comparison): keep it readable as it is.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod baseline;
pub mod belief;
pub mod constraints;
pub mod cost;
pub mod error;
pub mod filter;
pub mod geometry;
pub mod models;
pub mod problem;
pub mod solver;

#[cfg(feature = "python")]
mod python;

/// The README's Rust examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

pub use baseline::{PlattModel, PlattPlanner, PlattSettings, PlattSolution, PlattStatus};
pub use belief::{GaussianMixture, MapEstimator, ParticleBelief};
pub use constraints::ControlSet;
pub use cost::{BeliefCost, BeliefMoments, ObstaclePenalty, StatePenalty};
pub use error::{BeliefPlanError, Result};
pub use filter::{FilterSettings, ParticleFilter, ResamplingScheme, TrueSystem};
pub use models::{
    BearingSensor, Dynamics, InformationModel, Landmark, LightDarkSensor, LinearDynamics, RangeBearingSensor, RangeSensor, UnicycleDynamics,
};
pub use problem::PlanningProblem;
pub use solver::{QpForm, SqpSettings, SqpSolution, SqpSolver, SqpStatus, TwoPhaseSolution};
