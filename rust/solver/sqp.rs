//! The SQP planner over the controls: each step a convex QP (the stage
//! Hessians' PSD model or their exact-curvature blend, the terminal
//! constraint linearised, the control bounds exact), then a backtracking line
//! search on the l1 merit J(u) + mu |x_K(u) - goal|_1; terminates on the KKT
//! residual. The iteration's phases are in `solver/iteration.rs`, the step's
//! kinds in [`super::step`], the QP backends in `solver/backend/`.

use std::time::Instant;

use super::iteration::{Cancel, SqpIteration};
use super::observer::{SqpObserver, StderrObserver};
use super::settings::{QpForm, SqpSettings};
use super::solution::SqpSolution;
use super::workspace::{Workspace, MAX_CONDENSED_VARIABLES};
use crate::belief::{MapEstimator, ParticleBelief};
use crate::cost::{BeliefCost, BeliefMoments};
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::problem::PlanningProblem;

/// The longest horizon a solve accepts (memory grows linearly with it).
pub const MAX_HORIZON: usize = 100_000;
pub use super::workspace::MAX_EXACT_QP_VARIABLES;

/// The planner. Owns the problem, the settings and a workspace reused across
/// solves of the same horizon (the receding-horizon loop replans with it).
pub struct SqpSolver {
    problem: PlanningProblem,
    settings: SqpSettings,
    map_estimator: MapEstimator,
    ws: Option<Workspace>,
    observer: Option<Box<dyn SqpObserver>>,
    /// The solves' cancellation while this solver runs one of parallel starts.
    pub(crate) cancel: Option<Cancel>,
    /// Solvers for the parallel starts (built on first use, kept for reuse).
    pub(crate) helpers: Vec<SqpSolver>,
}

impl std::fmt::Debug for SqpSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SqpSolver").field("problem", &self.problem).field("settings", &self.settings).finish()
    }
}

/// Initial controls must be K x n_u finite values.
pub(crate) fn check_initial_controls(u: &[f64], horizon: usize, nu: usize) -> Result<()> {
    if u.len() != horizon * nu {
        return Err(BeliefPlanError::shape(
            "initial controls",
            format!("{horizon}x{nu} ({} values)", horizon * nu),
            format!("{} values", u.len()),
        ));
    }
    check_finite("initial controls", u)
}

impl SqpSolver {
    /// A solver for `problem` (settings validated here).
    pub fn new(problem: PlanningProblem, settings: SqpSettings) -> Result<Self> {
        settings.validate()?;
        Ok(Self { problem, settings, map_estimator: MapEstimator::default(), ws: None, observer: None, cancel: None, helpers: Vec::new() })
    }

    pub fn problem(&self) -> &PlanningProblem {
        &self.problem
    }
    /// Mutable problem access drops the cached workspace (its QP pattern may change).
    pub fn problem_mut(&mut self) -> &mut PlanningProblem {
        self.ws = None;
        self.helpers.clear();
        &mut self.problem
    }
    pub fn settings(&self) -> &SqpSettings {
        &self.settings
    }
    pub fn set_settings(&mut self, settings: SqpSettings) -> Result<()> {
        settings.validate()?;
        self.settings = settings;
        self.ws = None;
        self.helpers.clear();
        Ok(())
    }
    pub fn map_estimator(&self) -> &MapEstimator {
        &self.map_estimator
    }
    pub fn set_map_estimator(&mut self, estimator: MapEstimator) {
        self.map_estimator = estimator;
    }
    /// Receives every iteration of later solves (`None`: none, or standard
    /// error when the settings are `verbose`).
    pub fn set_observer(&mut self, observer: Option<Box<dyn SqpObserver>>) {
        self.observer = observer;
    }

    /// Plans from a particle belief: its MAP and scatter (one O(N) pass), then [`Self::solve`].
    pub fn plan(&mut self, belief: &ParticleBelief, horizon: usize, initial_controls: Option<&[f64]>) -> Result<SqpSolution> {
        check_len("belief dimension", self.problem.state_dim(), belief.dim())?;
        let moments = BeliefMoments::from_belief_on(belief, &self.map_estimator, self.problem.angles())?;
        self.solve(&moments, horizon, initial_controls)
    }

    /// Solves the planning problem from `moments` over `horizon` steps,
    /// starting from `initial_controls` (flat K x n_u; when `None`, zeros for
    /// linear dynamics and a fit to the straight line to the goal otherwise),
    /// projected onto the control set.
    ///
    /// Errors only for bad input; every outcome of a started solve is a status.
    pub fn solve(&mut self, moments: &BeliefMoments, horizon: usize, initial_controls: Option<&[f64]>) -> Result<SqpSolution> {
        let beta = self.problem.penalty_weight();
        self.solve_weighted(moments, horizon, initial_controls, beta)
    }

    /// [`Self::solve`] with the penalties weighted by `beta` instead of the problem's.
    pub fn solve_weighted(
        &mut self,
        moments: &BeliefMoments,
        horizon: usize,
        initial_controls: Option<&[f64]>,
        beta: f64,
    ) -> Result<SqpSolution> {
        self.solve_stage(moments, horizon, initial_controls, beta, false)
    }

    /// [`Self::solve_weighted`]; with `intermediate`, as a continuation's
    /// intermediate stage (its solution is only the next stage's start): the
    /// stationarity and complementarity tolerances raised to
    /// `continuation_tolerance`, at most `continuation_stage_iterations`.
    pub(crate) fn solve_stage(
        &mut self,
        moments: &BeliefMoments,
        horizon: usize,
        initial_controls: Option<&[f64]>,
        beta: f64,
        intermediate: bool,
    ) -> Result<SqpSolution> {
        let t0 = Instant::now();
        self.check_solve_input(moments, horizon)?;
        let nu = self.problem.control_dim();
        let mut u0 = match initial_controls {
            Some(u) => {
                check_initial_controls(u, horizon, nu)?;
                u.to_vec()
            }
            // Nonlinear dynamics: a fit to the straight line to the goal
            // (linearised at zero controls, a unicycle cannot move sideways).
            None if !self.problem.dynamics().is_linear() => {
                let targets = super::tracking::straight_line_targets(&self.problem, &moments.map, horizon);
                super::tracking::tracking_controls(&self.problem, &moments.map, &targets, self.problem.goal_mask())
            }
            None => vec![0.0; horizon * nu],
        };
        self.problem.control_set().project_sequence(&mut u0);
        let mut ws = self.take_workspace(horizon)?;
        ws.begin_solve();
        let cost = BeliefCost::with_penalty_weight(&self.problem, moments, horizon, &u0, beta)?
            .following_the_iterate(self.settings.spread_follows_iterate);
        // x_K is the goal: its stage cost is a constant, left out of the
        // iteration, unless the goal leaves some of x_K free.
        let cost = if self.problem.goal_is_full() { cost.without_terminal_stage() } else { cost };
        ws.u.copy_from_slice(&u0);
        let mut stderr = StderrObserver;
        let observer: Option<&mut dyn SqpObserver> = match self.observer.as_deref_mut() {
            Some(o) => Some(o),
            None if self.settings.verbose => Some(&mut stderr),
            None => None,
        };
        let loosened;
        let settings = if intermediate {
            let mut s = self.settings.clone();
            s.tol_stationarity = s.tol_stationarity.max(s.continuation_tolerance);
            s.tol_complementarity = s.tol_complementarity.max(s.continuation_tolerance);
            s.max_iterations = s.max_iterations.min(s.continuation_stage_iterations);
            loosened = s;
            &loosened
        } else {
            &self.settings
        };
        let result = SqpIteration::new(&cost, settings, &mut ws, observer, t0).with_cancel(self.cancel.clone()).run();
        self.ws = Some(ws);
        Ok(result)
    }

    /// Bad input to a solve: horizon, form limits, the MAP, a goal out of reach.
    fn check_solve_input(&self, moments: &BeliefMoments, horizon: usize) -> Result<()> {
        let nx = self.problem.state_dim();
        let nu = self.problem.control_dim();
        if horizon < 1 {
            return Err(BeliefPlanError::InvalidHorizon(horizon));
        }
        if horizon > MAX_HORIZON {
            return Err(BeliefPlanError::param("horizon", horizon, format!("must be at most {MAX_HORIZON}")));
        }
        if self.settings.qp_form == QpForm::Condensed && horizon * nu > MAX_CONDENSED_VARIABLES {
            return Err(BeliefPlanError::param(
                "horizon",
                horizon,
                format!("the condensed QP's dense Hessian allows at most {MAX_CONDENSED_VARIABLES} controls; use qp_form = sparse"),
            ));
        }
        check_len("MAP state", nx, moments.map.len())?;
        check_finite("MAP state", moments.map.as_slice())?;
        if let Some(umax) = self.problem.u_max() {
            if let Some(reach) = self.problem.dynamics().reach_bound(horizon, umax) {
                let distance = self.problem.goal_distance(moments.map.as_slice());
                if distance > reach * (1.0 + 1e-12) {
                    return Err(BeliefPlanError::GoalUnreachable { distance, reach, horizon, u_max: umax });
                }
            }
        }
        if let (Some(lo), Some(hi)) = (self.problem.control_lower(), self.problem.control_upper()) {
            if let Some(reach) = self.problem.dynamics().reach_bound_box(horizon, lo.as_slice(), hi.as_slice()) {
                let distance = self.problem.goal_distance(moments.map.as_slice());
                if distance > reach * (1.0 + 1e-12) {
                    return Err(BeliefPlanError::GoalUnreachableInBox {
                        distance,
                        reach,
                        horizon,
                        lower: lo.iter().copied().collect(),
                        upper: hi.iter().copied().collect(),
                    });
                }
            }
        }
        Ok(())
    }

    /// The cached workspace when it fits this solve (and reuse is on), else a new one.
    fn take_workspace(&mut self, horizon: usize) -> Result<Workspace> {
        let (nx, nu, form) = (self.problem.state_dim(), self.problem.control_dim(), self.settings.qp_form);
        match self.ws.take() {
            Some(w) if self.settings.reuse_qp_solver && w.matches(horizon, form, nx, nu) => Ok(w),
            _ => Workspace::new(&self.problem, horizon, &self.settings),
        }
    }
}
