//! The paper's belief cost for a control sequence, its gradient and a
//! Gauss-Newton (PSD) Hessian; the fast path through the scatter matrix and
//! the literal per-particle reference.
//!
//! With deviations d^i_t = Phi_t d^i_0 (Phi_t = A_{t-1} ... A_0 along the
//! nominal trajectory), the expected weighted deviation is exactly
//! `sum_i w_i d_i^T Phi_t^T W Phi_t d_i = trace(W Phi_t S Phi_t^T)`,
//! S = sum_i w_i d^i_0 d^i_0^T. So the particles enter only through S: after
//! one O(N n_x^2) pass every evaluation costs O(K n_x^3), independent of N.

use nalgebra::{DMatrix, DVector};

use crate::belief::{BeliefSummary, MapEstimator, ParticleBelief};
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::dynamics::check_psd;
use crate::problem::PlanningProblem;
use std::sync::Arc;

use super::penalty::StatePenalty;

/// m += a * h (matrices, without a temporary).
fn add_scaled(m: &mut DMatrix<f64>, a: f64, h: &DMatrix<f64>) {
    m.zip_apply(h, |x, y| *x += a * y);
}

/// What the planner needs of a belief: its MAP state and the scatter of the
/// particles about it.
#[derive(Debug, Clone, PartialEq)]
pub struct BeliefMoments {
    /// x^MAP_0.
    pub map: DVector<f64>,
    /// S = sum_i w_i (x^i - x^MAP)(x^i - x^MAP)^T.
    pub scatter: DMatrix<f64>,
}

impl BeliefMoments {
    /// From explicit values (S must be symmetric PSD).
    pub fn new(map: DVector<f64>, scatter: DMatrix<f64>) -> Result<Self> {
        let n = map.len();
        if scatter.nrows() != n || scatter.ncols() != n {
            return Err(BeliefPlanError::shape("scatter", format!("{n}x{n}"), format!("{}x{}", scatter.nrows(), scatter.ncols())));
        }
        check_finite("MAP state", map.as_slice())?;
        check_finite("scatter", scatter.as_slice())?;
        check_psd("scatter", &scatter)?;
        Ok(Self { map, scatter })
    }

    /// MAP by `estimator` and the scatter about it: one O(N) pass (+ the MAP's cost).
    /// Where the estimator takes the binned KDE (large beliefs), the whole
    /// O(N) work is two streaming passes: the [`BeliefSummary`] (which gives
    /// the scatter about any point) and the grid's binning.
    pub fn from_belief(belief: &ParticleBelief, estimator: &MapEstimator) -> Self {
        if estimator.uses_grid(belief) {
            let summary = BeliefSummary::of(belief);
            let map = estimator.estimate_summarised(belief, &summary);
            let scatter = summary.scatter_about(&map).expect("MAP has the belief's dimension");
            return Self { map, scatter };
        }
        let map = estimator.estimate(belief);
        let scatter = belief.scatter_about(&map).expect("MAP has the belief's dimension");
        Self { map, scatter }
    }

    /// [`Self::from_belief`] for a state whose components `angles` are
    /// angles: the MAP on the circle and the scatter of wrapped differences.
    pub fn from_belief_on(belief: &ParticleBelief, estimator: &MapEstimator, angles: &[usize]) -> Result<Self> {
        if angles.is_empty() {
            return Ok(Self::from_belief(belief, estimator));
        }
        let map = estimator.estimate_on(belief, angles)?;
        let scatter = belief.scatter_about_on(&map, angles)?;
        Ok(Self { map, scatter })
    }

    /// The scatter of `belief` about a given start state (instead of its MAP).
    pub fn about(belief: &ParticleBelief, start: DVector<f64>) -> Result<Self> {
        let scatter = belief.scatter_about(&start)?;
        Ok(Self { map: start, scatter })
    }
}

/// The spread the particle filter is predicted to have at x_1..x_K along
/// the rollout of `controls`: an extended Kalman filter from the scatter S,
/// Sigma^- = A Sigma A^T + G Q G^T, then the measurement update at the
/// predicted state with the sensor's Jacobian H and noise N(x),
/// Sigma = Sigma^- - Sigma^- H^T (H Sigma^- H^T + N)^{-1} H Sigma^-.
/// This is the spread the berth grows the obstacles by (`covariance_scale`): it
/// shrinks where the plan localises, as the filter's spread will. (The
/// belief cost's own Sigma_t = Phi_t S Phi_t^T is the paper's and stays.)
/// A singular innovation covariance skips that update.
pub fn predicted_spread(problem: &PlanningProblem, moments: &BeliefMoments, horizon: usize, controls: &[f64]) -> Vec<DMatrix<f64>> {
    let (nx, nu) = (problem.state_dim(), problem.control_dim());
    let dynamics = problem.dynamics();
    let info = problem.information();
    let nz = info.observation_dim();
    let mut x = moments.map.clone();
    let mut xn = DVector::zeros(nx);
    let mut sigma = moments.scatter.clone();
    let (mut a, mut b) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
    let mut g = DMatrix::zeros(nx, dynamics.noise_dim());
    let (mut h, mut n) = (DMatrix::zeros(nz, nx), DMatrix::zeros(nz, nz));
    let mut out = Vec::with_capacity(horizon);
    for t in 0..horizon {
        let u = DVector::from_column_slice(&controls[t * nu..(t + 1) * nu]);
        dynamics.jacobians(&x, &u, &mut a, &mut b);
        dynamics.noise_input(&x, &u, &mut g);
        let mut prior = &a * &sigma * a.transpose() + &g * dynamics.process_noise_covariance() * g.transpose();
        prior = 0.5 * (&prior + prior.transpose());
        dynamics.step(&x, &u, &mut xn);
        std::mem::swap(&mut x, &mut xn);
        info.observation_jacobian(&x, &mut h);
        info.noise_covariance(&x, &mut n);
        let ph = &prior * h.transpose();
        let innovation = &h * &ph + &n;
        sigma = match innovation.cholesky() {
            Some(c) => {
                let k = c.solve(&ph.transpose());
                let post = &prior - ph * k;
                0.5 * (&post + post.transpose())
            }
            None => prior,
        };
        out.push(sigma.clone());
    }
    out
}

/// Per-step buffers of one evaluation, allocated once per (K, n_x, n_u) and
/// reused by the solver across iterations and replans.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub(crate) nu: usize,
    pub(crate) horizon: usize,
    /// x_0..x_K.
    pub states: Vec<DVector<f64>>,
    /// u_0..u_{K-1}.
    pub controls: Vec<DVector<f64>>,
    /// A_t, B_t at (x_t, u_t), t = 0..K-1.
    pub a: Vec<DMatrix<f64>>,
    pub b: Vec<DMatrix<f64>>,
    /// Gradient and PSD Hessian of the stage cost at x_t, t = 1..K (index t-1).
    pub stage_grad: Vec<DVector<f64>>,
    pub stage_hess: Vec<DMatrix<f64>>,
    /// The stage Hessians before the PSD projection (the penalties' exact,
    /// possibly indefinite curvature), written only when a penalty is active
    /// (`curvature_differs`); the SQP's bound-free step uses them when the
    /// reduced problem stays convex.
    pub stage_hess_exact: Vec<DMatrix<f64>>,
    /// True when some `stage_hess_exact[t]` differs from `stage_hess[t]`
    /// (or a cross block from its projection).
    pub curvature_differs: bool,
    /// The Hessian's blocks between consecutive states (the segment
    /// samples couple x_{t-1} and x_t): C_t, t = 1..K (index t-1), in the
    /// model's term dy_{t-1}^T C_t dy_t. C_1 is zero (x_0 is fixed). With
    /// `stage_hess` the PSD block-tridiagonal model; `stage_cross_exact`
    /// goes with `stage_hess_exact`.
    pub stage_cross: Vec<DMatrix<f64>>,
    pub stage_cross_exact: Vec<DMatrix<f64>>,
    /// True when some cross block is non-zero (segment samples active).
    pub has_cross: bool,
    /// The dynamics' curvature between x_t and u_t (index t; t = 0 unused,
    /// x_0 is fixed): the Lagrangian's term dy_t^T P_t dv_t, written with the
    /// dynamics' state curvature in `stage_hess_exact` by
    /// [`BeliefCost::add_dynamics_curvature`] (nonlinear models only).
    pub input_cross: Vec<DMatrix<f64>>,
    pub has_input_cross: bool,
    /// With [`BeliefCost::following_the_iterate`]: the spread Sigma_t =
    /// Phi_t S Phi_t^T along this trajectory's own Jacobians, t = 1..K
    /// (index t-1), and the belief term's gradient in u_t through A_t's
    /// dependence on u_t (index t), which the QPs take as a linear term.
    pub sigmas: Vec<DMatrix<f64>>,
    pub input_grad: Vec<DVector<f64>>,
    pub has_input_grad: bool,
    /// The unweighted sum of the penalties over the stages of the last
    /// [`BeliefCost::stage_costs`] (0 when its cost weighs them by beta = 0).
    pub penalty: f64,
    /// Adjoint lambda_t, t = 1..K (index t-1).
    pub(crate) adjoint: Vec<DVector<f64>>,
    /// Set once constant Jacobians (linear dynamics) have been written.
    jacobians_fixed: bool,
    scratch_g: DVector<f64>,
    /// A segment sample's point.
    scratch_x: DVector<f64>,
    scratch_h: DMatrix<f64>,
    scratch_p: DMatrix<f64>,
}

impl Trajectory {
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        Self {
            nu,
            horizon,
            states: vec![DVector::zeros(nx); horizon + 1],
            controls: vec![DVector::zeros(nu); horizon],
            a: vec![DMatrix::zeros(nx, nx); horizon],
            b: vec![DMatrix::zeros(nx, nu); horizon],
            stage_grad: vec![DVector::zeros(nx); horizon],
            stage_hess: vec![DMatrix::zeros(nx, nx); horizon],
            stage_hess_exact: vec![DMatrix::zeros(nx, nx); horizon],
            curvature_differs: false,
            stage_cross: vec![DMatrix::zeros(nx, nx); horizon],
            stage_cross_exact: vec![DMatrix::zeros(nx, nx); horizon],
            has_cross: false,
            input_cross: vec![DMatrix::zeros(nx, nu); horizon],
            has_input_cross: false,
            sigmas: vec![DMatrix::zeros(nx, nx); horizon],
            input_grad: vec![DVector::zeros(nu); horizon],
            has_input_grad: false,
            penalty: 0.0,
            adjoint: vec![DVector::zeros(nx); horizon],
            jacobians_fixed: false,
            scratch_g: DVector::zeros(nx),
            scratch_x: DVector::zeros(nx),
            scratch_h: DMatrix::zeros(nx, nx),
            scratch_p: DMatrix::zeros(nx, nx),
        }
    }

    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// States flattened row-major ((K+1) x n_x).
    pub fn states_flat(&self) -> Vec<f64> {
        self.states.iter().flat_map(|x| x.iter().copied()).collect()
    }

    /// x_K.
    pub fn terminal(&self) -> &DVector<f64> {
        &self.states[self.horizon]
    }
}

/// The belief cost of one planning instance (problem, belief moments,
/// horizon, nominal linearisation).
#[derive(Debug, Clone)]
pub struct BeliefCost<'p> {
    problem: &'p PlanningProblem,
    x0: DVector<f64>,
    horizon: usize,
    /// Sigma_t = Phi_t S Phi_t^T, t = 1..K (index t-1).
    sigmas: Vec<DMatrix<f64>>,
    /// Phi_t, t = 1..K (index t-1), for the literal reference path.
    phis: Vec<DMatrix<f64>>,
    /// Whether the stage at t = K enters [`Self::stage_costs`].
    terminal_stage: bool,
    /// The paper's beta: the weight of the state penalties in this cost.
    penalty_weight: f64,
    /// Points per segment between consecutive MAP states at which the
    /// penalties are evaluated (1: at the states only).
    segment_samples: usize,
    /// Per-stage penalties when some penalty depends on the spread
    /// ([`StatePenalty::under_covariance`]); `None`: the problem's, at every stage.
    stage_penalties: Option<Vec<Vec<Arc<dyn StatePenalty>>>>,
    /// S, the belief's scatter about its MAP (Sigma_0).
    scatter: DMatrix<f64>,
    /// Propagate the spread along each evaluated trajectory's own Jacobians
    /// (nonlinear dynamics; [`Self::following_the_iterate`]) instead of the nominal's.
    follow: bool,
}

impl<'p> BeliefCost<'p> {
    /// Builds the cost, linearising the dynamics about the rollout of
    /// `nominal_controls` (flat, K x n_u) to propagate the spread; for linear
    /// dynamics the nominal does not matter. The linearisation is held fixed
    /// during a solve, as in the paper; the receding-horizon loop relinearises.
    /// The penalties weigh the problem's beta ([`PlanningProblem::penalty_weight`]).
    pub fn new(problem: &'p PlanningProblem, moments: &BeliefMoments, horizon: usize, nominal_controls: &[f64]) -> Result<Self> {
        Self::with_penalty_weight(problem, moments, horizon, nominal_controls, problem.penalty_weight())
    }

    /// [`Self::new`] with the penalties weighted by `beta` instead of the
    /// problem's (the two-phase solve: 0 in its convex phase, a continuation
    /// of betas in its obstacle phase).
    pub fn with_penalty_weight(
        problem: &'p PlanningProblem,
        moments: &BeliefMoments,
        horizon: usize,
        nominal_controls: &[f64],
        beta: f64,
    ) -> Result<Self> {
        if !(beta >= 0.0 && beta.is_finite()) {
            return Err(BeliefPlanError::param("penalty weight beta", beta, "must be finite and >= 0"));
        }
        let nx = problem.state_dim();
        let nu = problem.control_dim();
        if horizon < 1 {
            return Err(BeliefPlanError::InvalidHorizon(horizon));
        }
        if horizon > crate::solver::sqp::MAX_HORIZON {
            return Err(BeliefPlanError::param("horizon", horizon, format!("must be at most {}", crate::solver::sqp::MAX_HORIZON)));
        }
        check_len("MAP state", nx, moments.map.len())?;
        if moments.scatter.nrows() != nx || moments.scatter.ncols() != nx {
            return Err(BeliefPlanError::shape(
                "scatter",
                format!("{nx}x{nx}"),
                format!("{}x{}", moments.scatter.nrows(), moments.scatter.ncols()),
            ));
        }
        check_finite("MAP state", moments.map.as_slice())?;
        check_finite("scatter", moments.scatter.as_slice())?;
        if nominal_controls.len() != horizon * nu {
            return Err(BeliefPlanError::shape("controls", format!("{horizon}x{nu}"), format!("{} values", nominal_controls.len())));
        }
        check_finite("controls", nominal_controls)?;
        let dyn_ = problem.dynamics();
        let mut x = moments.map.clone();
        let mut longest_step = 0.0f64;
        let mut xn = DVector::zeros(nx);
        let mut a = DMatrix::zeros(nx, nx);
        let mut b = DMatrix::zeros(nx, nu);
        let mut phi = DMatrix::identity(nx, nx);
        let mut sigmas = Vec::with_capacity(horizon);
        let mut phis = Vec::with_capacity(horizon);
        for t in 0..horizon {
            let u = DVector::from_column_slice(&nominal_controls[t * nu..(t + 1) * nu]);
            dyn_.jacobians(&x, &u, &mut a, &mut b);
            phi = &a * phi;
            sigmas.push(&phi * &moments.scatter * phi.transpose());
            phis.push(phi.clone());
            dyn_.step(&x, &u, &mut xn);
            // On the components the obstacles lie in (a heading's turn is no distance).
            let step = match problem.obstacle_map().map(|m| m.position()) {
                Some((i, j)) => (xn[i] - x[i]).hypot(xn[j] - x[j]),
                None => (&xn - &x).norm(),
            };
            longest_step = longest_step.max(step);
            std::mem::swap(&mut x, &mut xn);
        }
        let stage_penalties = if beta > 0.0 && problem.penalties().iter().any(|p| p.under_covariance(&moments.scatter, None).is_some()) {
            let spread = predicted_spread(problem, moments, horizon, nominal_controls);
            Self::spread_penalties(problem, &spread, beta)
        } else {
            None
        };
        let segment_samples =
            if beta > 0.0 && !problem.penalties().is_empty() { problem.segment_samples_for(2.0 * longest_step) } else { 1 };
        Ok(Self {
            problem,
            x0: moments.map.clone(),
            horizon,
            sigmas,
            phis,
            terminal_stage: true,
            penalty_weight: beta,
            segment_samples,
            stage_penalties,
            scatter: moments.scatter.clone(),
            follow: false,
        })
    }

    /// The cost whose spread Sigma_t = Phi_t S Phi_t^T follows the evaluated
    /// trajectory (Phi_t the product of its own Jacobians), so that the
    /// cost is J(u) itself and its gradient includes the Jacobians'
    /// dependence on the trajectory (through the dynamics' curvature), for
    /// nonlinear dynamics; with `false` (the paper's, the default) Phi_t is
    /// the nominal's, held during a solve. Linear dynamics: no difference.
    pub fn following_the_iterate(mut self, on: bool) -> Self {
        self.follow = on && !self.problem.dynamics().is_linear();
        self
    }

    /// Whether the spread follows the evaluated trajectory.
    pub fn follows_the_iterate(&self) -> bool {
        self.follow
    }

    fn spread_penalties(problem: &PlanningProblem, sigmas: &[DMatrix<f64>], beta: f64) -> Option<Vec<Vec<Arc<dyn StatePenalty>>>> {
        if beta == 0.0 || problem.penalties().is_empty() {
            return None;
        }
        let mut any = false;
        let mut stages: Vec<Vec<Arc<dyn StatePenalty>>> = Vec::with_capacity(sigmas.len());
        for (t, sigma) in sigmas.iter().enumerate() {
            if t > 0 && sigmas[t - 1] == *sigma {
                // Same spread (linear dynamics with A = I): share the stage before's.
                let prev = stages[t - 1].clone();
                stages.push(prev);
                continue;
            }
            let v = problem
                .penalties()
                .iter()
                .map(|p| match p.under_covariance(sigma, Some((problem.goal(), problem.goal_mask()))) {
                    Some(q) => {
                        any = true;
                        q
                    }
                    None => p.clone(),
                })
                .collect();
            stages.push(v);
        }
        any.then_some(stages)
    }

    /// The penalties of stage t (1..=K).
    fn penalties_at(&self, t: usize) -> &[Arc<dyn StatePenalty>] {
        match &self.stage_penalties {
            Some(s) => &s[t - 1],
            None => self.problem.penalties(),
        }
    }

    /// Leaves the stage at t = K out of [`Self::stage_costs`] (value and
    /// derivatives). On the feasible set x_K = goal that stage is a constant,
    /// so the optimum is unchanged; the solver drops it because its gradient
    /// can jump there (light-dark's goal sits on the weight's kink) and would
    /// only move the terminal multiplier. [`Self::terminal_stage_cost`] gives its value.
    pub fn without_terminal_stage(mut self) -> Self {
        self.terminal_stage = false;
        self
    }

    /// Whether [`Self::stage_costs`] includes the stage at t = K.
    pub fn includes_terminal_stage(&self) -> bool {
        self.terminal_stage
    }

    /// The stage cost at t = K of a rolled-out trajectory (uncertainty and
    /// penalty terms at x_K; its segment's samples are in [`Self::stage_costs`]).
    pub fn terminal_stage_cost(&self, traj: &mut Trajectory) -> f64 {
        let t = self.horizon;
        traj.stage_grad[t - 1].fill(0.0);
        traj.stage_hess[t - 1].fill(0.0);
        let v = self.node_terms(t, traj, true).0;
        self.project_stage(t, traj);
        v
    }

    /// Whether the penalties enter this cost.
    fn penalised(&self) -> bool {
        self.penalty_weight > 0.0 && !self.problem.penalties().is_empty()
    }

    /// Stage t's uncertainty and penalty terms at x_t, added to the stage
    /// buffers (gradient, unprojected Hessian); (value, unweighted penalty).
    /// Without `derivatives` the uncertainty term is evaluated by its value
    /// alone ([`InformationModel::uncertainty_value`]: the same bits) and the
    /// buffers are left unspecified.
    fn node_terms(&self, t: usize, traj: &mut Trajectory, derivatives: bool) -> (f64, f64) {
        let p = self.problem;
        let rho = p.information_scale();
        let beta = self.penalty_weight;
        let x = &traj.states[t];
        let g = &mut traj.stage_grad[t - 1];
        let h = &mut traj.stage_hess[t - 1];
        let mut total = 0.0;
        let mut penalty = 0.0;
        if rho > 0.0 {
            let sigma = if self.follow { &traj.sigmas[t - 1] } else { &self.sigmas[t - 1] };
            let info = p.information();
            let v = if derivatives {
                info.uncertainty_cost(x, sigma, &mut traj.scratch_g, &mut traj.scratch_h)
            } else {
                info.uncertainty_value(x, sigma, &mut traj.scratch_g, &mut traj.scratch_h)
            };
            total += rho * v;
            g.axpy(rho, &traj.scratch_g, 1.0);
            *h += rho * &traj.scratch_h;
        }
        if self.penalised() {
            for pen in self.penalties_at(t) {
                let v = pen.penalty(x, &mut traj.scratch_g, &mut traj.scratch_h);
                total += beta * v;
                penalty += v;
                g.axpy(beta, &traj.scratch_g, 1.0);
                *h += beta * &traj.scratch_h;
            }
        }
        (total, penalty)
    }

    /// The penalties at the interior points p_j = x_{t-1} + s_j (x_t - x_{t-1}),
    /// s_j = j/m, of segment t, each weighted 1/m, where they exceed their
    /// [`StatePenalty::segment_threshold`] tau: w (pen - tau)^3 / (pen + tau)^2,
    /// zero with its first two derivatives wherever the segment stays clear
    /// (C2 at tau), and of the paper's penalty's scale far above it (so the
    /// continuation treats both alike). (value, unweighted penalty).
    ///
    /// A sample's gradient G and Hessian H (in p) go to the end states
    /// exactly: (1 - s) G and s G; (1 - s)^2 H and s^2 H on the diagonal
    /// blocks and s (1 - s) H on the cross block C_t. The PSD model gets the
    /// same with H projected sample by sample, so every segment's block
    /// (1 - s, s)(1 - s, s)^T (x) proj(H) is PSD and so is their sum. x_0 is
    /// fixed: its parts drop. Call after [`Self::project_stage`] of the nodes.
    fn segment_terms(&self, t: usize, traj: &mut Trajectory) -> (f64, f64) {
        let m = self.segment_samples;
        let beta = self.penalty_weight;
        let w = 1.0 / m as f64;
        let (mut total, mut penalty) = (0.0, 0.0);
        // A penalty whose bound over the segment stays at its threshold has no sample that counts.
        let (a, b) = (&traj.states[t - 1], &traj.states[t]);
        let pens = self.problem.penalties();
        let exceeds = |p: &std::sync::Arc<dyn StatePenalty>| p.segment_bound_exceeds(a, b, p.segment_threshold());
        let (mut few, many);
        let near: &[bool] = if pens.len() <= 8 {
            few = [false; 8];
            for (n, p) in few.iter_mut().zip(pens) {
                *n = exceeds(p);
            }
            &few[..pens.len()]
        } else {
            many = pens.iter().map(exceeds).collect::<Vec<bool>>();
            &many
        };
        if !near.iter().any(|&n| n) {
            return (0.0, 0.0);
        }
        let mut point = std::mem::take(&mut traj.scratch_x);
        for j in 1..m {
            let s = j as f64 / m as f64;
            point.copy_from(&traj.states[t - 1]);
            point.axpy(s, &traj.states[t], 1.0 - s);
            // The problem's own penalties (at the MAP), not the berth's grown
            // ones: this term is about the MAP path cutting an obstacle.
            for (pen, &near) in pens.iter().zip(near) {
                if !near {
                    continue;
                }
                let tau = pen.segment_threshold();
                let v = pen.penalty(&point, &mut traj.scratch_g, &mut traj.scratch_h);
                if !(v > tau) {
                    continue;
                }
                // g(v) = (v - tau)^3 / (v + tau)^2: C2 at tau (g = g' = g'' = 0), so
                // Newton's model stays accurate where a sample crosses the
                // threshold; ~ v far above it; increasing and convex:
                // g' = (v - tau)^2 (v + 5 tau) / (v + tau)^3, g'' = 24 tau^2 (v - tau) / (v + tau)^4.
                let (e, q) = (v - tau, v + tau);
                let value = w * e * e * e / (q * q);
                let d1 = e * e * (v + 5.0 * tau) / (q * q * q);
                let d2 = 24.0 * tau * tau * e / (q * q * q * q);
                total += beta * value;
                penalty += value;
                let f = beta * w;
                traj.scratch_h *= f * d1;
                traj.scratch_h.ger(f * d2, &traj.scratch_g, &traj.scratch_g, 1.0);
                traj.scratch_p.copy_from(&traj.scratch_h);
                crate::models::project_psd(&mut traj.scratch_p);
                let (he, hp) = (&traj.scratch_h, &traj.scratch_p);
                let differs = he.iter().zip(hp.iter()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
                if differs > 1e-8 * hp.amax().max(he.amax()).max(1.0) {
                    traj.curvature_differs = true;
                }
                traj.stage_grad[t - 1].axpy(f * s * d1, &traj.scratch_g, 1.0);
                add_scaled(&mut traj.stage_hess[t - 1], s * s, hp);
                add_scaled(&mut traj.stage_hess_exact[t - 1], s * s, he);
                if t >= 2 {
                    let r = 1.0 - s;
                    traj.stage_grad[t - 2].axpy(f * r * d1, &traj.scratch_g, 1.0);
                    add_scaled(&mut traj.stage_hess[t - 2], r * r, hp);
                    add_scaled(&mut traj.stage_hess_exact[t - 2], r * r, he);
                    add_scaled(&mut traj.stage_cross[t - 1], s * r, hp);
                    add_scaled(&mut traj.stage_cross_exact[t - 1], s * r, he);
                    traj.has_cross = true;
                }
            }
        }
        traj.scratch_x = point;
        (total, penalty)
    }

    /// Keeps stage t's exact curvature and hands the QP its PSD projection
    /// (when the penalties enter: the uncertainty term is PSD by itself).
    fn project_stage(&self, t: usize, traj: &mut Trajectory) {
        if !self.penalised() {
            return;
        }
        let h = &mut traj.stage_hess[t - 1];
        let he = &mut traj.stage_hess_exact[t - 1];
        he.copy_from(h);
        crate::models::project_psd(h);
        // Only curvature that matters at the stage's scale counts: a
        // far-away ellipsoid's e^-600 makes every Hessian "indefinite".
        let differs = he.iter().zip(h.iter()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        if differs > 1e-8 * h.amax().max(he.amax()).max(1.0) {
            traj.curvature_differs = true;
        }
    }

    /// Points per segment at which the penalties are evaluated (1: the states only).
    pub fn segment_samples(&self) -> usize {
        self.segment_samples
    }

    pub fn problem(&self) -> &PlanningProblem {
        self.problem
    }
    /// The beta this cost weighs the penalties by.
    pub fn penalty_weight(&self) -> f64 {
        self.penalty_weight
    }
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    pub fn start(&self) -> &DVector<f64> {
        &self.x0
    }
    /// Sigma_t for t = 1..K (index t-1).
    pub fn sigmas(&self) -> &[DMatrix<f64>] {
        &self.sigmas
    }

    /// A buffer set sized for this cost.
    pub fn trajectory(&self) -> Trajectory {
        Trajectory::new(self.problem.state_dim(), self.problem.control_dim(), self.horizon)
    }

    /// Rolls the MAP out under `u` (flat, K x n_u) into `traj` (noiseless model).
    pub fn rollout(&self, u: &[f64], traj: &mut Trajectory) {
        let nu = traj.nu;
        let dyn_ = self.problem.dynamics();
        traj.states[0].copy_from(&self.x0);
        for t in 0..self.horizon {
            traj.controls[t].copy_from_slice(&u[t * nu..(t + 1) * nu]);
            let (head, tail) = traj.states.split_at_mut(t + 1);
            dyn_.step(&head[t], &traj.controls[t], &mut tail[0]);
        }
    }

    /// Rolls out controls chosen step by step from the states reached:
    /// `policy(t, x_t, u_t)` writes u_t (a closed-loop trial of the SQP's
    /// line search).
    pub fn rollout_with(&self, traj: &mut Trajectory, mut policy: impl FnMut(usize, &DVector<f64>, &mut [f64])) {
        let dyn_ = self.problem.dynamics();
        traj.states[0].copy_from(&self.x0);
        for t in 0..self.horizon {
            let (head, tail) = traj.states.split_at_mut(t + 1);
            policy(t, &head[t], traj.controls[t].as_mut_slice());
            dyn_.step(&head[t], &traj.controls[t], &mut tail[0]);
        }
    }

    /// Cost of the rolled-out trajectory; with `derivatives`, also the stage
    /// gradients and PSD Hessians and the Jacobians A_t, B_t (without, the
    /// same value, bit for bit, and the stage buffers unspecified: the line
    /// search's trials; the uncertainty term by its value alone, no PSD
    /// projection).
    pub fn stage_costs(&self, traj: &mut Trajectory, derivatives: bool) -> f64 {
        let k = self.horizon;
        traj.curvature_differs = false;
        traj.has_input_cross = false;
        traj.has_input_grad = false;
        traj.penalty = 0.0;
        if self.follow {
            self.linearise(traj);
            self.propagate_spread(traj);
        }
        if traj.has_cross {
            traj.stage_cross.iter_mut().chain(traj.stage_cross_exact.iter_mut()).for_each(|c| c.fill(0.0));
            traj.has_cross = false;
        }
        for t in 0..k {
            traj.stage_grad[t].fill(0.0);
            traj.stage_hess[t].fill(0.0);
            traj.stage_hess_exact[t].fill(0.0);
        }
        let mut total = 0.0;
        let last = if self.terminal_stage { k } else { k - 1 };
        for t in 1..=last {
            let (v, pen) = self.node_terms(t, traj, derivatives);
            total += v;
            traj.penalty += pen;
        }
        if derivatives {
            for t in 1..=k {
                self.project_stage(t, traj);
            }
        }
        if self.segment_samples > 1 && self.penalised() {
            for t in 1..=k {
                let (v, pen) = self.segment_terms(t, traj);
                total += v;
                traj.penalty += pen;
            }
        }
        total += self.control_cost(traj);
        if derivatives {
            self.linearise(traj);
            if self.follow {
                self.spread_gradient(traj);
            }
        }
        total
    }

    /// Sigma_t = A_{t-1} Sigma_{t-1} A_{t-1}^T from Sigma_0 = S along the
    /// trajectory's Jacobians (call after [`Self::linearise`]).
    fn propagate_spread(&self, traj: &mut Trajectory) {
        for t in 0..self.horizon {
            let (done, rest) = traj.sigmas.split_at_mut(t);
            let prev = if t == 0 { &self.scatter } else { &done[t - 1] };
            // (A Sigma) A^T, entry by entry (n_x is small; gemm_tr would be A^T B).
            traj.scratch_p.gemm(1.0, &traj.a[t], prev, 0.0);
            let (p, a, out) = (&traj.scratch_p, &traj.a[t], &mut rest[0]);
            let n = a.nrows();
            for i in 0..n {
                for j in 0..n {
                    out[(i, j)] = (0..n).map(|c| p[(i, c)] * a[(j, c)]).sum();
                }
            }
        }
    }

    /// The belief term's gradient through the Jacobians: with the adjoint
    /// Lambda_t = rho W(x_t) [stage t in the objective] + A_t^T Lambda_{t+1} A_t
    /// of the spread, dJ/dA_t = G_t = 2 Lambda_{t+1} A_t Sigma_t, and A_t's
    /// derivatives (the dynamics' curvature) turn it into terms of x_t (added
    /// to the stage gradient, t >= 1) and of u_t (`input_grad`).
    fn spread_gradient(&self, traj: &mut Trajectory) {
        let p = self.problem;
        let rho = p.information_scale();
        let k = self.horizon;
        if rho == 0.0 {
            return;
        }
        let (nx, nu) = (traj.states[0].len(), traj.nu);
        let dyn_ = p.dynamics();
        let info = p.information();
        let last = if self.terminal_stage { k } else { k - 1 };
        let mut lam = DMatrix::zeros(nx, nx);
        if last == k {
            info.information_weight(&traj.states[k], &mut lam);
            lam *= rho;
        }
        let (mut w, mut g, mut tmp) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nx));
        let (mut hxx, mut hxu) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
        let mut mu = DVector::zeros(nx);
        for t in (0..k).rev() {
            // G_t = 2 Lambda_{t+1} A_t Sigma_t.
            let sigma = if t == 0 { &self.scatter } else { &traj.sigmas[t - 1] };
            tmp.gemm(1.0, &traj.a[t], sigma, 0.0);
            g.gemm(2.0, &lam, &tmp, 0.0);
            let gu = &mut traj.input_grad[t];
            gu.fill(0.0);
            for j in 0..nx {
                mu.copy_from(&g.column(j));
                dyn_.curvature(&traj.states[t], &traj.controls[t], &mu, &mut hxx, &mut hxu);
                for c in 0..nu {
                    gu[c] += hxu[(j, c)];
                }
                if t >= 1 {
                    for c in 0..nx {
                        traj.stage_grad[t - 1][c] += hxx[(j, c)];
                    }
                }
            }
            if t >= 1 {
                // Lambda_t = rho W(x_t) + A_t^T Lambda_{t+1} A_t.
                tmp.gemm(1.0, &lam, &traj.a[t], 0.0);
                lam.gemm_tr(1.0, &traj.a[t], &tmp, 0.0);
                if t <= last {
                    info.information_weight(&traj.states[t], &mut w);
                    lam.iter_mut().zip(w.iter()).for_each(|(l, wv)| *l += rho * wv);
                }
            }
        }
        traj.has_input_grad = true;
    }

    fn control_cost(&self, traj: &Trajectory) -> f64 {
        let v = self.problem.control_weight();
        traj.controls.iter().map(|u| u.dot(&(v * u))).sum()
    }

    /// Jacobians of the dynamics along the trajectory.
    pub(crate) fn linearise(&self, traj: &mut Trajectory) {
        let dyn_ = self.problem.dynamics();
        if traj.jacobians_fixed {
            return;
        }
        for t in 0..self.horizon {
            dyn_.jacobians(&traj.states[t], &traj.controls[t], &mut traj.a[t], &mut traj.b[t]);
        }
        traj.jacobians_fixed = dyn_.is_linear();
    }

    /// Adds the dynamics' curvature to the exact model (nonlinear dynamics
    /// only; call after [`Self::gradient`], whose adjoint it uses): with the
    /// costates mu_t = dJ/dx_t + Phi(K, t)^T nu of the Lagrangian
    /// J + nu^T (x_K - goal) (`nu`: the last QP's terminal multiplier), stage
    /// t adds sum_i mu_{t+1,i} d^2 f_i to `stage_hess_exact` (the x_t block)
    /// and `input_cross` (the x_t, u_t block). The curvature in u alone is
    /// left out (none for control-affine models such as the unicycle).
    pub fn add_dynamics_curvature(&self, traj: &mut Trajectory, nu_terminal: &[f64]) {
        let dyn_ = self.problem.dynamics();
        if dyn_.is_linear() {
            return;
        }
        let (k, nx) = (self.horizon, traj.states[0].len());
        // Without penalties the exact stage Hessians were not written (they equal the PSD ones).
        if !self.penalised() {
            for t in 0..k {
                let (h, he) = (&traj.stage_hess[t], &mut traj.stage_hess_exact[t]);
                he.copy_from(h);
            }
        }
        let mut w = DVector::from_column_slice(nu_terminal);
        let mut w2 = DVector::zeros(nx);
        let mut hxx = DMatrix::zeros(nx, nx);
        let mut mu = DVector::zeros(nx);
        for t in (1..=k).rev() {
            // mu_t = adjoint_t + w_t; stage t-1 maps (x_{t-1}, u_{t-1}) to x_t.
            mu.copy_from(&traj.adjoint[t - 1]);
            mu += &w;
            let s = t - 1;
            if s >= 1 {
                let (states, hx, cross) = (&traj.states, &mut hxx, &mut traj.input_cross[s]);
                dyn_.curvature(&states[s], &traj.controls[s], &mu, hx, cross);
                traj.stage_hess_exact[s - 1] += &hxx;
            }
            w2.gemv_tr(1.0, &traj.a[s], &w, 0.0);
            std::mem::swap(&mut w, &mut w2);
        }
        traj.input_cross[0].fill(0.0);
        traj.has_input_cross = k > 1;
        traj.curvature_differs |= k > 1;
    }

    /// Gradient dJ/du (flat) by the adjoint recursion, from the stage
    /// gradients in `traj` (call [`Self::stage_costs`] with derivatives first).
    pub fn gradient(&self, traj: &mut Trajectory, grad: &mut [f64]) {
        let nu = traj.nu;
        let k = self.horizon;
        let v2 = 2.0 * self.problem.control_weight();
        traj.adjoint[k - 1].copy_from(&traj.stage_grad[k - 1]);
        for t in (1..k).rev() {
            // lambda_t = g_t + A_t^T lambda_{t+1}
            let (head, tail) = traj.adjoint.split_at_mut(t);
            head[t - 1].copy_from(&traj.stage_grad[t - 1]);
            head[t - 1].gemv_tr(1.0, &traj.a[t], &tail[0], 1.0);
        }
        for s in 0..k {
            let mut gs = traj.b[s].tr_mul(&traj.adjoint[s]);
            gs.gemv(1.0, &v2, &traj.controls[s], 1.0);
            if traj.has_input_grad {
                gs += &traj.input_grad[s];
            }
            grad[s * nu..(s + 1) * nu].copy_from_slice(gs.as_slice());
        }
    }

    /// Cost of `u` (flat, K x n_u).
    pub fn evaluate(&self, u: &[f64]) -> Result<f64> {
        self.check_controls(u)?;
        let mut traj = self.trajectory();
        self.rollout(u, &mut traj);
        Ok(self.stage_costs(&mut traj, false))
    }

    /// Cost and gradient of `u`.
    pub fn evaluate_with_gradient(&self, u: &[f64]) -> Result<(f64, Vec<f64>)> {
        self.check_controls(u)?;
        let mut traj = self.trajectory();
        self.rollout(u, &mut traj);
        let c = self.stage_costs(&mut traj, true);
        let mut g = vec![0.0; u.len()];
        self.gradient(&mut traj, &mut g);
        Ok((c, g))
    }

    /// The literal per-particle evaluation (the reference the fast path is
    /// tested against): each particle's deviation propagated step by step,
    /// `sum_t sum_i w_i d_i^T W(x_t) d_i`, with its gradient through dW/dx.
    /// O(N K n_x^2). `belief` must be the one whose scatter built this cost.
    pub fn evaluate_reference(&self, belief: &ParticleBelief, u: &[f64]) -> Result<(f64, Vec<f64>)> {
        self.check_controls(u)?;
        let nx = self.problem.state_dim();
        check_len("belief dimension", nx, belief.dim())?;
        let p = self.problem;
        let info = p.information();
        let rho = p.information_scale();
        let beta = self.penalty_weight;
        let mut traj = self.trajectory();
        self.rollout(u, &mut traj);
        let mut w = DMatrix::zeros(nx, nx);
        let mut dw = vec![DMatrix::zeros(nx, nx); nx];
        // Deviations from the MAP, on the circle for an angle component.
        let mut devs: Vec<DVector<f64>> = (0..belief.len())
            .map(|i| {
                let mut d = DVector::zeros(nx);
                crate::models::angle::state_difference(belief.particle(i), self.x0.as_slice(), p.angles(), d.as_mut_slice());
                d
            })
            .collect();
        let d0 = devs.clone();
        let mut total = 0.0;
        for t in 1..=self.horizon {
            let x = traj.states[t].clone();
            info.information_weight(&x, &mut w);
            info.information_weight_gradient(&x, &mut dw);
            let g = &mut traj.stage_grad[t - 1];
            g.fill(0.0);
            let mut term = 0.0;
            for (i, d) in devs.iter_mut().enumerate() {
                d.copy_from(&(&self.phis[t - 1] * &d0[i]));
                let wi = belief.weights()[i];
                term += wi * d.dot(&(&w * &*d));
                for m in 0..nx {
                    g[m] += rho * wi * d.dot(&(&dw[m] * &*d));
                }
            }
            total += rho * term;
            if beta > 0.0 {
                for pen in self.penalties_at(t) {
                    let mut pg = DVector::zeros(nx);
                    let mut ph = DMatrix::zeros(nx, nx);
                    total += beta * pen.penalty(&x, &mut pg, &mut ph);
                    *g += beta * pg;
                }
            }
        }
        if self.segment_samples > 1 && beta > 0.0 {
            for t in 1..=self.horizon {
                total += self.segment_terms(t, &mut traj).0;
            }
        }
        total += self.control_cost(&traj);
        self.linearise(&mut traj);
        let mut grad = vec![0.0; u.len()];
        self.gradient(&mut traj, &mut grad);
        Ok((total, grad))
    }

    fn check_controls(&self, u: &[f64]) -> Result<()> {
        let nu = self.problem.control_dim();
        if u.len() != self.horizon * nu {
            return Err(BeliefPlanError::shape(
                "controls",
                format!("{}x{nu} ({} values)", self.horizon, self.horizon * nu),
                format!("{} values", u.len()),
            ));
        }
        check_finite("controls", u)
    }
}
