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

use std::time::Instant;

use super::solution::SqpSolution;
use super::sqp::check_initial_controls;
use super::sqp::SqpSolver;
use crate::belief::ParticleBelief;
use crate::cost::{BeliefCost, BeliefMoments};
use crate::error::{check_len, Result};

/// The outcome of [`SqpSolver::solve_two_phase`].
#[derive(Debug, Clone)]
pub struct TwoPhaseSolution {
    /// Phase 1 (beta = 0); `None` when phase 2 started from given controls.
    pub convex: Option<SqpSolution>,
    /// Phase 2's last solve, at the problem's beta: the plan.
    pub solution: SqpSolution,
    /// The betas phase 2 solved for, in order (the last is the problem's).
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
    pub total_exact_curvature_steps: usize,
    /// Seconds over both phases.
    pub total_time: f64,
}

/// SQP counts summed over solves.
#[derive(Default)]
struct Counts {
    iterations: usize,
    qp_iterations: u32,
    clarabel_solves: usize,
    bound_free_solves: usize,
    exact_curvature_steps: usize,
}

impl Counts {
    fn add(&mut self, s: &SqpSolution) {
        self.iterations += s.iterations;
        self.qp_iterations += s.qp_iterations;
        self.clarabel_solves += s.clarabel_solves;
        self.bound_free_solves += s.bound_free_solves;
        self.exact_curvature_steps += s.exact_curvature_steps;
    }
}

impl TwoPhaseSolution {
    fn new(
        convex: Option<SqpSolution>,
        solution: SqpSolution,
        penalty_weights: Vec<f64>,
        stage_iterations: Vec<usize>,
        counts: Counts,
        t0: Instant,
    ) -> Self {
        Self {
            convex,
            solution,
            penalty_weights,
            stage_iterations,
            total_iterations: counts.iterations,
            total_qp_iterations: counts.qp_iterations,
            total_clarabel_solves: counts.clarabel_solves,
            total_bound_free_solves: counts.bound_free_solves,
            total_exact_curvature_steps: counts.exact_curvature_steps,
            total_time: t0.elapsed().as_secs_f64(),
        }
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
        let moments = BeliefMoments::from_belief(belief, self.map_estimator());
        self.solve_two_phase(&moments, horizon, initial_controls)
    }

    /// The two-phase solve. Phase 1 (the convex problem) runs only when
    /// `initial_controls` is `None`; given controls (a warm start, an initial
    /// path) go to phase 2 directly. A problem without penalties, or with
    /// beta = 0, is one ordinary solve.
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
        if self.problem().penalties().is_empty() || target == 0.0 {
            let solution = self.solve(moments, horizon, initial_controls)?;
            let mut counts = Counts::default();
            counts.add(&solution);
            let iterations = solution.iterations;
            return Ok(TwoPhaseSolution::new(None, solution, vec![target], vec![iterations], counts, t0));
        }
        self.two_phase_inner(moments, horizon, initial_controls, target, t0)
    }

    fn two_phase_inner(
        &mut self,
        moments: &BeliefMoments,
        horizon: usize,
        initial_controls: Option<&[f64]>,
        target: f64,
        t0: Instant,
    ) -> Result<TwoPhaseSolution> {
        let nu = self.problem().control_dim();
        let (convex, mut start) = match initial_controls {
            Some(u) => {
                check_initial_controls(u, horizon, nu)?;
                (None, u.to_vec())
            }
            None => {
                let c = self.solve_weighted(moments, horizon, None, 0.0)?;
                let u = if c.controls.iter().all(|v| v.is_finite()) { c.controls.clone() } else { vec![0.0; horizon * nu] };
                (Some(c), u)
            }
        };
        // The start the solves will use (projected onto the bounds), so the
        // continuation's first beta is judged on it.
        self.problem().control_set().project_sequence(&mut start);
        let betas = self.continuation(moments, horizon, &start, target)?;
        let mut u = start;
        let mut stage_iterations = Vec::with_capacity(betas.len());
        // Counts over every solve, kept as the stages run (no copies of their solutions).
        let mut counts = Counts::default();
        if let Some(c) = &convex {
            counts.add(c);
        }
        let mut last = None;
        for (i, &b) in betas.iter().enumerate() {
            let sol = self.solve_weighted(moments, horizon, Some(&u), b)?;
            stage_iterations.push(sol.iterations);
            if i + 1 < betas.len() && sol.controls.iter().all(|v| v.is_finite()) {
                // The stage's best iterate, solved or not: the next stage starts there.
                u.copy_from_slice(&sol.controls);
            }
            counts.add(&sol);
            last = Some(sol);
        }
        Ok(TwoPhaseSolution::new(convex, last.expect("at least the target beta"), betas, stage_iterations, counts, t0))
    }

    /// The betas phase 2 solves for, ending at `target`: a geometric
    /// continuation (`penalty_continuation`) when the start's weighted penalty
    /// exceeds `continuation_ratio` times its belief cost, else `target` alone.
    fn continuation(&self, moments: &BeliefMoments, horizon: usize, start: &[f64], target: f64) -> Result<Vec<f64>> {
        let mut betas = Vec::new();
        let settings = self.settings();
        if settings.penalty_continuation {
            let (belief_cost, penalty) = cost_parts(self, moments, horizon, start)?;
            let (ratio, growth) = (settings.continuation_ratio, settings.continuation_growth);
            let floor = belief_cost.abs().max(1e-12);
            if penalty.is_finite() && target * penalty > ratio * floor {
                let mut b = ratio * floor / penalty;
                while b < target / growth.sqrt() {
                    betas.push(b);
                    b *= growth;
                }
            }
        }
        betas.push(target);
        Ok(betas)
    }
}

/// (cost without the penalties, unweighted sum of the penalties over x_1..x_K) at
/// `controls`, from one rollout of the cost with beta = 1.
fn cost_parts(solver: &SqpSolver, moments: &BeliefMoments, horizon: usize, controls: &[f64]) -> Result<(f64, f64)> {
    let cost = BeliefCost::with_penalty_weight(solver.problem(), moments, horizon, controls, 1.0)?;
    let mut traj = cost.trajectory();
    cost.rollout(controls, &mut traj);
    let total = cost.stage_costs(&mut traj, false);
    Ok((total - traj.penalty, traj.penalty))
}
