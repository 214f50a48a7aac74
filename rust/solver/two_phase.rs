//! The paper's two-phase solve for problems with obstacle penalties: the
//! convex problem (beta = 0) from an arbitrary start, then the obstacle
//! problem (beta = 1) from its solution.
//!
//! A convex plan that runs deep through an obstacle starts phase 2 where the
//! penalty is astronomically larger than the belief cost (its peak M = P_b
//! e^kappa is 1e8 for the two-walls covering), and the first QPs are too
//! badly scaled for an interior-point method. With `penalty_continuation`
//! phase 2 then raises beta geometrically, from the value that makes the
//! start's penalty `continuation_ratio` times its belief cost up to beta,
//! each solve warm-started from the last: every stage starts where the
//! penalty and the cost are of comparable size.
//!
//! A global start. A convex plan is one start among several: on a problem
//! with an obstacle map ([`crate::problem::PlanningProblem::with_obstacle_map`])
//! phase 2 also starts from up to `global_routes` distinct collision-free
//! routes around the inflated obstacles (a visibility graph,
//! [`crate::geometry::global_routes`]; inflated by the map's margin plus the
//! berth's clearance, `berth_clearance`, or by the margin alone where that
//! leaves no route), each resampled to K steps and followed
//! by the controls u_t = B^+ (p_{t+1} - p_t) (linear dynamics whose position
//! rows of A are the identity's). Each start runs its own phase 2; the plan
//! kept is the cheapest one that is solved, whose MAP path is clear of the
//! true obstacles, segment by segment, and whose weighted penalty is within
//! the berth (at most the boundary value P_b: [`StartCandidate::within_berth`]);
//! else the cheapest solved and clear one, else the cheapest clear one, else
//! the cheapest solved one, else the cheapest. By default (`all_routes`
//! false) the starts run in turn until one ends solved, clear and within the
//! berth: the convex
//! start first when the convex plan's path is clear of the obstacles, then
//! the routes, shortest first; when the convex path crosses an obstacle, the
//! routes first and the convex start last.
//!
//! With `parallel_starts` (the default) the starts run on as many threads as
//! rayon's pool has, each thread on its own solver (this one and its helpers,
//! kept between plans) taking the next start in order when it is free. The
//! first start runs alone (most plans need no other); when the routes are
//! known from the beginning, the second begins beside it once the first has
//! run `speculative_start_after` SQP iterations. Once a start is good, the
//! starts after it are cancelled (or never begun) and dropped. The plan, the
//! candidates and the counts are the sequential run's whatever the thread
//! count (a solve's result depends on its input only, not on its workspace's
//! history); only the wall time differs.

use std::time::Instant;

use nalgebra::{DMatrix, DVector};

use super::iteration::Cancel;
use super::solution::{SqpSolution, SqpStatus};
use super::sqp::check_initial_controls;
use super::sqp::SqpSolver;
use crate::belief::ParticleBelief;
use crate::cost::{BeliefCost, BeliefMoments};
use crate::error::{check_len, Result};
use crate::geometry::{global_routes, resample, route_controls, ObstacleMap};

/// What the starts of one window share: the index of the first good one
/// (the later ones stop), the first start's SQP iterations and whether it
/// has ended (a gated start waits on them).
struct StartSignals {
    first_good: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    progress: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    first_done: std::sync::atomic::AtomicBool,
}

/// Where a phase-2 solve started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StartKind {
    /// The caller's controls (a warm start, an initial path).
    Given,
    /// Phase 1's convex plan (the paper).
    Convex,
    /// The `index`-th global route (shortest first), of this length, kept
    /// this far from the true obstacles (the map's margin plus the berth's
    /// clearance, or the margin alone where the berth's leaves no route).
    Route { index: usize, length: f64, clearance: f64 },
}

impl StartKind {
    pub fn name(&self) -> &'static str {
        match self {
            StartKind::Given => "given",
            StartKind::Convex => "convex",
            StartKind::Route { .. } => "route",
        }
    }
}

/// How the phase 2 of one start ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartCandidate {
    pub start: StartKind,
    pub status: SqpStatus,
    pub cost: f64,
    /// SQP iterations over its continuation.
    pub iterations: usize,
    /// Its MAP path against the obstacle map (`None` without one).
    pub collision_free: Option<bool>,
    /// Its weighted penalty beta sum_t pen_t (with the berth, the penalty's
    /// expectation under the predicted spread), segment samples included.
    pub penalty: f64,
    /// Whether the berth holds: `penalty` is at most the penalties' boundary
    /// value P_b, less than a single MAP state on a covering ellipsoid's
    /// boundary would cost. A plan above it passes where the berth calls the
    /// way unsafe (a gap narrower than the belief's spread), even when its
    /// MAP path is clear of the obstacles.
    pub within_berth: bool,
}

impl StartCandidate {
    /// Lower is better: solved and clear within the berth, solved and clear,
    /// clear, solved, neither; then the cost.
    fn rank(&self) -> (u8, f64) {
        let solved = self.status == SqpStatus::Solved;
        let clear = self.collision_free != Some(false);
        let class = match (solved, clear) {
            (true, true) if self.within_berth => 0,
            (true, true) => 1,
            (false, true) => 2,
            (true, false) => 3,
            (false, false) => 4,
        };
        (class, if self.cost.is_finite() { self.cost } else { f64::INFINITY })
    }
}

/// The outcome of [`SqpSolver::solve_two_phase`].
#[derive(Debug, Clone)]
pub struct TwoPhaseSolution {
    /// Phase 1 (beta = 0); `None` when phase 2 started from given controls.
    pub convex: Option<SqpSolution>,
    /// Phase 2's last solve, at the problem's beta: the plan (a start that
    /// ended `Stalled` stopped at a smaller beta; its cost is still the
    /// objective at the problem's).
    pub solution: SqpSolution,
    /// The betas phase 2 solved for, in order (the last is the problem's,
    /// unless the plan's start ended `Stalled`).
    pub penalty_weights: Vec<f64>,
    /// SQP iterations of each of phase 2's solves.
    pub stage_iterations: Vec<usize>,
    /// SQP iterations over both phases.
    pub total_iterations: usize,
    /// QP interior-point iterations, Clarabel and bound-free solves and
    /// exact-curvature steps over both phases.
    pub total_qp_iterations: u32,
    pub total_clarabel_solves: usize,
    pub total_bound_free_solves: usize,
    pub total_ipm_solves: usize,
    pub total_exact_curvature_steps: usize,
    /// Seconds over both phases (and the global routes).
    pub total_time: f64,
    /// Every start's phase 2, in the order run (module docs).
    pub candidates: Vec<StartCandidate>,
    /// The index in `candidates` of the plan kept.
    pub chosen: usize,
    /// The plan's MAP path against the obstacle map, segment by segment (`None` without one).
    pub collision_free: Option<bool>,
    /// Seconds spent finding the global routes.
    pub route_time: f64,
}

/// One start's phase 2: its last solve, betas and per-stage iterations, and
/// the plan's weighted penalty.
struct Phase2 {
    solution: SqpSolution,
    betas: Vec<f64>,
    stage_iterations: Vec<usize>,
    penalty: f64,
}

/// SQP counts summed over solves.
#[derive(Default)]
struct Counts {
    iterations: usize,
    qp_iterations: u32,
    clarabel_solves: usize,
    bound_free_solves: usize,
    ipm_solves: usize,
    exact_curvature_steps: usize,
}

impl Counts {
    fn merge(&mut self, o: &Counts) {
        self.iterations += o.iterations;
        self.qp_iterations += o.qp_iterations;
        self.clarabel_solves += o.clarabel_solves;
        self.bound_free_solves += o.bound_free_solves;
        self.ipm_solves += o.ipm_solves;
        self.exact_curvature_steps += o.exact_curvature_steps;
    }

    fn add(&mut self, s: &SqpSolution) {
        self.iterations += s.iterations;
        self.qp_iterations += s.qp_iterations;
        self.clarabel_solves += s.clarabel_solves;
        self.bound_free_solves += s.bound_free_solves;
        self.ipm_solves += s.ipm_solves;
        self.exact_curvature_steps += s.exact_curvature_steps;
    }
}

impl SqpSolver {
    /// [`Self::solve_two_phase`] from a particle belief's MAP and scatter.
    pub fn plan_two_phase(
        &mut self,
        belief: &ParticleBelief,
        horizon: usize,
        initial_controls: Option<&[f64]>,
    ) -> Result<TwoPhaseSolution> {
        check_len("belief dimension", self.problem().state_dim(), belief.dim())?;
        let moments = BeliefMoments::from_belief_on(belief, self.map_estimator(), self.problem().angles())?;
        self.solve_two_phase(&moments, horizon, initial_controls)
    }

    /// The two-phase solve. Phase 1 (the convex problem) runs only when
    /// `initial_controls` is `None`, and with an obstacle map the global
    /// routes join it as starts (module docs); given controls (a warm start,
    /// an initial path) go to phase 2 directly. A problem without penalties,
    /// or with beta = 0, is one ordinary solve.
    ///
    /// Errors only for bad input; the outcome of the solves is in their statuses.
    pub fn solve_two_phase(
        &mut self,
        moments: &BeliefMoments,
        horizon: usize,
        initial_controls: Option<&[f64]>,
    ) -> Result<TwoPhaseSolution> {
        let t0 = Instant::now();
        let target = self.problem().penalty_weight();
        let nu = self.problem().control_dim();
        let mut counts = Counts::default();
        if self.problem().penalties().is_empty() || target == 0.0 {
            let solution = self.solve(moments, horizon, initial_controls)?;
            counts.add(&solution);
            let iterations = solution.iterations;
            let run = Phase2 { solution, betas: vec![target], stage_iterations: vec![iterations], penalty: 0.0 };
            let start = if initial_controls.is_some() { StartKind::Given } else { StartKind::Convex };
            return Ok(self.finish(None, vec![(start, run)], counts, 0.0, t0));
        }
        let mut convex = None;
        let mut runs = Vec::new();
        let mut route_time = 0.0;
        if let Some(u) = initial_controls {
            check_initial_controls(u, horizon, nu)?;
            let run = self.phase2(moments, horizon, u.to_vec(), target, &mut counts)?;
            runs.push((StartKind::Given, run));
            return Ok(self.finish(convex, runs, counts, route_time, t0));
        }
        let c = self.solve_weighted(moments, horizon, None, 0.0)?;
        counts.add(&c);
        let u = if c.controls.iter().all(|v| v.is_finite()) { c.controls.clone() } else { vec![0.0; horizon * nu] };
        let all = self.settings().all_routes;
        // A convex plan that crosses an obstacle is a poor start (the penalty
        // pushes its states out through the nearest side, often the wrong
        // one, and the continuation is long): the routes go first then, and
        // the convex start only when none of them ends solved and clear.
        let nx = self.problem().state_dim();
        let convex_first = all || self.problem().obstacle_map().is_none_or(|m| m.path_is_clear(&c.states, nx));
        convex = Some(c);
        let threads = if self.settings().parallel_starts { rayon::current_num_threads().max(1) } else { 1 };
        // The starts in the order they are taken: the convex start first when
        // its path is clear, the routes (found when the next start is needed:
        // never when the convex start is good), and the convex start last
        // when its path crosses an obstacle.
        let mut starts: Vec<(StartKind, Vec<f64>)> = Vec::new();
        if convex_first {
            starts.push((StartKind::Convex, u.clone()));
        }
        let mut routes_found = false;
        let mut next = 0;
        loop {
            if next == starts.len() && !routes_found {
                let tr = Instant::now();
                starts.extend(self.route_starts(moments, horizon, &u));
                route_time = tr.elapsed().as_secs_f64();
                routes_found = true;
                if !convex_first {
                    starts.push((StartKind::Convex, u.clone()));
                }
            }
            if next == starts.len() {
                break;
            }
            // The first start alone (most plans need no other); then the rest,
            // each taken by the next free thread, in order. When the routes are
            // known from the beginning, the second start begins beside the
            // first once the first has run long (`speculative_start_after`).
            let speculate = next == 0 && threads >= 2 && !all && starts.len() >= 2;
            let end = if next == 0 && !speculate { 1 } else { starts.len() };
            let gate = speculate.then(|| self.settings().speculative_start_after);
            let (window, good) = self.run_window(moments, horizon, &starts[next..end], target, all, threads, gate)?;
            for (j, (run, c)) in window.into_iter().enumerate() {
                counts.merge(&c);
                runs.push((starts[next + j].0, run));
                if good == Some(j) {
                    break;
                }
            }
            if good.is_some() {
                break;
            }
            next = end;
        }
        Ok(self.finish(convex, runs, counts, route_time, t0))
    }

    /// Solved, clear of the obstacle map when there is one, and within the
    /// berth ([`StartCandidate::within_berth`]).
    fn is_good(&self, run: &Phase2) -> bool {
        let s = &run.solution;
        s.status == SqpStatus::Solved
            && self.problem().obstacle_map().is_none_or(|m| m.path_is_clear(&s.states, self.problem().state_dim()))
            && run.penalty <= self.boundary_value()
    }

    /// Phase 2 from each of `starts`, on up to `threads` threads (each on its
    /// own solver: this one and its helpers), each thread taking the next
    /// start in order when it is free. Returns the runs up to the first good
    /// one ([`Self::is_good`]; every run with `all`) with their counts, and
    /// that one's index. A start after the first good one is cancelled (or
    /// never begun) and dropped, so the result is the sequential one. With
    /// `gate` = Some(n), the second start waits until the first has run n SQP
    /// iterations or ended.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn run_window(
        &mut self,
        moments: &BeliefMoments,
        horizon: usize,
        starts: &[(StartKind, Vec<f64>)],
        target: f64,
        all: bool,
        threads: usize,
        gate: Option<usize>,
    ) -> Result<(Vec<(Phase2, Counts)>, Option<usize>)> {
        use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
        use std::sync::Mutex;
        let workers = threads.clamp(1, starts.len().max(1));
        let mut helpers = std::mem::take(&mut self.helpers);
        while helpers.len() + 1 < workers {
            let mut settings = self.settings().clone();
            settings.verbose = false;
            helpers.push(SqpSolver::new(self.problem().clone(), settings)?);
        }
        let shared = StartSignals {
            first_good: std::sync::Arc::new(AtomicUsize::new(usize::MAX)),
            progress: std::sync::Arc::new(AtomicUsize::new(0)),
            first_done: AtomicBool::new(false),
        };
        // The first start is this solver's (its observer sees it), the rest
        // are taken in order by whichever thread is free.
        let taken = AtomicUsize::new(1);
        let slots: Vec<Mutex<Option<Result<(Phase2, Counts)>>>> = starts.iter().map(|_| Mutex::new(None)).collect();
        let run_one = |solver: &mut SqpSolver, j: usize| {
            if let Some(n) = gate {
                // With the gate, the second start waits (asleep, on its own
                // thread) until the first has run n iterations or ended, and
                // the later ones until the first has ended.
                let n = if j == 1 { n } else { usize::MAX };
                while j > 0 && !shared.first_done.load(Ordering::Acquire) && shared.progress.load(Ordering::Relaxed) < n {
                    std::thread::sleep(std::time::Duration::from_micros(200));
                }
            }
            let run = solver.run_start(j, &starts[j].1, moments, horizon, target, all, &shared);
            *slots[j].lock().unwrap_or_else(|e| e.into_inner()) = run;
        };
        // One worker's loop: the next start not yet taken, until none is left
        // or an earlier one ended good.
        let work = |solver: &mut SqpSolver| loop {
            let j = taken.fetch_add(1, Ordering::Relaxed);
            if j >= starts.len() || shared.first_good.load(Ordering::Relaxed) < j {
                break;
            }
            run_one(solver, j);
        };
        if workers == 1 {
            run_one(self, 0);
            work(self);
        } else {
            std::thread::scope(|scope| {
                let handles: Vec<_> = helpers[..workers - 1].iter_mut().map(|h| scope.spawn(|| work(h))).collect();
                run_one(self, 0);
                work(self);
                for h in handles {
                    h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
                }
            });
        }
        self.helpers = helpers;
        let good = shared.first_good.load(Ordering::Relaxed);
        let keep = if good == usize::MAX { starts.len() } else { good + 1 };
        let mut out = Vec::with_capacity(keep);
        for slot in slots.into_iter().take(keep) {
            let run = slot.into_inner().unwrap_or_else(|e| e.into_inner());
            out.push(run.expect("a start up to the first good one has run")?);
        }
        Ok((out, (good != usize::MAX).then_some(good)))
    }

    /// One start of a window, as the `index`th: `None` when an earlier start
    /// ended good before this one began; marks `first_good` when it is good
    /// (or an error, which ends the plan) and `first_done` for the first.
    #[allow(clippy::too_many_arguments)]
    fn run_start(
        &mut self,
        index: usize,
        start: &[f64],
        moments: &BeliefMoments,
        horizon: usize,
        target: f64,
        all: bool,
        shared: &StartSignals,
    ) -> Option<Result<(Phase2, Counts)>> {
        use std::sync::atomic::Ordering;
        /// Marks the first start ended however it ends (a panic included), so
        /// that no gated start waits for it forever.
        struct DoneOnDrop<'s>(Option<&'s std::sync::atomic::AtomicBool>);
        impl Drop for DoneOnDrop<'_> {
            fn drop(&mut self) {
                if let Some(done) = self.0 {
                    done.store(true, Ordering::Release);
                }
            }
        }
        let _done = DoneOnDrop((index == 0).then_some(&shared.first_done));
        if shared.first_good.load(Ordering::Relaxed) < index {
            return None;
        }
        self.cancel = (!all).then(|| Cancel {
            first_good: shared.first_good.clone(),
            index,
            progress: (index == 0).then(|| shared.progress.clone()),
        });
        let mut c = Counts::default();
        let run = self.phase2(moments, horizon, start.to_vec(), target, &mut c);
        self.cancel = None;
        let good = match &run {
            Ok(r) => !all && r.solution.status != SqpStatus::Cancelled && self.is_good(r),
            Err(_) => true,
        };
        if good {
            shared.first_good.fetch_min(index, Ordering::Relaxed);
        }
        Some(run.map(|r| (r, c)))
    }

    /// The smallest boundary value P_b of the problem's penalties.
    fn boundary_value(&self) -> f64 {
        self.problem().penalties().iter().map(|p| p.segment_threshold()).fold(f64::INFINITY, f64::min)
    }

    /// Phase 2 from `start`: the continuation's betas, each solve warm-started
    /// from the last (see [`Self::next_beta`] for how the next is chosen).
    fn phase2(&mut self, moments: &BeliefMoments, horizon: usize, mut start: Vec<f64>, target: f64, counts: &mut Counts) -> Result<Phase2> {
        // The start the solves will use (projected onto the bounds), so the
        // continuation's first beta is judged on it.
        self.problem().control_set().project_sequence(&mut start);
        let parts = cost_parts(self, moments, horizon, &start)?;
        let mut b = self.next_beta(parts, 0.0, target);
        let mut u = start;
        let (mut betas, mut stage_iterations) = (Vec::new(), Vec::new());
        let mut last_penalty = parts.1;
        loop {
            let mut sol = self.solve_stage(moments, horizon, Some(&u), b, b < target)?;
            betas.push(b);
            stage_iterations.push(sol.iterations);
            counts.add(&sol);
            if b >= target {
                let penalty = if sol.controls.iter().all(|v| v.is_finite()) {
                    target * cost_parts(self, moments, horizon, &sol.controls)?.1
                } else {
                    f64::INFINITY
                };
                return Ok(Phase2 { solution: sol, betas, stage_iterations, penalty });
            }
            if sol.status == SqpStatus::Cancelled {
                return Ok(Phase2 { solution: sol, betas, stage_iterations, penalty: f64::INFINITY });
            }
            if sol.controls.iter().all(|v| v.is_finite()) {
                // The stage's best iterate, solved or not: the next stage starts there.
                u.copy_from_slice(&sol.controls);
            }
            let (belief_cost, penalty) = cost_parts(self, moments, horizon, &u)?;
            // A stage that converged with its MAP path still inside an
            // obstacle, its penalty fallen less than sqrt(growth)-fold since
            // the last stage's end and its weighted penalty over
            // 1 / tol_stationarity times its belief cost, has met a local
            // minimum of the penalty alone: the belief cost is below the
            // tolerance the final solve's stationarity is judged to (the
            // intermediate stages' is looser still), so a larger weight only
            // scales the objective and cannot move the path out (on the
            // generated maps the paper's start across a wall went on for 15
            // stages, its penalty ~7e18 throughout, until Clarabel failed at
            // the problem's weight).
            let settings = self.settings();
            let alone = b * penalty * settings.tol_stationarity >= belief_cost.abs().max(1e-12);
            let no_progress = penalty > last_penalty / settings.continuation_growth.sqrt();
            last_penalty = penalty;
            if sol.status == SqpStatus::Solved
                && alone
                && no_progress
                && self.problem().obstacle_map().is_some_and(|m| !m.path_is_clear(&sol.states, self.problem().state_dim()))
            {
                sol.status = SqpStatus::Stalled;
                sol.message = format!(
                    "the obstacle continuation stalled at penalty weight {b:.1e} of {target:.1e}: the MAP path stays inside an \
                     obstacle at a local minimum of the penalty ({penalty:.2e}, over {:.0e} times the belief cost); a start along \
                     a global route avoids it (settings.global_routes)",
                    1.0 / settings.tol_stationarity
                );
                // The objective at the problem's weight (the stage's is not
                // comparable with the other starts' when they are ranked).
                sol.cost = belief_cost + target * penalty;
                return Ok(Phase2 { solution: sol, betas, stage_iterations, penalty: target * penalty });
            }
            b = self.next_beta((belief_cost, penalty), b, target);
        }
    }
    /// Controls following each global route from the MAP to the goal, when
    /// the problem has an obstacle map, routes are asked for and the dynamics
    /// move the position as x' = x + B u; none otherwise or when no route exists.
    fn route_starts(&self, moments: &BeliefMoments, horizon: usize, convex: &[f64]) -> Vec<(StartKind, Vec<f64>)> {
        let problem = self.problem();
        let (Some(map), k) = (problem.obstacle_map(), self.settings().global_routes) else {
            return Vec::new();
        };
        if k == 0 {
            return Vec::new();
        }
        let (pi, pj) = map.position();
        if !(problem.goal_mask()[pi] && problem.goal_mask()[pj]) {
            return Vec::new();
        }
        let b_pos = position_input_matrix(self, map, moments);
        let mut settings = map.route_settings().clone();
        settings.routes = k;
        let goal = map.point(problem.goal().as_slice());
        // The routes keep the berth's clearance where the map leaves room for
        // it (a route inside the berth starts the continuation at a tiny beta,
        // and one through a gap narrower than the berth is rarely within it);
        // else the map's margin alone.
        let from = map.point(moments.map.as_slice());
        let base = settings.margin;
        let berth = berth_clearance(problem, moments, horizon, convex, (pi, pj));
        let mut found = None;
        for extra in [berth, 0.0] {
            settings.margin = base + extra;
            if let Ok(f) = global_routes(from, goal, map.polygons(), &settings) {
                if !f.routes.is_empty() {
                    found = Some(f);
                    break;
                }
            }
            if extra == 0.0 {
                break;
            }
        }
        let Some(found) = found else {
            return Vec::new();
        };
        let clearance = settings.margin;
        let nu = problem.control_dim();
        let mut out = Vec::new();
        for (index, route) in found.routes.iter().enumerate() {
            let Ok(points) = resample(&route.points, horizon) else { continue };
            let controls: Vec<f64> = match &b_pos {
                Some(b_pos) => {
                    let Ok(rc) = route_controls(&points, b_pos, problem.u_max()) else { continue };
                    (0..horizon).flat_map(|t| (0..nu).map(move |i| (t, i))).map(|(t, i)| rc.controls[(t, i)]).collect()
                }
                // Other dynamics follow the route's points by the tracking fit.
                None => route_tracking(problem, moments, &points, (pi, pj)),
            };
            if controls.iter().all(|v| v.is_finite()) {
                out.push((StartKind::Route { index, length: route.length, clearance }, controls));
            }
        }
        out
    }

    /// The solution of the best start, with every start's summary and the totals.
    fn finish(
        &self,
        convex: Option<SqpSolution>,
        runs: Vec<(StartKind, Phase2)>,
        counts: Counts,
        route_time: f64,
        t0: Instant,
    ) -> TwoPhaseSolution {
        let map = self.problem().obstacle_map();
        let nx = self.problem().state_dim();
        let boundary = self.boundary_value();
        let candidates: Vec<StartCandidate> = runs
            .iter()
            .map(|(start, run)| StartCandidate {
                start: *start,
                status: run.solution.status,
                cost: run.solution.cost,
                iterations: run.stage_iterations.iter().sum(),
                collision_free: map.map(|m| m.path_is_clear(&run.solution.states, nx)),
                penalty: run.penalty,
                within_berth: run.penalty <= boundary,
            })
            .collect();
        let chosen = (0..candidates.len())
            .min_by(|&a, &b| candidates[a].rank().partial_cmp(&candidates[b].rank()).unwrap_or(std::cmp::Ordering::Equal))
            .expect("at least one start");
        let collision_free = candidates[chosen].collision_free;
        let run = runs.into_iter().nth(chosen).expect("chosen is an index of runs").1;
        TwoPhaseSolution {
            convex,
            solution: run.solution,
            penalty_weights: run.betas,
            stage_iterations: run.stage_iterations,
            total_iterations: counts.iterations,
            total_qp_iterations: counts.qp_iterations,
            total_clarabel_solves: counts.clarabel_solves,
            total_bound_free_solves: counts.bound_free_solves,
            total_ipm_solves: counts.ipm_solves,
            total_exact_curvature_steps: counts.exact_curvature_steps,
            total_time: t0.elapsed().as_secs_f64(),
            candidates,
            chosen,
            collision_free,
            route_time,
        }
    }

    /// The next beta of phase 2 after `last` (0 before the first stage), from
    /// the stage's iterate's (belief cost, penalty) ([`cost_parts`]). With `penalty_continuation` it is the
    /// beta at which the iterate's weighted penalty is `continuation_ratio`
    /// times its belief cost, but at least `continuation_growth` times `last`;
    /// `target` when that reaches `target / sqrt(continuation_growth)` (or
    /// without continuation). The penalty is exponential in the distance to
    /// the obstacles, so once a stage has pushed the path out of them the next
    /// beta jumps by many orders of magnitude instead of a fixed factor.
    fn next_beta(&self, (belief_cost, penalty): (f64, f64), last: f64, target: f64) -> f64 {
        let settings = self.settings();
        if !settings.penalty_continuation {
            return target;
        }
        let (ratio, growth) = (settings.continuation_ratio, settings.continuation_growth);
        let floor = belief_cost.abs().max(1e-12);
        if !penalty.is_finite() || target * penalty <= ratio * floor {
            return target;
        }
        let b = (ratio * floor / penalty).max(last * growth);
        if b < target / growth.sqrt() {
            b
        } else {
            target
        }
    }
}

/// The clearance the berth asks of a route beyond the map's margin:
/// sqrt(s) times the median, over x_1..x_K, of the position spread's largest
/// standard deviation, the filter's spread predicted along `controls` (the
/// convex plan: [`crate::cost::predicted_spread`], the spread the berth grows
/// the obstacles by). The median, not the largest: the spread is widest at
/// the start and shrinks as the plan localises, and a route kept that far
/// from every obstacle would close gaps the robot reaches localised. 0
/// without a berth (s = 0).
fn berth_clearance(
    problem: &crate::problem::PlanningProblem,
    moments: &BeliefMoments,
    horizon: usize,
    controls: &[f64],
    (pi, pj): (usize, usize),
) -> f64 {
    let s = problem.penalties().iter().map(|p| p.berth_scale()).fold(0.0, f64::max);
    if !(s > 0.0) || controls.len() != horizon * problem.control_dim() || controls.iter().any(|v| !v.is_finite()) {
        return 0.0;
    }
    let mut sd: Vec<f64> = crate::cost::predicted_spread(problem, moments, horizon, controls)
        .iter()
        .map(|c| {
            // The largest eigenvalue of the position block.
            let (a, b, d) = (c[(pi, pi)], c[(pi, pj)], c[(pj, pj)]);
            (0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt()).max(0.0).sqrt()
        })
        .filter(|v| v.is_finite())
        .collect();
    if sd.is_empty() {
        return 0.0;
    }
    sd.sort_by(f64::total_cmp);
    s.sqrt() * sd[sd.len() / 2]
}

/// The position rows of B when the dynamics are linear and move the
/// position as p' = p + B_p u (the position rows of A are the identity's).
fn position_input_matrix(solver: &SqpSolver, map: &ObstacleMap, moments: &BeliefMoments) -> Option<DMatrix<f64>> {
    let dynamics = solver.problem().dynamics();
    if !dynamics.is_linear() {
        return None;
    }
    let (nx, nu) = (dynamics.state_dim(), dynamics.control_dim());
    let (mut a, mut b) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
    dynamics.jacobians(&moments.map, &DVector::zeros(nu), &mut a, &mut b);
    let (i, j) = map.position();
    let identity_rows = [i, j].iter().all(|&r| (0..nx).all(|c| a[(r, c)] == if r == c { 1.0 } else { 0.0 }));
    identity_rows.then(|| DMatrix::from_fn(2, nu, |r, c| b[(if r == 0 { i } else { j }, c)]))
}

/// Controls whose rollout follows a route's resampled `points` (x_1..x_K on
/// the position components), ending at the goal on the goal's components.
fn route_tracking(
    problem: &crate::problem::PlanningProblem,
    moments: &BeliefMoments,
    points: &[[f64; 2]],
    position: (usize, usize),
) -> Vec<f64> {
    let horizon = points.len() - 1;
    let nx = problem.state_dim();
    let mut mask = vec![false; nx];
    (mask[position.0], mask[position.1]) = (true, true);
    let mut targets: Vec<DVector<f64>> = points[1..]
        .iter()
        .map(|p| {
            let mut t = moments.map.clone();
            (t[position.0], t[position.1]) = (p[0], p[1]);
            t
        })
        .collect();
    // The last target is the goal itself (its other components too).
    let mut r = DVector::zeros(nx);
    problem.goal_residual(moments.map.as_slice(), r.as_mut_slice());
    targets[horizon - 1] = &moments.map + r;
    super::tracking::tracking_controls(problem, &moments.map, &targets, &mask)
}

/// (cost without the penalties, unweighted sum of the penalties over x_1..x_K) at
/// `controls`, from one rollout of the cost.
fn cost_parts(solver: &SqpSolver, moments: &BeliefMoments, horizon: usize, controls: &[f64]) -> Result<(f64, f64)> {
    // A weight positive (so the penalties are evaluated, unweighted, into
    // `traj.penalty`) but too small to change the belief cost: the belief
    // cost is not the difference of two numbers of the penalty's size (inside
    // an obstacle the penalty reaches 1e40, and total - penalty was a
    // multiple of its last bit).
    let cost = BeliefCost::with_penalty_weight(solver.problem(), moments, horizon, controls, f64::MIN_POSITIVE)?;
    let mut traj = cost.trajectory();
    cost.rollout(controls, &mut traj);
    let belief = cost.stage_costs(&mut traj, false);
    Ok((belief, traj.penalty))
}
