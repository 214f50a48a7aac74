//! Buffers and QP backends of one (horizon, QP form), allocated once and
//! reused across iterations and receding-horizon replans; and the step
//! computation over them (the order of [`super::step`]).

use std::time::Instant;

use nalgebra::DMatrix;

use super::backend::{CondensedQp, ForgetSolver, QpBackend, QpModel, QpOutcome, QpStep, RiccatiIpm, RiccatiQp, SparseQp};
use super::settings::{QpForm, SqpSettings};
use super::solution::SqpTimings;
use super::step::{StepKind, BLEND_TAUS};
use super::terminal::TerminalJacobian;
use crate::constraints::{BoundRows, STRICT_MARGIN};
use crate::cost::Trajectory;
use crate::error::Result;
use crate::problem::PlanningProblem;

/// The most controls K n_u the condensed (dense) QP form accepts.
pub const MAX_CONDENSED_VARIABLES: usize = 4_000;
/// The most controls for which an exact-curvature step with active bounds is
/// posed as a condensed QP when the settings chose the sparse form.
pub const MAX_EXACT_QP_VARIABLES: usize = 400;

/// The QP of the PSD model at the workspace's iterate (a macro, so that the
/// model borrows only the fields it reads and the backends stay mutable).
macro_rules! psd_model {
    ($ws:expr, $problem:expr) => {
        QpModel {
            problem: $problem,
            traj: &$ws.traj,
            hess: &$ws.traj.stage_hess,
            cross: $ws.traj.has_cross.then_some(&$ws.traj.stage_cross[..]),
            input_cross: None,
            grad: &$ws.grad,
            u: &$ws.u,
            terminal: &$ws.terminal,
            damping: $ws.damping,
        }
    };
}

/// The QP of the exact-curvature blend in `blend` / `blend_cross`.
macro_rules! blend_model {
    ($ws:expr, $problem:expr) => {
        QpModel {
            problem: $problem,
            traj: &$ws.traj,
            hess: &$ws.blend,
            cross: $ws.traj.has_cross.then_some(&$ws.blend_cross[..]),
            input_cross: $ws.traj.has_input_cross.then_some(&$ws.blend_input[..]),
            grad: &$ws.grad,
            u: &$ws.u,
            terminal: &$ws.terminal,
            damping: $ws.damping,
        }
    };
}

/// The longest pause of a nonlinear model's exact curvature in the
/// interior-point method after failures there (steps): near the solution
/// the exact steps succeed and converge fast, so the pause stays short.
const MAX_EXACT_IPM_PAUSE: usize = 4;

/// Iterations of the Riccati interior-point method before Clarabel takes the QP.
const IPM_MAX_ITERATIONS: u32 = 60;

/// The Clarabel backend of the settings' form.
pub(crate) enum BoundedQp {
    Sparse(Box<SparseQp>),
    Condensed(Box<CondensedQp>),
}

/// Counts of a solve's QP work.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct StepCounts {
    pub qp_iterations: u32,
    pub clarabel_solves: usize,
    pub bound_free_solves: usize,
    pub ipm_solves: usize,
    pub exact_curvature_steps: usize,
}

/// Why a step could not be computed: the status it ends the solve with.
pub(crate) enum StepFailure {
    Infeasible,
    Failed(String),
}

pub(crate) struct Workspace {
    pub horizon: usize,
    pub form: QpForm,
    pub nx: usize,
    pub nu: usize,
    pub traj: Trajectory,
    pub trial: Trajectory,
    pub grad: Vec<f64>,
    pub u: Vec<f64>,
    pub u_trial: Vec<f64>,
    /// The second-order correction's trial (nonlinear dynamics).
    pub u_soc: Vec<f64>,
    /// The projected search's trial beyond the full step and its rollout
    /// (`SqpIteration::extend_step`).
    pub u_ext: Vec<f64>,
    pub ext: Trajectory,
    /// The QP step's predicted state change z_t - x_t, t = 0..K (flat, n_x
    /// per node), through the linearised dynamics (the closed-loop trials).
    pub dz: Vec<f64>,
    /// Stage Hessians between the projected and the exact ones (curvature steps).
    pub blend: Vec<DMatrix<f64>>,
    /// Cross blocks between the projected and the exact ones.
    pub blend_cross: Vec<DMatrix<f64>>,
    /// The dynamics' state-control curvature scaled as the blend (tau P_t).
    pub blend_input: Vec<DMatrix<f64>>,
    pub terminal: TerminalJacobian,
    pub rows: BoundRows,
    pub step: QpStep,
    /// The Levenberg-Marquardt damping of the next QP (set by the iteration;
    /// 0 on linear dynamics).
    pub damping: f64,
    riccati: RiccatiQp,
    ipm: RiccatiIpm,
    bounded: BoundedQp,
    /// The condensed QP of exact-curvature steps with active bounds when the
    /// settings' form is sparse; built on first use.
    exact: Option<CondensedQp>,
    /// Steps for which the interior-point method skips a nonlinear model's
    /// exact curvature after it failed there (each failure doubles the
    /// pause, a success ends it): a failed attempt costs up to its whole
    /// iteration limit, and away from the solution it keeps failing.
    exact_ipm_cooldown: usize,
    exact_ipm_backoff: usize,
    /// Steps for which the interior-point method skips the full exact
    /// curvature (tau = 1) in front of a smaller blend, after it failed there
    /// (each failure doubles the pause up to [`MAX_EXACT_IPM_PAUSE`], a
    /// success ends it): near a nearly singular solution that attempt keeps
    /// failing on accuracy and doubles every step's QP work.
    full_tau_cooldown: usize,
    full_tau_backoff: usize,
}

impl Workspace {
    pub fn new(problem: &PlanningProblem, horizon: usize, settings: &SqpSettings) -> Result<Self> {
        let (nx, nu, k) = (problem.state_dim(), problem.control_dim(), horizon);
        let rows = problem.control_set().rows(k);
        let ipm = RiccatiIpm::new(nx, nu, k, &rows, settings.qp_tolerance, IPM_MAX_ITERATIONS);
        let bounded = match settings.qp_form {
            QpForm::Sparse => BoundedQp::Sparse(Box::new(SparseQp::new(problem, k, &rows, settings)?)),
            QpForm::Condensed => BoundedQp::Condensed(Box::new(CondensedQp::new(problem, k, &rows, settings)?)),
        };
        Ok(Self {
            horizon: k,
            form: settings.qp_form,
            nx,
            nu,
            traj: Trajectory::new(nx, nu, k),
            trial: Trajectory::new(nx, nu, k),
            grad: vec![0.0; k * nu],
            u: vec![0.0; k * nu],
            u_trial: vec![0.0; k * nu],
            u_soc: vec![0.0; k * nu],
            u_ext: vec![0.0; k * nu],
            ext: Trajectory::new(nx, nu, k),
            dz: vec![0.0; (k + 1) * nx],
            blend: vec![DMatrix::zeros(nx, nx); k],
            blend_cross: vec![DMatrix::zeros(nx, nx); k],
            blend_input: vec![DMatrix::zeros(nx, nu); k],
            terminal: TerminalJacobian::new(nx, nu, k),
            step: QpStep::new(nx, k * nu, rows.len()),
            damping: 0.0,
            rows,
            riccati: RiccatiQp::new(nx, nu, k),
            ipm,
            bounded,
            exact: None,
            exact_ipm_cooldown: 0,
            exact_ipm_backoff: 1,
            full_tau_cooldown: 0,
            full_tau_backoff: 1,
        })
    }

    /// At the start of an SQP solve: the Clarabel solvers kept from an
    /// earlier solve are dropped (the buffers stay), so a solve's result
    /// depends on its input only, not on the workspace's history.
    pub fn begin_solve(&mut self) {
        match &mut self.bounded {
            BoundedQp::Sparse(s) => s.forget_solver(),
            BoundedQp::Condensed(c) => c.forget_solver(),
        }
        if let Some(e) = self.exact.as_mut() {
            e.forget_solver();
        }
        self.exact_ipm_cooldown = 0;
        self.exact_ipm_backoff = 1;
        self.full_tau_cooldown = 0;
        self.full_tau_backoff = 1;
        self.damping = 0.0;
    }

    pub fn matches(&self, horizon: usize, form: QpForm, nx: usize, nu: usize) -> bool {
        self.horizon == horizon && self.form == form && self.nx == nx && self.nu == nu
    }

    /// Writes H_psd + tau (H_exact - H_psd) into `blend` (and the cross
    /// blocks into `blend_cross`).
    fn fill_blend(&mut self, tau: f64) {
        fn blend_into(out: &mut DMatrix<f64>, hp: &DMatrix<f64>, he: &DMatrix<f64>, tau: f64) {
            out.copy_from(hp);
            *out += tau * (he - hp);
        }
        let traj = &self.traj;
        for t in 0..self.horizon {
            blend_into(&mut self.blend[t], &traj.stage_hess[t], &traj.stage_hess_exact[t], tau);
            if traj.has_cross {
                blend_into(&mut self.blend_cross[t], &traj.stage_cross[t], &traj.stage_cross_exact[t], tau);
            }
            if traj.has_input_cross {
                self.blend_input[t].copy_from(&traj.input_cross[t]);
                self.blend_input[t] *= tau;
            }
        }
    }

    /// The bound-free steps (exact blends, then PSD). `Ok(Some(kind))` when one
    /// lies strictly inside the set; otherwise the convex blend whose solution
    /// left it, if any (the blend is left in `self.blend`).
    fn bound_free_step(&mut self, problem: &PlanningProblem, exact: bool) -> Result<std::result::Result<StepKind, Option<f64>>> {
        let mut blend_tau = None;
        if exact {
            for tau in BLEND_TAUS {
                self.fill_blend(tau);
                let model = blend_model!(self, problem);
                if self.riccati.solve(&model, &mut self.step)? == QpOutcome::Solved {
                    if self.rows_contain(problem) {
                        return Ok(Ok(StepKind::BoundFreeExact { tau }));
                    }
                    blend_tau = Some(tau);
                    break;
                }
            }
        }
        // No blend of a nonlinear model's exact curvature solved without the
        // bounds: with them the barrier's curvature on the active bounds may
        // still make it convex (a unicycle at its speed bound), so the
        // interior-point method tries it (the last blend is in `self.blend`).
        if exact && blend_tau.is_none() && self.traj.has_input_cross && problem.control_set().is_bounded() {
            blend_tau = BLEND_TAUS.last().copied();
        }
        let model = psd_model!(self, problem);
        if self.riccati.solve(&model, &mut self.step)? == QpOutcome::Solved && self.rows_contain(problem) {
            return Ok(Ok(StepKind::BoundFree));
        }
        Ok(Err(blend_tau))
    }

    fn rows_contain(&self, problem: &PlanningProblem) -> bool {
        problem.control_set().sequence_contains(&self.step.controls, STRICT_MARGIN)
    }

    /// The exact-curvature QP with the bounds (the blend in `self.blend`),
    /// condensed; true when Clarabel solved it.
    fn exact_qp_step(&mut self, problem: &PlanningProblem, settings: &SqpSettings, counts: &mut StepCounts) -> bool {
        let model = blend_model!(self, problem);
        let backend = match &mut self.bounded {
            BoundedQp::Condensed(c) => c.as_mut(),
            BoundedQp::Sparse(_) => {
                if self.exact.is_none() {
                    self.exact = CondensedQp::new(problem, self.horizon, &self.rows, settings).ok();
                }
                match self.exact.as_mut() {
                    Some(c) => c,
                    None => return false,
                }
            }
        };
        let solved = backend.solve(&model, &mut self.step);
        counts.qp_iterations += self.step.iterations;
        matches!(solved, Ok(QpOutcome::Solved))
    }

    /// The bounded QP by the Riccati interior-point method: the exact blend
    /// (in `self.blend`) when `tau` is given, else (or when that fails) the
    /// PSD model. `None` when neither solves (Clarabel takes over).
    ///
    /// A blend below 1 was chosen because the bound-free recursion broke down
    /// on the exact curvature; with the bounds the barrier's curvature on the
    /// active ones can make the exact model convex (the negative curvature of
    /// a plan at the speed bound lies along the bound's normal), so the exact
    /// model is tried first then, and its Newton step kept when it solves.
    fn ipm_step(&mut self, problem: &PlanningProblem, tau: Option<f64>, counts: &mut StepCounts) -> Option<StepKind> {
        if let Some(tau) = tau {
            let full_first = tau < 1.0 && self.full_tau_cooldown == 0;
            self.full_tau_cooldown = self.full_tau_cooldown.saturating_sub(1);
            let taus: &[f64] = if full_first { &[1.0, tau] } else { &[tau] };
            for (i, &t) in taus.iter().enumerate() {
                if i == 1 {
                    // The full exact curvature failed in front of the blend.
                    self.full_tau_cooldown = self.full_tau_backoff;
                    self.full_tau_backoff = (2 * self.full_tau_backoff).min(MAX_EXACT_IPM_PAUSE);
                }
                if i > 0 || t != tau {
                    self.fill_blend(t);
                }
                let model = blend_model!(self, problem);
                let solved = self.ipm.solve(&model, &mut self.step);
                counts.qp_iterations += self.step.iterations;
                if matches!(solved, Ok(QpOutcome::Solved)) {
                    counts.ipm_solves += 1;
                    counts.exact_curvature_steps += 1;
                    self.exact_ipm_backoff = 1;
                    if t == 1.0 {
                        self.full_tau_backoff = 1;
                    }
                    return Some(StepKind::ExactQp { tau: t });
                }
            }
            if self.traj.has_input_cross {
                self.exact_ipm_cooldown = self.exact_ipm_backoff;
                self.exact_ipm_backoff = (2 * self.exact_ipm_backoff).min(MAX_EXACT_IPM_PAUSE);
            }
        }
        let model = psd_model!(self, problem);
        let solved = self.ipm.solve(&model, &mut self.step);
        counts.qp_iterations += self.step.iterations;
        if matches!(solved, Ok(QpOutcome::Solved)) {
            counts.ipm_solves += 1;
            return Some(StepKind::Qp);
        }
        None
    }

    /// Computes the step's QP solution into `self.step` (the order of
    /// [`super::step`]); `psd_only` skips the exact-curvature steps.
    pub fn compute_step(
        &mut self,
        problem: &PlanningProblem,
        settings: &SqpSettings,
        flags: StepFlags,
        counts: &mut StepCounts,
        timings: &mut SqpTimings,
    ) -> std::result::Result<StepKind, StepFailure> {
        let tq = Instant::now();
        let mut blend_tau = None;
        if settings.bound_screening {
            let exact = settings.exact_curvature && self.traj.curvature_differs && !flags.psd_only;
            match self.bound_free_step(problem, exact) {
                Ok(Ok(kind)) => {
                    counts.bound_free_solves += 1;
                    counts.exact_curvature_steps += usize::from(kind.uses_exact_curvature());
                    timings.qp += tq.elapsed().as_secs_f64();
                    return Ok(kind);
                }
                Ok(Err(tau)) => blend_tau = tau,
                Err(e) => return Err(StepFailure::Failed(e.to_string())),
            }
        }
        // A nonlinear model's exact curvature in the interior-point method, unless paused.
        let exact_ipm = !self.traj.has_input_cross || self.exact_ipm_cooldown == 0;
        self.exact_ipm_cooldown = self.exact_ipm_cooldown.saturating_sub(1);
        if settings.riccati_ipm {
            if let Some(kind) = self.ipm_step(problem, blend_tau.filter(|_| flags.exact_qp_enabled && exact_ipm), counts) {
                timings.qp += tq.elapsed().as_secs_f64();
                return Ok(kind);
            }
        }
        counts.clarabel_solves += 1;
        // Clarabel's solutions come without an LQ's feedback.
        self.step.has_gains = false;
        let nv = self.horizon * self.nu;
        let condensed_ok = if settings.qp_form == QpForm::Condensed { nv <= MAX_CONDENSED_VARIABLES } else { nv <= MAX_EXACT_QP_VARIABLES };
        if let Some(tau) = blend_tau.filter(|_| flags.exact_qp_enabled && condensed_ok) {
            if self.exact_qp_step(problem, settings, counts) {
                counts.exact_curvature_steps += 1;
                timings.qp += tq.elapsed().as_secs_f64();
                return Ok(StepKind::ExactQp { tau });
            }
        }
        let model = psd_model!(self, problem);
        let solved = match &mut self.bounded {
            BoundedQp::Sparse(s) => s.solve(&model, &mut self.step),
            BoundedQp::Condensed(c) => c.solve(&model, &mut self.step),
        };
        timings.qp += tq.elapsed().as_secs_f64();
        match solved {
            Ok(QpOutcome::Solved) => {
                counts.qp_iterations += self.step.iterations;
                Ok(StepKind::Qp)
            }
            Ok(QpOutcome::Infeasible) => {
                counts.qp_iterations += self.step.iterations;
                Err(StepFailure::Infeasible)
            }
            Ok(QpOutcome::Failed(why)) => {
                counts.qp_iterations += self.step.iterations;
                Err(StepFailure::Failed(why))
            }
            Err(e) => Err(StepFailure::Failed(e.to_string())),
        }
    }
}

/// What the iteration allows the step computation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepFlags {
    /// Use the projected (PSD) model only.
    pub psd_only: bool,
    /// Exact-curvature QPs with active bounds are still allowed.
    pub exact_qp_enabled: bool,
}
