//! The SQP iteration as named phases over the workspace:
//! `compute_step -> line_search -> correct_feasibility -> measure ->
//! check_termination`, each a method of [`SqpIteration`].
//!
//! The iterates stay inside the control set (the start is projected onto it,
//! a step is a convex combination of two points of it, and the projected
//! search's trials are projected onto it, the terminal correction refused
//! when it would leave it), so the l1 merit J(u) + mu |x_K(u) - goal|_1 only
//! has to account for the terminal constraint.

use std::time::Instant;

use super::observer::{IterationInfo, SqpObserver};
use super::settings::SqpSettings;
use super::solution::{SqpSolution, SqpStatus, SqpTimings};
use super::step::StepKind;
use super::workspace::{StepCounts, StepFailure, StepFlags, Workspace};
use crate::cost::{BeliefCost, Trajectory};

/// Iterations over which the `max_iterations` message judges the objective's trend.
const TREND_WINDOW: usize = 10;
/// A relative fall of the objective over [`TREND_WINDOW`] iterations below
/// which it has settled.
const SETTLED: f64 = 1e-9;

/// The end of a solve: its status and why.
pub(crate) struct Stop {
    pub status: SqpStatus,
    pub message: String,
}

impl Stop {
    fn new(status: SqpStatus, message: impl Into<String>) -> Self {
        Self { status, message: message.into() }
    }
}

/// The state the iteration carries from one step to the next.
pub(crate) struct SqpIteration<'a, 'p> {
    cost: &'a BeliefCost<'p>,
    settings: &'a SqpSettings,
    ws: &'a mut Workspace,
    observer: Option<&'a mut dyn SqpObserver>,
    t0: Instant,
    /// Objective at the current iterate (without the terminal stage).
    j: f64,
    /// Merit penalty on |x_K - goal|_1.
    mu: f64,
    kkt: f64,
    comp: f64,
    /// max(1, |grad|, |C^T lambda|, |A_c^T z|) at the iterate: the scale
    /// stationarity and complementarity are judged against.
    scale: f64,
    have_duals: bool,
    /// Exact-curvature QPs with active bounds are paused until this
    /// iteration after one failed its line search, or needed a short step
    /// (below 1/4) where the projected model's last step was longer; each
    /// pause is twice the last (`exact_qp_backoff`), so a model that keeps
    /// failing is tried ever more rarely and one that failed once far from
    /// the solution is used again near it; an exact step of 1/4 or more ends
    /// the series (the next pause is one iteration again).
    exact_qp_resume: usize,
    exact_qp_backoff: usize,
    /// The step length of the last projected-model step (1 before one).
    psd_alpha: f64,
    counts: StepCounts,
    /// The objective after iteration i at `recent[i % (TREND_WINDOW + 1)]`
    /// (the last [`TREND_WINDOW`] + 1 of them, no allocation): the
    /// `max_iterations` message says whether it was still falling.
    recent: [f64; TREND_WINDOW + 1],
    timings: SqpTimings,
    iterations: usize,
    cancel: Option<Cancel>,
}

/// A solve's cancellation: it stops once `first_good` (shared by parallel
/// starts) falls below its own `index` (an earlier start was kept).
#[derive(Debug, Clone)]
pub(crate) struct Cancel {
    pub first_good: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    pub index: usize,
    /// SQP iterations this start has run, over its stages (another start may wait on it).
    pub progress: Option<std::sync::Arc<std::sync::atomic::AtomicUsize>>,
}

impl Cancel {
    pub fn is_set(&self) -> bool {
        self.first_good.load(std::sync::atomic::Ordering::Relaxed) < self.index
    }
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

fn terminal_violation(traj: &Trajectory, problem: &crate::problem::PlanningProblem) -> (f64, f64) {
    let mut c = traj.terminal().clone();
    problem.goal_residual(traj.terminal().as_slice(), c.as_mut_slice());
    (c.amax(), c.abs().sum())
}

impl<'a, 'p> SqpIteration<'a, 'p> {
    /// Rolls out the start (`ws.u`) and evaluates the cost and gradient there.
    pub fn new(
        cost: &'a BeliefCost<'p>,
        settings: &'a SqpSettings,
        ws: &'a mut Workspace,
        observer: Option<&'a mut dyn SqpObserver>,
        t0: Instant,
    ) -> Self {
        let mut timings = SqpTimings::default();
        let te = Instant::now();
        cost.rollout(&ws.u, &mut ws.traj);
        let j = cost.stage_costs(&mut ws.traj, true);
        cost.gradient(&mut ws.traj, &mut ws.grad);
        // No multiplier yet (and none from the workspace's history): the first curvature is J's alone.
        cost.add_dynamics_curvature(&mut ws.traj, &vec![0.0; ws.nx]);
        ws.terminal.compute(&ws.traj);
        timings.evaluation += te.elapsed().as_secs_f64();
        timings.setup = t0.elapsed().as_secs_f64();
        Self {
            cost,
            settings,
            ws,
            observer,
            t0,
            j,
            mu: 1.0,
            kkt: f64::INFINITY,
            comp: f64::INFINITY,
            scale: 1.0,
            have_duals: false,
            exact_qp_resume: 0,
            exact_qp_backoff: 1,
            psd_alpha: 1.0,
            counts: StepCounts::default(),
            recent: [f64::NAN; TREND_WINDOW + 1],
            timings,
            iterations: 0,
            cancel: None,
        }
    }

    /// Stops at the next iteration once `cancel` is set.
    pub fn with_cancel(mut self, cancel: Option<Cancel>) -> Self {
        self.cancel = cancel;
        self
    }

    /// Runs to a status and returns the solution at the best iterate.
    pub fn run(mut self) -> SqpSolution {
        let stop = if !self.j.is_finite() || self.ws.grad.iter().any(|g| !g.is_finite()) {
            Stop::new(SqpStatus::NumericalError, "cost or gradient is not finite at the initial controls")
        } else {
            self.iterate()
        };
        self.into_solution(stop)
    }

    fn iterate(&mut self) -> Stop {
        for iter in 1..=self.settings.max_iterations {
            if self.cancel.as_ref().is_some_and(Cancel::is_set) {
                return Stop::new(SqpStatus::Cancelled, format!("cancelled after {} iterations", iter - 1));
            }
            if let Some(limit) = self.settings.time_limit {
                if self.t0.elapsed().as_secs_f64() > limit {
                    return Stop::new(SqpStatus::TimeLimit, format!("time limit of {limit} s reached after {} iterations", iter - 1));
                }
            }
            self.iterations = iter;
            if let Some(p) = self.cancel.as_ref().and_then(|c| c.progress.as_ref()) {
                p.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            // The damping the step's QP was solved with (the search then updates it for the next).
            let damping = self.ws.damping;
            let (kind, alpha) = match self.step_and_search(iter) {
                Ok(accepted) => accepted,
                Err(stop) => return stop,
            };
            let step = self.accept(alpha);
            self.correct_feasibility();
            let feas = self.measure();
            self.recent[iter % (TREND_WINDOW + 1)] = self.j;
            // The objective as the solution reports it: with the terminal stage
            // the iteration leaves out (computed on a copy, only for an observer).
            let reported = if self.observer.is_none() || self.cost.includes_terminal_stage() {
                self.j
            } else {
                self.j + self.cost.terminal_stage_cost(&mut self.ws.traj.clone())
            };
            if let Some(obs) = self.observer.as_deref_mut() {
                let qp_iterations = if kind.uses_clarabel() { self.ws.step.iterations } else { 0 };
                let (kkt, complementarity) = (self.kkt, self.comp);
                obs.observe(&IterationInfo {
                    iteration: iter,
                    cost: reported,
                    kkt,
                    feasibility: feas,
                    complementarity,
                    step,
                    alpha,
                    kind,
                    qp_iterations,
                    damping,
                });
            }
            if let Some(stop) = self.check_termination(iter, feas) {
                return stop;
            }
        }
        // check_termination stops at max_iterations; this only guards the loop's bounds.
        Stop::new(SqpStatus::MaxIterations, format!("{} iterations without meeting the tolerances", self.settings.max_iterations))
    }

    /// A step and its line search. A failed line search of an exact-curvature
    /// step is retried, in the same iteration, with the projected model.
    fn step_and_search(&mut self, iter: usize) -> Result<(StepKind, f64), Stop> {
        let mut psd_only = false;
        loop {
            let flags = StepFlags { psd_only, exact_qp_enabled: iter >= self.exact_qp_resume };
            let problem = self.cost.problem();
            let kind = self.ws.compute_step(problem, self.settings, flags, &mut self.counts, &mut self.timings).map_err(|f| match f {
                StepFailure::Infeasible => Stop::new(SqpStatus::Infeasible, infeasible_message(self.cost, iter)),
                StepFailure::Failed(why) => {
                    Stop::new(SqpStatus::NumericalError, format!("the QP solver failed at iteration {iter} ({why})"))
                }
            })?;
            self.have_duals = true;
            let lam_norm = inf_norm(&self.ws.step.terminal_multiplier);
            if self.mu < 1.5 * lam_norm + 1e-8 {
                self.mu = 2.0 * lam_norm + 1e-8;
            }
            match self.line_search() {
                Ok(alpha) => {
                    if matches!(kind, StepKind::ExactQp { .. }) {
                        // Paused after a short step only when the projected
                        // model's last step went further: where both are cut
                        // short (a penalty stage's curved valley) the exact
                        // curvature is still the better model.
                        if alpha < 0.25 && alpha < self.psd_alpha {
                            self.pause_exact_qp(iter);
                        } else if alpha >= 0.25 {
                            self.exact_qp_backoff = 1;
                        }
                    } else if !kind.uses_exact_curvature() {
                        self.psd_alpha = alpha;
                    }
                    self.update_damping(alpha);
                    return Ok((kind, alpha));
                }
                Err(_) if kind.uses_exact_curvature() && !psd_only => {
                    self.pause_exact_qp(iter);
                    psd_only = true;
                }
                Err(dmerit) => {
                    return Err(Stop::new(
                        SqpStatus::LineSearchFailed,
                        format!(
                            "no sufficient decrease of the merit function along the QP step at iteration {iter} \
                             (directional derivative {dmerit:.3e})"
                        ),
                    ))
                }
            }
        }
    }

    /// The Levenberg-Marquardt damping of the next QP from this step's
    /// length (nonlinear dynamics only, `SqpSettings::damping`): raised 4x
    /// (to at least its floor, at most 1e8 floors) when the line search cut
    /// the step, halved (to 0 below the floor) when it took it whole.
    fn update_damping(&mut self, alpha: f64) {
        let problem = self.cost.problem();
        if self.settings.damping == 0.0 || problem.dynamics().is_linear() {
            return;
        }
        let floor = self.settings.damping * 2.0 * problem.control_weight().diagonal().amax();
        let ws = &mut *self.ws;
        if alpha >= 1.0 {
            ws.damping *= 0.5;
            if ws.damping < floor {
                ws.damping = 0.0;
            }
        } else {
            // At most 1e8 floors (a step the terminal constraint drives is not shortened by it).
            ws.damping = (4.0 * ws.damping).max(floor).min(1e8 * floor);
        }
    }

    fn pause_exact_qp(&mut self, iter: usize) {
        self.exact_qp_backoff = (2 * self.exact_qp_backoff).min(1 << 20);
        self.exact_qp_resume = iter + self.exact_qp_backoff;
    }

    /// Backtracking on the l1 merit along u + alpha (v - u), then the
    /// projected search beyond an accepted full step ([`Self::extend_step`]:
    /// the step length returned is then its a in {2, 4, 8}, the trial
    /// P(u + a (v - u)) corrected); the accepted trial is left in
    /// `ws.u_trial` / `ws.trial`. Err: the merit's directional derivative,
    /// when no step length gave a sufficient decrease.
    fn line_search(&mut self) -> Result<f64, f64> {
        let te = Instant::now();
        let ws = &mut *self.ws;
        let goal = self.cost.problem();
        let v = &ws.step.controls;
        let (_, c1) = terminal_violation(&ws.traj, goal);
        let mut dir = 0.0;
        for ((g, vi), ui) in ws.grad.iter().zip(v).zip(&ws.u) {
            dir += g * (vi - ui);
        }
        let dmerit = dir - self.mu * c1;
        let m0 = self.j + self.mu * c1;
        // The QP's solution is optimal for its model only to its duality gap
        // s^T z, so (the model convex) its model value at u + alpha d is
        // within alpha s^T z of the optimal step's: near the solution with
        // bounds active, where the predicted decrease is below the gap, the
        // step may raise the merit by up to alpha times it.
        let qp_gap = ws.rows.duality_gap(&ws.step.bound_duals, v);
        let closed_loop = self.settings.closed_loop_search && ws.step.has_gains && !goal.dynamics().is_linear();
        if closed_loop {
            predicted_state_change(&ws.traj, &ws.u, v, &mut ws.dz);
        }
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..self.settings.line_search_max_steps {
            if closed_loop {
                closed_loop_trial(self.cost, &ws.traj, &ws.u, v, &ws.step.gains, &ws.dz, alpha, &mut ws.u_trial, &mut ws.trial);
            } else {
                for ((t, ui), vi) in ws.u_trial.iter_mut().zip(&ws.u).zip(v) {
                    *t = ui + alpha * (vi - ui);
                }
                self.cost.rollout(&ws.u_trial, &mut ws.trial);
            }
            let jt = self.cost.stage_costs(&mut ws.trial, false);
            let (_, ct) = terminal_violation(&ws.trial, goal);
            let mt = jt + self.mu * ct;
            let slack = (1e-13 * m0.abs().max(1.0)).max(alpha * qp_gap);
            let bound = m0 + self.settings.armijo * alpha * dmerit.min(0.0) + slack;
            if mt.is_finite() && mt <= bound {
                accepted = Some(alpha);
                if alpha == 1.0 && self.settings.projected_search {
                    // The full step fell by more than 1.5x what a model that
                    // is right along d predicts (-dir / 2 for the objective,
                    // the whole violation mu c1 for the l1 term): the model's
                    // curvature along d is too high (a projected, or blended,
                    // Hessian on a curved valley), and longer steps may fall
                    // further. Only along a descent direction of the objective.
                    let predicted = self.mu * c1 - 0.5 * dir;
                    let overshoot = dir < 0.0 && m0 - mt > 1.5 * predicted;
                    if let Some(a) = self.extend_step(mt, overshoot) {
                        accepted = Some(a);
                    }
                }
                break;
            }
            // A full step of a nonlinear model rejected: the second-order
            // correction (the full step moved back onto the linearised
            // terminal constraint by the minimum-norm change), as SQP methods
            // do against the Maratos effect of an l1 merit.
            if alpha == 1.0 && !goal.dynamics().is_linear() {
                let mut r = ws.trial.terminal().clone();
                goal.goal_residual(ws.trial.terminal().as_slice(), r.as_mut_slice());
                ws.u_soc.copy_from_slice(&ws.u_trial);
                if ws.terminal.correct(goal.control_set(), goal.goal_mask(), &mut ws.u_soc, &r) {
                    self.cost.rollout(&ws.u_soc, &mut ws.trial);
                    let js = self.cost.stage_costs(&mut ws.trial, false);
                    let (_, cs) = terminal_violation(&ws.trial, goal);
                    if (js + self.mu * cs).is_finite() && js + self.mu * cs <= bound {
                        std::mem::swap(&mut ws.u_trial, &mut ws.u_soc);
                        accepted = Some(alpha);
                        break;
                    }
                }
            }
            alpha *= 0.5;
        }
        self.timings.evaluation += te.elapsed().as_secs_f64();
        accepted.ok_or(dmerit)
    }

    /// The projected search beyond an accepted full step whose extension
    /// leaves the control set, or (`overshoot`) whose merit fell by more than
    /// 1.5x the model's prediction: the trials P(u + a d) for a = 2, 4, 8 (P the
    /// projection onto the bounds, d = v - u), each moved back onto the
    /// terminal constraint by the minimum-norm change of its free controls,
    /// while the merit keeps falling below the full step's `m1`. The QP's
    /// step is cut short where its solution meets a bound that the next
    /// iterate would slide along (a plan pressed against |u| <= u_max whose
    /// cost falls along the bound: on generated maps the full steps of 0.01
    /// crept for 100 iterations while P(u + 4 d) lowered the merit six times
    /// as much; a 2-particle belief in the house, its path sliding along a
    /// wall by full steps of 0.01, took 142 iterations without the overshoot
    /// test and 61 with it). A better trial replaces the full step in
    /// `ws.u_trial` / `ws.trial` and its a is returned.
    fn extend_step(&mut self, m1: f64, overshoot: bool) -> Option<f64> {
        let ws = &mut *self.ws;
        let problem = self.cost.problem();
        let set = problem.control_set();
        let v = &ws.step.controls;
        for ((t, ui), vi) in ws.u_ext.iter_mut().zip(&ws.u).zip(v) {
            *t = ui + 2.0 * (vi - ui);
        }
        if !overshoot && set.sequence_contains(&ws.u_ext, 0.0) {
            // Inside the bounds: the full step was the model's minimiser, not cut short.
            return None;
        }
        let mut best: Option<(f64, f64)> = None;
        let mut a = 2.0;
        while a <= 8.0 {
            for ((t, ui), vi) in ws.u_ext.iter_mut().zip(&ws.u).zip(v) {
                *t = ui + a * (vi - ui);
            }
            set.project_sequence(&mut ws.u_ext);
            self.cost.rollout(&ws.u_ext, &mut ws.ext);
            let mut r = ws.ext.terminal().clone();
            problem.goal_residual(ws.ext.terminal().as_slice(), r.as_mut_slice());
            if r.amax() > 0.1 * self.settings.tol_feasibility && ws.terminal.correct(set, problem.goal_mask(), &mut ws.u_ext, &r) {
                self.cost.rollout(&ws.u_ext, &mut ws.ext);
            }
            let je = self.cost.stage_costs(&mut ws.ext, false);
            let (_, ce) = terminal_violation(&ws.ext, problem);
            let me = je + self.mu * ce;
            if !(me.is_finite() && me < best.map_or(m1, |b| b.1)) {
                break;
            }
            best = Some((a, me));
            std::mem::swap(&mut ws.u_ext, &mut ws.u_trial);
            std::mem::swap(&mut ws.ext, &mut ws.trial);
            a *= 2.0;
        }
        best.map(|b| b.0)
    }

    /// Moves to the accepted trial; returns |u_new - u_old|_inf.
    fn accept(&mut self, _alpha: f64) -> f64 {
        let te = Instant::now();
        let ws = &mut *self.ws;
        let step = ws.u.iter().zip(&ws.u_trial).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        std::mem::swap(&mut ws.u, &mut ws.u_trial);
        std::mem::swap(&mut ws.traj, &mut ws.trial);
        self.j = self.cost.stage_costs(&mut ws.traj, true);
        self.timings.evaluation += te.elapsed().as_secs_f64();
        step
    }

    /// The QP meets x_K = goal only to its own tolerance: corrects the
    /// residual by the minimum-norm change of the controls off their bounds.
    /// Leaves the gradient and the terminal Jacobian at the (new) iterate.
    fn correct_feasibility(&mut self) {
        let te = Instant::now();
        let ws = &mut *self.ws;
        let problem = self.cost.problem();
        let (feas0, c0) = terminal_violation(&ws.traj, problem);
        let mut terminal_current = false;
        if feas0 > 0.1 * self.settings.tol_feasibility {
            ws.terminal.compute(&ws.traj);
            terminal_current = true;
            let mut r = ws.traj.terminal().clone();
            problem.goal_residual(ws.traj.terminal().as_slice(), r.as_mut_slice());
            ws.u_trial.copy_from_slice(&ws.u);
            if ws.terminal.correct(problem.control_set(), problem.goal_mask(), &mut ws.u_trial, &r) {
                self.cost.rollout(&ws.u_trial, &mut ws.trial);
                let jt = self.cost.stage_costs(&mut ws.trial, true);
                let (feas1, c1) = terminal_violation(&ws.trial, problem);
                // Kept only when it lowers the merit too: a large residual (a
                // closed-loop trial, or a step the merit took for its cost)
                // corrected through nonlinear dynamics can throw the cost far up
                // (a plan pushed into a wall: 37 -> 1.6e5 for a residual of 3).
                let m0 = self.j + self.mu * c0;
                let merit_ok = jt + self.mu * c1 <= m0 + 1e-13 * m0.abs().max(1.0);
                if feas1 < feas0 && jt.is_finite() && merit_ok {
                    std::mem::swap(&mut ws.u, &mut ws.u_trial);
                    std::mem::swap(&mut ws.traj, &mut ws.trial);
                    self.j = jt;
                    terminal_current = false;
                }
            }
        }
        self.cost.gradient(&mut ws.traj, &mut ws.grad);
        self.cost.add_dynamics_curvature(&mut ws.traj, &ws.step.terminal_multiplier);
        if !terminal_current {
            ws.terminal.compute(&ws.traj);
        }
        self.timings.evaluation += te.elapsed().as_secs_f64();
    }

    /// KKT stationarity and complementarity at the iterate with the step's
    /// multipliers; returns the feasibility |x_K - goal|_inf.
    fn measure(&mut self) -> f64 {
        let ta = Instant::now();
        let ws = &mut *self.ws;
        // r = grad + C^T lambda + A_c^T z, and the largest of the three terms:
        // r is a cancellation among them, so it is judged relative to them
        // (a QP solved to a relative tolerance leaves r ~ tol x that scale).
        let mut terms = vec![0.0; ws.grad.len()];
        ws.terminal.add_multiplier_term(&ws.step.terminal_multiplier, &mut terms);
        let lambda_term = inf_norm(&terms);
        terms.iter_mut().for_each(|v| *v = 0.0);
        self.comp = ws.rows.dual_terms(&ws.step.bound_duals, &ws.u, &mut terms);
        let dual_term = inf_norm(&terms);
        let mut r = ws.grad.clone();
        ws.terminal.add_multiplier_term(&ws.step.terminal_multiplier, &mut r);
        r.iter_mut().zip(&terms).for_each(|(ri, t)| *ri += t);
        self.kkt = inf_norm(&r);
        self.scale = inf_norm(&ws.grad).max(lambda_term).max(dual_term).max(1.0);
        self.timings.assembly += ta.elapsed().as_secs_f64();
        terminal_violation(&ws.traj, self.cost.problem()).0
    }

    /// The status the solve ends with at this iterate, if it ends.
    fn check_termination(&self, iter: usize, feas: f64) -> Option<Stop> {
        let ws = &*self.ws;
        let finite = self.j.is_finite() && ws.traj.terminal().iter().all(|v| v.is_finite()) && ws.grad.iter().all(|g| g.is_finite());
        if !finite {
            return Some(Stop::new(
                SqpStatus::NumericalError,
                format!("the cost, its gradient or the MAP trajectory became non-finite at iteration {iter}"),
            ));
        }
        let s = self.settings;
        let scale = self.scale;
        let tests = [
            ("stationarity", self.kkt, s.tol_stationarity * scale),
            ("feasibility", feas, s.tol_feasibility),
            // Relative to the same scale, as stationarity is: the
            // multipliers, and with them s^T z, grow with the cost (a QP
            // solved to a relative gap leaves s^T z ~ tol |J|).
            ("complementarity", self.comp, s.tol_complementarity * scale),
        ];
        if tests.iter().all(|(_, v, tol)| v <= tol) {
            return Some(Stop::new(SqpStatus::Solved, ""));
        }
        if iter == s.max_iterations {
            let failed: Vec<String> =
                tests.iter().filter(|(_, v, tol)| !(v <= tol)).map(|(name, v, tol)| format!("{name} {v:.2e} > {tol:.2e}")).collect();
            return Some(Stop::new(
                SqpStatus::MaxIterations,
                format!("{} iterations without meeting the tolerances: {}{}", s.max_iterations, failed.join(", "), self.trend(iter)),
            ));
        }
        None
    }

    /// How the objective moved over the [`TREND_WINDOW`] iterations up to
    /// `iter`, as a clause of the `max_iterations` message: still falling
    /// (more iterations may meet the tolerances), settled, or rising; empty
    /// before the window is full.
    fn trend(&self, iter: usize) -> String {
        if iter <= TREND_WINDOW {
            return String::new();
        }
        let n = TREND_WINDOW + 1;
        let (first, last) = (self.recent[(iter - TREND_WINDOW) % n], self.recent[iter % n]);
        if !(first.is_finite() && last.is_finite()) {
            return String::new();
        }
        let fall = (first - last) / first.abs().max(1.0);
        if fall > SETTLED {
            format!(
                "; the objective was still falling ({fall:.1e} relative over the last {TREND_WINDOW} iterations): a higher max_iterations may meet them"
            )
        } else if fall >= -SETTLED {
            format!("; the objective had settled (within {SETTLED:.0e} relative over the last {TREND_WINDOW} iterations)")
        } else {
            format!("; the objective rose ({:.1e} relative over the last {TREND_WINDOW} iterations)", -fall)
        }
    }

    fn into_solution(self, stop: Stop) -> SqpSolution {
        let ws = self.ws;
        let problem = self.cost.problem();
        let (feas, _) = terminal_violation(&ws.traj, problem);
        let bound_violation = problem.control_set().sequence_violation(&ws.u);
        // The objective reported includes the terminal stage the iteration left out.
        let cost_value = if self.cost.includes_terminal_stage() { self.j } else { self.j + self.cost.terminal_stage_cost(&mut ws.traj) };
        let mut timings = self.timings;
        timings.total = self.t0.elapsed().as_secs_f64();
        let nan_unless = |v: f64| if self.have_duals { v } else { f64::NAN };
        SqpSolution {
            status: stop.status,
            message: stop.message,
            controls: ws.u.clone(),
            states: ws.traj.states_flat(),
            horizon: ws.horizon,
            state_dim: ws.nx,
            control_dim: ws.nu,
            cost: cost_value,
            iterations: self.iterations,
            qp_iterations: self.counts.qp_iterations,
            clarabel_solves: self.counts.clarabel_solves,
            bound_free_solves: self.counts.bound_free_solves,
            ipm_solves: self.counts.ipm_solves,
            exact_curvature_steps: self.counts.exact_curvature_steps,
            kkt_residual: nan_unless(self.kkt),
            constraint_violation: feas.max(bound_violation),
            complementarity: nan_unless(self.comp),
            terminal_multiplier: if self.have_duals { ws.step.terminal_multiplier.clone() } else { vec![f64::NAN; ws.nx] },
            qp_form: self.settings.qp_form,
            timings,
        }
    }
}

/// The QP step's state change through the linearised dynamics of `traj`:
/// dz_0 = 0, dz_{t+1} = A_t dz_t + B_t (v_t - u_t) (flat, n_x per node).
fn predicted_state_change(traj: &Trajectory, u: &[f64], v: &[f64], dz: &mut [f64]) {
    let (nx, nu) = (traj.states[0].len(), traj.nu);
    dz[..nx].iter_mut().for_each(|d| *d = 0.0);
    for t in 0..traj.horizon() {
        let (head, tail) = dz.split_at_mut((t + 1) * nx);
        let (prev, next) = (&head[t * nx..], &mut tail[..nx]);
        let (a, b) = (&traj.a[t], &traj.b[t]);
        for (i, n) in next.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (j, p) in prev.iter().enumerate() {
                acc += a[(i, j)] * p;
            }
            for j in 0..nu {
                acc += b[(i, j)] * (v[t * nu + j] - u[t * nu + j]);
            }
            *n = acc;
        }
    }
}

/// The closed-loop trial of step length `alpha`: u_t + alpha (v_t - u_t) +
/// K_t (x_t(alpha) - x_t - alpha dz_t), projected onto the control set, with
/// x_t(alpha) the state the trial itself reached (into `u_trial` and `trial`).
/// Its derivative in alpha at 0 is the open-loop one (x_t(alpha) - x_t =
/// alpha dz_t + O(alpha^2)), so the merit's directional derivative still
/// holds; for linear dynamics and a step inside the set it is the open-loop
/// trial.
#[allow(clippy::too_many_arguments)]
fn closed_loop_trial(
    cost: &BeliefCost<'_>,
    traj: &Trajectory,
    u: &[f64],
    v: &[f64],
    gains: &[f64],
    dz: &[f64],
    alpha: f64,
    u_trial: &mut [f64],
    trial: &mut Trajectory,
) {
    let (nx, nu) = (traj.states[0].len(), traj.nu);
    let set = cost.problem().control_set();
    cost.rollout_with(trial, |t, x, out| {
        let k = &gains[t * nu * nx..(t + 1) * nu * nx];
        let (base, pred) = (&traj.states[t], &dz[t * nx..(t + 1) * nx]);
        // The drift off the prediction, an angle's unwrapped too: the
        // rollouts keep the heading continuous (wrapping the drift of the
        // built-in unicycle turned two of 360 generated plans from solved
        // to max_iterations: a trial more than pi off is outside the
        // linearisation either way).
        for (i, o) in out.iter_mut().enumerate() {
            let mut c = u[t * nu + i] + alpha * (v[t * nu + i] - u[t * nu + i]);
            for j in 0..nx {
                c += k[i + j * nu] * (x[j] - base[j] - alpha * pred[j]);
            }
            *o = c;
        }
        set.project(out);
        u_trial[t * nu..(t + 1) * nu].copy_from_slice(out);
    });
}

/// Why a QP of iteration `iter` has no feasible point.
fn infeasible_message(cost: &BeliefCost<'_>, iter: usize) -> String {
    let problem = cost.problem();
    if problem.dynamics().is_linear() {
        format!(
            "the goal cannot be reached in {} steps under the control bounds (|u| <= {}{}): \
             the QP of iteration {iter} has no feasible point; raise the horizon or the bound",
            cost.horizon(),
            problem.u_max().map_or("inf".to_string(), |v| v.to_string()),
            if problem.control_lower().is_some() { " and the box" } else { "" }
        )
    } else {
        format!("the linearised terminal constraint of iteration {iter} cannot be met under the control bounds")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::BeliefMoments;
    use crate::models::{LightDarkSensor, UnicycleDynamics};
    use crate::problem::PlanningProblem;
    use nalgebra::{DMatrix, DVector};
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};
    use std::sync::Arc;

    fn unicycle() -> PlanningProblem {
        PlanningProblem::new(
            Arc::new(UnicycleDynamics::new(0.5, DMatrix::identity(3, 3) * 1e-4).unwrap()),
            Arc::new(LightDarkSensor::new(3, 0, 2.0, 0.0).unwrap()),
            DVector::from_vec(vec![3.0, 2.0, 0.0]),
            DMatrix::identity(2, 2) * 0.1,
        )
        .unwrap()
        .with_goal_indices(&[0, 1])
        .unwrap()
        .with_control_box(DVector::from_vec(vec![-1.0, -1.0]), DVector::from_vec(vec![1.0, 1.0]))
        .unwrap()
    }

    fn moments(nx: usize) -> BeliefMoments {
        BeliefMoments::new(DVector::from_fn(nx, |i, _| 0.1 * i as f64), DMatrix::identity(nx, nx) * 0.05).unwrap()
    }

    /// A trajectory at `u` with its Jacobians, and a second control sequence `v` inside the box.
    fn setup(problem: &PlanningProblem, k: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Trajectory) {
        let (nx, nu) = (problem.state_dim(), problem.control_dim());
        let mut rng = SmallRng::seed_from_u64(seed);
        let u: Vec<f64> = (0..k * nu).map(|_| rng.random_range(-0.8..0.8)).collect();
        let v: Vec<f64> = (0..k * nu).map(|_| rng.random_range(-0.8..0.8)).collect();
        let cost = BeliefCost::new(problem, &moments(nx), k, &u).unwrap();
        let mut traj = Trajectory::new(nx, nu, k);
        cost.rollout(&u, &mut traj);
        cost.stage_costs(&mut traj, true);
        (u, v, traj)
    }

    #[test]
    fn the_predicted_state_change_is_the_linear_models_rollout() {
        let problem = PlanningProblem::light_dark().unwrap();
        let k = 12;
        let (u, v, traj) = setup(&problem, k, 1);
        let cost = BeliefCost::new(&problem, &moments(2), k, &u).unwrap();
        let mut dz = vec![0.0; (k + 1) * 2];
        predicted_state_change(&traj, &u, &v, &mut dz);
        let mut at_v = Trajectory::new(2, 2, k);
        cost.rollout(&v, &mut at_v);
        for t in 0..=k {
            for i in 0..2 {
                let want = at_v.states[t][i] - traj.states[t][i];
                assert!((dz[t * 2 + i] - want).abs() < 1e-12, "t {t} i {i}: {} vs {want}", dz[t * 2 + i]);
            }
        }
    }

    /// Random gains (uniform in +-`scale`) and the predicted change of the step u -> v.
    fn gains_and_prediction(traj: &Trajectory, u: &[f64], v: &[f64], scale: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let (k, nx, nu) = (traj.horizon(), traj.states[0].len(), traj.nu);
        let mut rng = SmallRng::seed_from_u64(seed);
        let gains: Vec<f64> = (0..k * nu * nx).map(|_| rng.random_range(-scale..scale)).collect();
        let mut dz = vec![0.0; (k + 1) * nx];
        predicted_state_change(traj, u, v, &mut dz);
        (gains, dz)
    }

    #[test]
    fn a_closed_loop_trial_of_a_linear_model_is_the_open_loop_one() {
        // Linear dynamics follow their prediction exactly, so any gains leave the trial u + a (v - u).
        let problem = PlanningProblem::light_dark().unwrap();
        let k = 10;
        let (u, v, traj) = setup(&problem, k, 2);
        let cost = BeliefCost::new(&problem, &moments(2), k, &u).unwrap();
        let (gains, dz) = gains_and_prediction(&traj, &u, &v, 5.0, 3);
        let (mut u_trial, mut trial) = (vec![0.0; k * 2], Trajectory::new(2, 2, k));
        for alpha in [1.0, 0.5, 0.125] {
            closed_loop_trial(&cost, &traj, &u, &v, &gains, &dz, alpha, &mut u_trial, &mut trial);
            for (i, ((ut, ui), vi)) in u_trial.iter().zip(&u).zip(&v).enumerate() {
                assert!((ut - (ui + alpha * (vi - ui))).abs() < 1e-11, "alpha {alpha}, control {i}");
            }
        }
    }

    #[test]
    fn a_closed_loop_trial_leaves_the_step_to_first_order_and_rolls_out_its_own_controls() {
        let problem = unicycle();
        let k = 40;
        let (u, v, traj) = setup(&problem, k, 4);
        let cost = BeliefCost::new(&problem, &moments(3), k, &u).unwrap();
        let (gains, dz) = gains_and_prediction(&traj, &u, &v, 1.0, 5);
        let (mut u_trial, mut trial) = (vec![0.0; k * 2], Trajectory::new(3, 2, k));
        // |u(a) - u - a d| = O(a^2): a tenth of the step length, a hundredth of the deviation.
        let deviation = |alpha: f64, u_trial: &mut Vec<f64>, trial: &mut Trajectory| {
            closed_loop_trial(&cost, &traj, &u, &v, &gains, &dz, alpha, u_trial, trial);
            u_trial.iter().zip(&u).zip(&v).fold(0.0f64, |m, ((t, a), b)| m.max((t - (a + alpha * (b - a))).abs()))
        };
        let (d1, d2) = (deviation(1e-2, &mut u_trial, &mut trial), deviation(1e-3, &mut u_trial, &mut trial));
        assert!(d1 > 0.0 && d2 < 0.02 * d1, "{d1:e} {d2:e}");
        // Zero gains: the open-loop trial.
        let zero = vec![0.0; k * 6];
        closed_loop_trial(&cost, &traj, &u, &v, &zero, &dz, 1.0, &mut u_trial, &mut trial);
        assert!(u_trial.iter().zip(&v).all(|(a, b)| (a - b).abs() < 1e-15));
        // The trial's controls are inside the box and its states its own rollout.
        closed_loop_trial(&cost, &traj, &u, &v, &gains, &dz, 1.0, &mut u_trial, &mut trial);
        assert!(u_trial.iter().all(|c| c.abs() <= 1.0));
        let mut check = Trajectory::new(3, 2, k);
        cost.rollout(&u_trial, &mut check);
        for t in 0..=k {
            assert!((&check.states[t] - &trial.states[t]).amax() < 1e-14);
        }
    }
}
