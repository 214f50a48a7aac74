//! SQP over the controls: each step a convex QP (Gauss-Newton Hessian, the
//! terminal constraint linearised, the control bounds exact) solved by
//! Clarabel, then a backtracking line search on the l1 merit
//! J(u) + mu |x_K(u) - goal|_1. Terminates on the KKT residual.
//!
//! The iterates stay inside the control bounds (the start is projected onto
//! them and each step is a convex combination of two feasible points), so the
//! merit only has to account for the terminal constraint.

use std::time::Instant;

use super::qp::{QpOutcome, QpWorkspace};
use super::riccati::{solve_without_bounds, within_bounds};
use super::settings::{QpForm, SqpSettings};
use super::solution::{SqpSolution, SqpStatus, SqpTimings};
use crate::belief::{MapEstimator, ParticleBelief};
use crate::cost::{BeliefCost, BeliefMoments, Trajectory};
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::problem::PlanningProblem;

/// The longest horizon a solve accepts (memory grows linearly with it).
pub const MAX_HORIZON: usize = 100_000;
/// The most controls K n_u the condensed (dense) QP form accepts.
pub const MAX_CONDENSED_VARIABLES: usize = 4_000;
/// The most controls for which an exact-curvature step with active bounds is
/// posed as a condensed QP when the settings chose the sparse form.
pub const MAX_EXACT_QP_VARIABLES: usize = 400;

/// Buffers for one (horizon, QP form); kept between solves.
struct Workspace {
    traj: Trajectory,
    trial: Trajectory,
    qp: QpWorkspace,
    grad: Vec<f64>,
    u: Vec<f64>,
    u_trial: Vec<f64>,
    /// Stage Hessians between the projected and the exact ones (curvature steps).
    blend: Vec<nalgebra::DMatrix<f64>>,
    /// A condensed QP for exact-curvature steps whose bounds are active (its
    /// Hessian is the reduced one, positive definite where the lifted one is
    /// not PSD); swapped with `qp` for the iterations that use it.
    alt: Option<QpWorkspace>,
    swapped: bool,
}

/// The planner. Owns the problem, the settings and a workspace reused across
/// solves of the same horizon (the receding-horizon loop replans with it).
pub struct SqpSolver {
    problem: PlanningProblem,
    settings: SqpSettings,
    map_estimator: MapEstimator,
    ws: Option<Workspace>,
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

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

impl SqpSolver {
    /// A solver for `problem` (settings validated here).
    pub fn new(problem: PlanningProblem, settings: SqpSettings) -> Result<Self> {
        settings.validate()?;
        Ok(Self { problem, settings, map_estimator: MapEstimator::default(), ws: None })
    }

    pub fn problem(&self) -> &PlanningProblem {
        &self.problem
    }
    /// Mutable problem access drops the cached workspace (its QP pattern may change).
    pub fn problem_mut(&mut self) -> &mut PlanningProblem {
        self.ws = None;
        &mut self.problem
    }
    pub fn settings(&self) -> &SqpSettings {
        &self.settings
    }
    pub fn set_settings(&mut self, settings: SqpSettings) -> Result<()> {
        settings.validate()?;
        self.settings = settings;
        self.ws = None;
        Ok(())
    }
    /// Changes beta without dropping the workspace (the QP's pattern does not depend on it).
    pub(crate) fn set_penalty_weight_in_place(&mut self, beta: f64) -> Result<()> {
        self.problem.set_penalty_weight(beta)
    }
    pub fn map_estimator(&self) -> &MapEstimator {
        &self.map_estimator
    }
    pub fn set_map_estimator(&mut self, estimator: MapEstimator) {
        self.map_estimator = estimator;
    }

    /// Plans from a particle belief: its MAP and scatter (one O(N) pass), then [`Self::solve`].
    pub fn plan(&mut self, belief: &ParticleBelief, horizon: usize, initial_controls: Option<&[f64]>) -> Result<SqpSolution> {
        check_len("belief dimension", self.problem.state_dim(), belief.dim())?;
        let moments = BeliefMoments::from_belief(belief, &self.map_estimator);
        self.solve(&moments, horizon, initial_controls)
    }

    /// Solves the planning problem from `moments` over `horizon` steps,
    /// starting from `initial_controls` (flat K x n_u; zeros when `None`),
    /// projected onto the control bounds.
    ///
    /// Errors only for bad input; every outcome of a started solve is a status.
    pub fn solve(&mut self, moments: &BeliefMoments, horizon: usize, initial_controls: Option<&[f64]>) -> Result<SqpSolution> {
        let t0 = Instant::now();
        let nx = self.problem.state_dim();
        let nu = self.problem.control_dim();
        if horizon < 1 {
            return Err(BeliefPlanError::InvalidHorizon(horizon));
        }
        if horizon > MAX_HORIZON {
            return Err(BeliefPlanError::param("horizon", horizon, format!("must be at most {MAX_HORIZON}")));
        }
        if self.settings.qp_form == crate::solver::QpForm::Condensed && horizon * nu > MAX_CONDENSED_VARIABLES {
            return Err(BeliefPlanError::param(
                "horizon",
                horizon,
                format!("the condensed QP's dense Hessian allows at most {MAX_CONDENSED_VARIABLES} controls; use qp_form = sparse"),
            ));
        }
        check_len("MAP state", nx, moments.map.len())?;
        check_finite("MAP state", moments.map.as_slice())?;
        let mut u0 = match initial_controls {
            Some(u) => {
                check_initial_controls(u, horizon, nu)?;
                u.to_vec()
            }
            None => vec![0.0; horizon * nu],
        };
        if let Some(umax) = self.problem.u_max() {
            if let Some(reach) = self.problem.dynamics().reach_bound(horizon, umax) {
                let distance = (self.problem.goal() - &moments.map).norm();
                if distance > reach * (1.0 + 1e-12) {
                    return Err(BeliefPlanError::GoalUnreachable { distance, reach, horizon, u_max: umax });
                }
            }
        }
        for t in 0..horizon {
            self.problem.project_control(&mut u0[t * nu..(t + 1) * nu]);
        }
        let cost = BeliefCost::new(&self.problem, moments, horizon, &u0)?.without_terminal_stage();
        let form = self.settings.qp_form;
        let reuse = self.ws.as_ref().is_some_and(|w| w.qp.matches(horizon, form, nx, nu) && self.settings.reuse_qp_solver);
        let mut ws = match self.ws.take() {
            Some(w) if reuse => w,
            _ => Workspace {
                traj: cost.trajectory(),
                trial: cost.trajectory(),
                qp: QpWorkspace::new(&self.problem, horizon, form, &self.settings)?,
                grad: vec![0.0; horizon * nu],
                u: vec![0.0; horizon * nu],
                u_trial: vec![0.0; horizon * nu],
                blend: vec![nalgebra::DMatrix::zeros(nx, nx); horizon],
                alt: None,
                swapped: false,
            },
        };
        ws.u.copy_from_slice(&u0);
        let result = run_sqp(&cost, &self.settings, &mut ws, t0);
        self.ws = Some(ws);
        Ok(result)
    }
}

/// The SQP iteration proper.
fn run_sqp(cost: &BeliefCost<'_>, settings: &SqpSettings, ws: &mut Workspace, t0: Instant) -> SqpSolution {
    let problem = cost.problem();
    let goal = problem.goal().clone();
    let (nx, nu, k) = (problem.state_dim(), problem.control_dim(), cost.horizon());
    let mut timings = SqpTimings::default();

    let te = Instant::now();
    cost.rollout(&ws.u, &mut ws.traj);
    let mut j = cost.stage_costs(&mut ws.traj, true);
    cost.gradient(&mut ws.traj, &mut ws.grad);
    timings.evaluation += te.elapsed().as_secs_f64();
    timings.setup = t0.elapsed().as_secs_f64();

    let terminal_violation = |traj: &Trajectory| -> (f64, f64) {
        let c = traj.terminal() - &goal;
        (c.amax(), c.abs().sum())
    };

    let mut status = SqpStatus::MaxIterations;
    let mut message = String::new();
    let mut iterations = 0;
    let mut qp_iterations = 0u32;
    let mut kkt = f64::INFINITY;
    let mut comp = f64::INFINITY;
    let mut mu = 1.0f64;
    let mut have_duals = false;
    let mut bound_free_solves = 0usize;
    let mut clarabel_solves = 0usize;
    let mut exact_curvature_steps = 0usize;
    // Exact-curvature QPs with active bounds go to Clarabel condensed; off for
    // the rest of the solve once one of them needs a short step (its model
    // was no better than the projection's there).
    let mut exact_qp_enabled = true;
    // Set when an exact-curvature step failed its line search: the next
    // iteration uses the projected model only.
    let mut force_psd = false;

    if !j.is_finite() || ws.grad.iter().any(|g| !g.is_finite()) {
        status = SqpStatus::NumericalError;
        message = "cost or gradient is not finite at the initial controls".into();
    } else {
        for iter in 1..=settings.max_iterations {
            if let Some(limit) = settings.time_limit {
                if t0.elapsed().as_secs_f64() > limit {
                    status = SqpStatus::TimeLimit;
                    message = format!("time limit of {limit} s reached after {} iterations", iter - 1);
                    break;
                }
            }
            iterations = iter;
            // The QP without bounds first: its solution is the QP's when it meets them.
            let mut solved_without_bounds = false;
            let mut step_kind = "qp";
            let mut blend_convex = false;
            let mut tau_used = 0.0;
            let psd_only = std::mem::replace(&mut force_psd, false);
            if settings.bound_screening {
                let tq = Instant::now();
                // With the exact curvature first (Newton's step where the
                // projection's model is too stiff), when the reduced QP stays convex.
                // H_psd + tau (H_exact - H_psd): the largest tau of a few
                // for which every stage's Q_uu stays positive definite.
                let mut exact = None;
                blend_convex = false;
                if settings.exact_curvature && ws.traj.curvature_differs && !psd_only {
                    for tau in [1.0, 0.5, 0.25, 0.1] {
                        for t in 0..k {
                            let (hp, he) = (&ws.traj.stage_hess[t], &ws.traj.stage_hess_exact[t]);
                            let b = &mut ws.blend[t];
                            b.copy_from(hp);
                            *b += tau * (he - hp);
                        }
                        if let Some(sol) = solve_without_bounds(problem, &ws.traj, &ws.blend, &ws.u) {
                            tau_used = tau;
                            if within_bounds(problem, &sol.0) {
                                exact = Some(sol);
                            } else {
                                // Convex with this blend, but a bound is active: Clarabel, condensed.
                                blend_convex = true;
                            }
                            break;
                        }
                    }
                }
                if exact.is_some() {
                    exact_curvature_steps += 1;
                }
                step_kind = if exact.is_some() { "exact" } else { "psd" };
                let direct = exact.or_else(|| {
                    solve_without_bounds(problem, &ws.traj, &ws.traj.stage_hess, &ws.u).filter(|(v, _)| within_bounds(problem, v))
                });
                timings.qp += tq.elapsed().as_secs_f64();
                if let Some((v, lambda)) = direct {
                    ws.qp.set_bound_free_solution(&v, &lambda);
                    bound_free_solves += 1;
                    solved_without_bounds = true;
                }
            }
            let outcome = if solved_without_bounds {
                QpOutcome::Solved
            } else {
                clarabel_solves += 1;
                // The dense condensed QP only where it is cheap, or where the settings chose it.
                let condensed_ok = if settings.qp_form == QpForm::Condensed {
                    k * nu <= MAX_CONDENSED_VARIABLES
                } else {
                    k * nu <= MAX_EXACT_QP_VARIABLES
                };
                let mut outcome = None;
                if blend_convex && exact_qp_enabled && condensed_ok {
                    // The exact-curvature QP with the bounds, condensed (its P is the reduced Hessian).
                    if ws.qp.form != QpForm::Condensed {
                        if ws.alt.is_none() {
                            match QpWorkspace::new(problem, k, QpForm::Condensed, settings) {
                                Ok(q) => ws.alt = Some(q),
                                Err(_) => {}
                            }
                        }
                        if let Some(alt) = ws.alt.as_mut() {
                            std::mem::swap(&mut ws.qp, alt);
                            ws.swapped = !ws.swapped;
                        }
                    }
                    if ws.qp.form == QpForm::Condensed {
                        let ta = Instant::now();
                        ws.qp.assemble(problem, &ws.traj, &ws.blend, &ws.grad, &ws.u);
                        timings.assembly += ta.elapsed().as_secs_f64();
                        let tq = Instant::now();
                        let solved = ws.qp.solve();
                        timings.qp += tq.elapsed().as_secs_f64();
                        qp_iterations += ws.qp.iterations;
                        if let Ok(QpOutcome::Solved) = solved {
                            outcome = Some(QpOutcome::Solved);
                            exact_curvature_steps += 1;
                            step_kind = "exact-qp";
                        }
                    }
                }
                match outcome {
                    Some(o) => o,
                    None => {
                        // The projected QP in the form the settings chose.
                        if ws.swapped {
                            if let Some(alt) = ws.alt.as_mut() {
                                std::mem::swap(&mut ws.qp, alt);
                            }
                            ws.swapped = false;
                        }
                        let ta = Instant::now();
                        ws.qp.assemble(problem, &ws.traj, &ws.traj.stage_hess, &ws.grad, &ws.u);
                        timings.assembly += ta.elapsed().as_secs_f64();
                        let tq = Instant::now();
                        let solved = ws.qp.solve();
                        timings.qp += tq.elapsed().as_secs_f64();
                        qp_iterations += ws.qp.iterations;
                        match solved {
                            Ok(o) => o,
                            Err(e) => {
                                status = SqpStatus::NumericalError;
                                message = e.to_string();
                                break;
                            }
                        }
                    }
                }
            };
            match outcome {
                QpOutcome::Solved => {}
                QpOutcome::Infeasible => {
                    status = SqpStatus::Infeasible;
                    message = if problem.dynamics().is_linear() {
                        format!(
                            "the goal cannot be reached in {k} steps under the control bounds (|u| <= {}{}): \
                             the QP of iteration {iter} has no feasible point; raise the horizon or the bound",
                            problem.u_max().map_or("inf".to_string(), |v| v.to_string()),
                            if problem.control_lower().is_some() { " and the box" } else { "" }
                        )
                    } else {
                        format!("the linearised terminal constraint of iteration {iter} cannot be met under the control bounds")
                    };
                    break;
                }
                QpOutcome::Failed => {
                    status = SqpStatus::NumericalError;
                    message = format!("the QP solver failed at iteration {iter} (Clarabel: {})", ws.qp.last_status);
                    break;
                }
            }
            have_duals = true;
            let lam_norm = inf_norm(ws.qp.terminal_multiplier());
            if mu < 1.5 * lam_norm + 1e-8 {
                mu = 2.0 * lam_norm + 1e-8;
            }
            // Direction and merit.
            let v = ws.qp.controls();
            let (_, c1) = terminal_violation(&ws.traj);
            let mut dir = 0.0;
            for i in 0..ws.u.len() {
                dir += ws.grad[i] * (v[i] - ws.u[i]);
            }
            let dmerit = dir - mu * c1;
            let m0 = j + mu * c1;
            let te = Instant::now();
            let mut alpha = 1.0;
            let mut accepted = None;
            for _ in 0..settings.line_search_max_steps {
                for i in 0..ws.u.len() {
                    ws.u_trial[i] = ws.u[i] + alpha * (v[i] - ws.u[i]);
                }
                cost.rollout(&ws.u_trial, &mut ws.trial);
                let jt = cost.stage_costs(&mut ws.trial, false);
                let (_, ct) = terminal_violation(&ws.trial);
                let mt = jt + mu * ct;
                let slack = 1e-13 * m0.abs().max(1.0);
                if mt.is_finite() && mt <= m0 + settings.armijo * alpha * dmerit.min(0.0) + slack {
                    accepted = Some(jt);
                    break;
                }
                alpha *= 0.5;
            }
            let Some(_) = accepted else {
                timings.evaluation += te.elapsed().as_secs_f64();
                if step_kind.starts_with("exact") {
                    // The exact model's step found no decrease: redo the
                    // iteration with the projected (convex) model.
                    force_psd = true;
                    exact_qp_enabled = false;
                    if iter == settings.max_iterations {
                        message = format!("{} iterations without meeting the tolerances (kkt {kkt:.2e})", settings.max_iterations);
                    }
                    continue;
                }
                status = SqpStatus::LineSearchFailed;
                message = format!(
                    "no sufficient decrease of the merit function along the QP step at iteration {iter} \
                     (directional derivative {dmerit:.3e})"
                );
                break;
            };
            if step_kind == "exact-qp" && alpha < 0.25 {
                exact_qp_enabled = false;
            }
            let step = inf_norm(&ws.u.iter().zip(&ws.u_trial).map(|(a, b)| a - b).collect::<Vec<_>>());
            std::mem::swap(&mut ws.u, &mut ws.u_trial);
            std::mem::swap(&mut ws.traj, &mut ws.trial);
            j = cost.stage_costs(&mut ws.traj, true);
            // The QP meets x_K = goal only to its own tolerance: correct the
            // residual by the minimum-norm change of the controls off their bounds.
            let (feas0, _) = terminal_violation(&ws.traj);
            if feas0 > 0.1 * settings.tol_feasibility {
                ws.qp.terminal_jacobian(&ws.traj);
                let r = &goal - ws.traj.terminal();
                ws.u_trial.copy_from_slice(&ws.u);
                if ws.qp.feasibility_correction(problem, &mut ws.u_trial, &r) {
                    cost.rollout(&ws.u_trial, &mut ws.trial);
                    let jt = cost.stage_costs(&mut ws.trial, true);
                    if terminal_violation(&ws.trial).0 < feas0 && jt.is_finite() {
                        std::mem::swap(&mut ws.u, &mut ws.u_trial);
                        std::mem::swap(&mut ws.traj, &mut ws.trial);
                        j = jt;
                    }
                }
            }
            cost.gradient(&mut ws.traj, &mut ws.grad);
            timings.evaluation += te.elapsed().as_secs_f64();
            // KKT at the new point with the QP's multipliers.
            let ta = Instant::now();
            ws.qp.terminal_jacobian(&ws.traj);
            let (st, cp) = ws.qp.kkt_residuals(problem, &ws.grad, &ws.u);
            timings.assembly += ta.elapsed().as_secs_f64();
            kkt = st;
            comp = cp;
            let (feas, _) = terminal_violation(&ws.traj);
            let scale = inf_norm(&ws.grad).max(1.0);
            if settings.verbose {
                eprintln!(
                    "sqp {iter:3}  cost {j:.10e}  kkt {kkt:.2e}  feas {feas:.2e}  comp {comp:.2e}  step {step:.2e}  alpha {alpha:.3}  {step_kind} (tau {tau_used})  qp_it {}",
                    if solved_without_bounds { 0 } else { ws.qp.iterations }
                );
            }
            let finite = j.is_finite() && ws.traj.terminal().iter().all(|v| v.is_finite()) && ws.grad.iter().all(|g| g.is_finite());
            if !finite {
                status = SqpStatus::NumericalError;
                message = format!("the cost, its gradient or the MAP trajectory became non-finite at iteration {iter}");
                break;
            }
            if kkt <= settings.tol_stationarity * scale && feas <= settings.tol_feasibility && comp <= settings.tol_complementarity {
                status = SqpStatus::Solved;
                break;
            }
            if iter == settings.max_iterations {
                message = format!(
                    "{} iterations without meeting the tolerances (kkt {kkt:.2e}, feasibility {feas:.2e})",
                    settings.max_iterations
                );
            }
        }
    }

    let (feas, _) = terminal_violation(&ws.traj);
    let mut bound_violation = 0.0f64;
    for t in 0..k {
        let ut = &ws.u[t * nu..(t + 1) * nu];
        if let Some(umax) = problem.u_max() {
            bound_violation = bound_violation.max(ut.iter().map(|v| v * v).sum::<f64>().sqrt() - umax);
        }
        if let (Some(lo), Some(hi)) = (problem.control_lower(), problem.control_upper()) {
            for i in 0..nu {
                bound_violation = bound_violation.max(lo[i] - ut[i]).max(ut[i] - hi[i]);
            }
        }
    }
    // The objective reported includes the terminal stage the iteration left out.
    let cost_value = j + cost.terminal_stage_cost(&mut ws.traj);
    timings.total = t0.elapsed().as_secs_f64();
    let solution = SqpSolution {
        status,
        message,
        controls: ws.u.clone(),
        states: ws.traj.states_flat(),
        horizon: k,
        state_dim: nx,
        control_dim: nu,
        cost: cost_value,
        iterations,
        qp_iterations,
        clarabel_solves,
        bound_free_solves,
        exact_curvature_steps,
        kkt_residual: if have_duals { kkt } else { f64::NAN },
        constraint_violation: feas.max(bound_violation.max(0.0)),
        complementarity: if have_duals { comp } else { f64::NAN },
        terminal_multiplier: if have_duals { ws.qp.terminal_multiplier().to_vec() } else { vec![f64::NAN; nx] },
        qp_form: settings.qp_form,
        timings,
    };
    // The workspace keeps the settings' QP form between solves.
    if ws.swapped {
        if let Some(alt) = ws.alt.as_mut() {
            std::mem::swap(&mut ws.qp, alt);
        }
        ws.swapped = false;
    }
    solution
}
