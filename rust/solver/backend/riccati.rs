//! The SQP step's QP *without* the control bounds, solved exactly by a
//! Riccati recursion in O(K (n_x + n_u)^3).
//!
//! Equality-constrained LQ problem (the QP model at the current iterate):
//! ```text
//! min  sum_{t=1..K} [ 1/2 dy_t^T H_t dy_t + g_t^T dy_t + dy_t^T N_t dv_t ] + sum_{t=0..K-1} v_t^T V v_t
//! s.t. y_{t+1} = A_t y_t + B_t v_t + c_t,  y_0 = x_0,   y_K = goal
//! ```
//! with dy = y - xbar, dv = v - ubar, c_t = xbar_{t+1} - A_t xbar_t - B_t ubar_t,
//! and the cross terms N_t of the model's C_t folded into stage form
//! ([`super::fold_cross`]).
//! The terminal constraint is dualised: for a multiplier lambda the problem is
//! an unconstrained LQ whose value function is
//! V_t(x) = 1/2 x^T S_t x + (s_t + Z_t lambda)^T x + const, so the rolled-out
//! state is affine in lambda, x_K = a_K + F_K lambda, and lambda solves
//! F_K lambda = goal - a_K (n_x x n_x).
//!
//! The QP is convex, so when this solution meets the control bounds it is the
//! solution of the bounded QP too (with zero bound multipliers); the solver
//! then skips the interior-point solve. Otherwise Clarabel solves the QP.
//! This backend reports a breakdown (`Failed`) when some Q_uu is not positive
//! definite (an indefinite model) or F_K is singular.

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim, Dyn, OMatrix, OVector, U2, U3, U4};

use super::{QpBackend, QpModel, QpOutcome, QpStep};
use crate::cost::Trajectory;
use crate::error::Result;
use crate::problem::PlanningProblem;

/// Extra per-stage control terms of an LQ solve: 1/2 v_t^T ruu_t v_t + ru_t^T v_t
/// (the interior-point method's barrier model of the control bounds).
#[derive(Default)]
pub(crate) struct StageExtra {
    pub ruu: Vec<DMatrix<f64>>,
    pub ru: Vec<DVector<f64>>,
}

impl StageExtra {
    pub fn new(nu: usize, horizon: usize) -> Self {
        Self { ruu: vec![DMatrix::zeros(nu, nu); horizon], ru: vec![DVector::zeros(nu); horizon] }
    }

    /// The Levenberg-Marquardt term mu/2 |v - u|^2 alone: ruu_t = mu I, ru_t = -mu u_t.
    pub fn set_damping(&mut self, mu: f64, u: &[f64]) {
        for (t, (ruu, ru)) in self.ruu.iter_mut().zip(&mut self.ru).enumerate() {
            let nu = ru.len();
            ruu.fill_with_identity();
            *ruu *= mu;
            for (r, ui) in ru.iter_mut().zip(&u[t * nu..(t + 1) * nu]) {
                *r = -mu * ui;
            }
        }
    }
}

/// The bound-free backend. A solve is three passes over its buffers (kept
/// between solves, so a solve allocates nothing per stage):
/// - [`Self::load`] copies the Jacobians and the node Hessians, folding the
///   cross blocks into stage form (N_t) when there are some;
/// - [`Self::factor`], the matrix pass: S_t, Z_t, the Cholesky factors of
///   Q_uu, the gains K_x, K_lambda and F_K (depends on the curvature and the
///   Jacobians only);
/// - [`Self::solve_factored`], the vector pass: offsets, s_t, k_0, the
///   forward rollout, lambda and the controls (depends on the gradients).
///
/// The interior-point method factors once per iteration and runs the vector
/// pass for its predictor, corrector and refinement.
///
/// The recursion works on blocks of n_x and n_u rows. For the dimensions of
/// the usual robots ((n_x, n_u) = (2, 2), (3, 2), (3, 3), (4, 2)) it runs on
/// fixed-size blocks, whose products the compiler unrolls (a 2 x 2 product
/// is a few instructions, against a loop over runtime sizes); other
/// dimensions take the same code on runtime-sized blocks.
pub(crate) struct RiccatiQp {
    core: Core,
    /// The damping's stage terms (a model with `damping > 0`).
    damped: StageExtra,
    /// The terminal target and residual when the goal has an angle.
    target: DVector<f64>,
    residual: DVector<f64>,
}

/// The recursion at one pair of block dimensions.
enum Core {
    Dynamic(Box<LqCore<Dyn, Dyn>>),
    S22(Box<LqCore<U2, U2>>),
    S32(Box<LqCore<U3, U2>>),
    S33(Box<LqCore<U3, U3>>),
    S42(Box<LqCore<U4, U2>>),
}

/// Runs `$body` on the core whatever its block dimensions.
macro_rules! with_core {
    ($self:expr, $c:ident => $body:expr) => {
        match &mut $self.core {
            Core::Dynamic($c) => $body,
            Core::S22($c) => $body,
            Core::S32($c) => $body,
            Core::S33($c) => $body,
            Core::S42($c) => $body,
        }
    };
}

impl RiccatiQp {
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        let core = match (nx, nu) {
            (2, 2) => Core::S22(Box::new(LqCore::new(U2, U2, horizon))),
            (3, 2) => Core::S32(Box::new(LqCore::new(U3, U2, horizon))),
            (3, 3) => Core::S33(Box::new(LqCore::new(U3, U3, horizon))),
            (4, 2) => Core::S42(Box::new(LqCore::new(U4, U2, horizon))),
            _ => Core::Dynamic(Box::new(LqCore::new(Dyn(nx), Dyn(nu), horizon))),
        };
        Self { core, damped: StageExtra::new(nu, horizon), target: DVector::zeros(nx), residual: DVector::zeros(nx) }
    }

    /// The same backend on runtime-sized blocks whatever the dimensions (the
    /// fixed-size cores are checked against it).
    #[cfg(test)]
    pub fn new_dynamic(nx: usize, nu: usize, horizon: usize) -> Self {
        Self {
            core: Core::Dynamic(Box::new(LqCore::new(Dyn(nx), Dyn(nu), horizon))),
            damped: StageExtra::new(nu, horizon),
            target: DVector::zeros(nx),
            residual: DVector::zeros(nx),
        }
    }

    /// The model's LQ solve (its cross blocks folded), with `extra` stage
    /// terms; the terminal multiplier, or `None` on a breakdown.
    pub(super) fn solve_model(&mut self, model: &QpModel<'_>, extra: Option<&StageExtra>, controls: &mut [f64]) -> Option<DVector<f64>> {
        self.load(model.traj, model.hess, model.cross, model.input_cross);
        if !self.factor(model.problem, model.traj, extra) {
            return None;
        }
        self.solve_factored(model.problem, model.traj, extra, model.u, None, controls)
    }

    /// Copies `traj`'s Jacobians and the node Hessians `hess` (index t-1 for
    /// node t), with the cross blocks `cross` folded in through the
    /// Jacobians ([`super::fold_cross`]). [`Self::factor`] and
    /// [`Self::solve_factored`] use these Jacobians.
    pub(super) fn load(
        &mut self,
        traj: &Trajectory,
        hess: &[DMatrix<f64>],
        cross: Option<&[DMatrix<f64>]>,
        input_cross: Option<&[DMatrix<f64>]>,
    ) {
        with_core!(self, c => c.load(traj, hess, cross, input_cross))
    }

    /// The matrix pass (backward S_t, Z_t, gains; forward F_t) with the loaded
    /// Hessians and Jacobians and `extra`'s control curvature, over `traj`'s
    /// horizon. False on a breakdown: some Q_uu not positive definite
    /// (possible only with an indefinite model: the reduced problem is then
    /// not convex), or a singular F_K (the goal is not reachable through the
    /// linearised dynamics without the bounds either; Clarabel then decides).
    pub(super) fn factor(&mut self, problem: &PlanningProblem, traj: &Trajectory, extra: Option<&StageExtra>) -> bool {
        with_core!(self, c => c.factor(problem, traj.horizon(), extra))
    }

    /// The vector pass on the last [`Self::factor`]: the controls (into
    /// `controls`) and the terminal multiplier of the bound-free LQ with
    /// `traj`'s stage gradients and states, linearisation controls `u`,
    /// `extra`'s control gradients, and the terminal target `target` (the
    /// problem's goal when `None`); `None` when the result is not finite.
    pub(super) fn solve_factored(
        &mut self,
        problem: &PlanningProblem,
        traj: &Trajectory,
        extra: Option<&StageExtra>,
        u: &[f64],
        target: Option<&DVector<f64>>,
        controls: &mut [f64],
    ) -> Option<DVector<f64>> {
        let target = match target {
            Some(t) => t,
            None if problem.angles().iter().any(|&i| problem.goal_mask()[i]) => {
                // The goal's angles taken nearest the trajectory's terminal heading.
                let xk = traj.terminal();
                self.target.copy_from(xk);
                problem.goal_residual(xk.as_slice(), self.residual.as_mut_slice());
                self.target += &self.residual;
                &self.target
            }
            None => problem.goal(),
        };
        with_core!(self, c => c.solve_factored(traj, extra, u, target, controls))
    }

    /// The last [`Self::factor`]'s state gains K_x (stage t's n_u x n_x
    /// block, column-major, at `t n_u n_x` of `out`).
    pub(super) fn export_gains(&mut self, out: &mut [f64]) {
        with_core!(self, c => c.export_gains(out))
    }
}

impl QpBackend for RiccatiQp {
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome> {
        let lambda = if model.damping > 0.0 {
            // mu/2 |v - u|^2 as extra stage terms: mu I, -mu u_t.
            let mut extra = std::mem::take(&mut self.damped);
            extra.set_damping(model.damping, model.u);
            let lambda = self.solve_model(model, Some(&extra), &mut step.controls);
            self.damped = extra;
            lambda
        } else {
            self.solve_model(model, None, &mut step.controls)
        };
        match lambda {
            Some(lambda) => {
                step.terminal_multiplier.copy_from_slice(lambda.as_slice());
                step.bound_duals.iter_mut().for_each(|z| *z = 0.0);
                step.iterations = 0;
                self.export_gains(&mut step.gains);
                step.has_gains = true;
                Ok(QpOutcome::Solved)
            }
            None => Ok(QpOutcome::Failed("Riccati recursion broke down (indefinite Q_uu or singular F_K)".into())),
        }
    }
}

/// The allocations of an LQ with state blocks of dimension `X` and control
/// blocks of dimension `U`.
pub(crate) trait LqAllocator<X: Dim, U: Dim>:
    Allocator<X, X> + Allocator<X, U> + Allocator<U, X> + Allocator<U, U> + Allocator<X> + Allocator<U>
{
}

impl<X: Dim, U: Dim, A> LqAllocator<X, U> for A where
    A: Allocator<X, X> + Allocator<X, U> + Allocator<U, X> + Allocator<U, U> + Allocator<X> + Allocator<U>
{
}

/// The recursion's buffers at block dimensions (X, U).
struct LqCore<X: Dim, U: Dim>
where
    DefaultAllocator: LqAllocator<X, U>,
{
    /// A_t, B_t (from the last `load`).
    a: Vec<OMatrix<f64, X, X>>,
    b: Vec<OMatrix<f64, X, U>>,
    /// Node Hessians (index t-1 for node t), the cross blocks folded in.
    hess: Vec<OMatrix<f64, X, X>>,
    /// N_t (index t), valid when `has_n`.
    n: Vec<OMatrix<f64, X, U>>,
    has_n: bool,
    /// Dynamic copies for `fold_cross` (used only with cross blocks).
    fold_hess: Vec<DMatrix<f64>>,
    fold_n: Vec<DMatrix<f64>>,
    /// S_{t+1}, used at stage t.
    s_next: Vec<OMatrix<f64, X, X>>,
    /// Lower Cholesky factor of Q_uu at stage t.
    chol: Vec<OMatrix<f64, U, U>>,
    /// Q_ux at stage t (N_t^T included).
    qux: Vec<OMatrix<f64, U, X>>,
    gain_x: Vec<OMatrix<f64, U, X>>,
    gain_l: Vec<OMatrix<f64, U, X>>,
    /// The control's lambda part K_x F_t + K_lambda at stage t.
    vf: Vec<OMatrix<f64, U, X>>,
    /// LU factors of F_K with partial pivoting (from the last `factor`) and its row order.
    f_lu: OMatrix<f64, X, X>,
    f_perm: Vec<usize>,
    f_ok: bool,
    /// The components the goal leaves free (from the last `factor`): their
    /// rows of F_K are replaced by identity rows and their right-hand sides
    /// by 0, so lambda is 0 there and the rest solves F_K[G, G] lambda_G = r_G.
    free: Vec<usize>,
    gain_0: Vec<OVector<f64, U>>,
    offsets: Vec<OVector<f64, X>>,
    // Scratch.
    r2: OMatrix<f64, U, U>,
    s_mat: OMatrix<f64, X, X>,
    z_mat: OMatrix<f64, X, X>,
    sb: OMatrix<f64, X, U>,
    xx: OMatrix<f64, X, X>,
    xx2: OMatrix<f64, X, X>,
    f_t: OMatrix<f64, X, X>,
    f_t2: OMatrix<f64, X, X>,
    s_vec: OVector<f64, X>,
    s_vec2: OVector<f64, X>,
    lin: OVector<f64, X>,
    qu: OVector<f64, U>,
    a_t: OVector<f64, X>,
    a_t2: OVector<f64, X>,
    x_t: OVector<f64, X>,
    ut: OVector<f64, U>,
}

/// Copies a runtime-sized matrix into a block of the same shape (both column-major).
fn copy_in<R: Dim, C: Dim>(out: &mut OMatrix<f64, R, C>, src: &DMatrix<f64>)
where
    DefaultAllocator: Allocator<R, C>,
{
    out.as_mut_slice().copy_from_slice(src.as_slice());
}

/// out += src (a runtime-sized matrix of the same shape).
fn add_in<R: Dim, C: Dim>(out: &mut OMatrix<f64, R, C>, src: &[f64])
where
    DefaultAllocator: Allocator<R, C>,
{
    for (o, s) in out.as_mut_slice().iter_mut().zip(src) {
        *o += s;
    }
}

impl<X: Dim, U: Dim> LqCore<X, U>
where
    DefaultAllocator: LqAllocator<X, U>,
{
    fn new(x: X, u: U, horizon: usize) -> Self {
        let xx = || OMatrix::<f64, X, X>::zeros_generic(x, x);
        let xu = || OMatrix::<f64, X, U>::zeros_generic(x, u);
        let ux = || OMatrix::<f64, U, X>::zeros_generic(u, x);
        let (nx, nu) = (x.value(), u.value());
        Self {
            a: vec![xx(); horizon],
            b: vec![xu(); horizon],
            hess: vec![xx(); horizon],
            n: vec![xu(); horizon],
            has_n: false,
            fold_hess: vec![DMatrix::zeros(nx, nx); horizon],
            fold_n: vec![DMatrix::zeros(nx, nu); horizon],
            s_next: vec![xx(); horizon],
            chol: vec![OMatrix::<f64, U, U>::zeros_generic(u, u); horizon],
            qux: vec![ux(); horizon],
            gain_x: vec![ux(); horizon],
            gain_l: vec![ux(); horizon],
            vf: vec![ux(); horizon],
            f_lu: xx(),
            f_perm: (0..nx).collect(),
            free: Vec::with_capacity(nx),
            f_ok: false,
            gain_0: vec![OVector::<f64, U>::zeros_generic(u, nalgebra::U1); horizon],
            offsets: vec![OVector::<f64, X>::zeros_generic(x, nalgebra::U1); horizon],
            r2: OMatrix::<f64, U, U>::zeros_generic(u, u),
            s_mat: xx(),
            z_mat: xx(),
            sb: xu(),
            xx: xx(),
            xx2: xx(),
            f_t: xx(),
            f_t2: xx(),
            s_vec: OVector::<f64, X>::zeros_generic(x, nalgebra::U1),
            s_vec2: OVector::<f64, X>::zeros_generic(x, nalgebra::U1),
            lin: OVector::<f64, X>::zeros_generic(x, nalgebra::U1),
            qu: OVector::<f64, U>::zeros_generic(u, nalgebra::U1),
            a_t: OVector::<f64, X>::zeros_generic(x, nalgebra::U1),
            a_t2: OVector::<f64, X>::zeros_generic(x, nalgebra::U1),
            x_t: OVector::<f64, X>::zeros_generic(x, nalgebra::U1),
            ut: OVector::<f64, U>::zeros_generic(u, nalgebra::U1),
        }
    }

    fn load(&mut self, traj: &Trajectory, hess: &[DMatrix<f64>], cross: Option<&[DMatrix<f64>]>, input_cross: Option<&[DMatrix<f64>]>) {
        for t in 0..traj.horizon() {
            copy_in(&mut self.a[t], &traj.a[t]);
            copy_in(&mut self.b[t], &traj.b[t]);
        }
        match cross {
            Some(cross) => {
                super::fold_cross(traj, hess, cross, &mut self.fold_hess, &mut self.fold_n);
                for t in 0..hess.len() {
                    copy_in(&mut self.hess[t], &self.fold_hess[t]);
                    copy_in(&mut self.n[t], &self.fold_n[t]);
                }
            }
            None => {
                for (h, src) in self.hess.iter_mut().zip(hess) {
                    copy_in(h, src);
                }
                if input_cross.is_some() {
                    self.n.iter_mut().for_each(|n| n.fill(0.0));
                }
            }
        }
        // The dynamics' curvature between x_t and u_t joins N_t (x_0 is fixed: N_0 stays 0).
        if let Some(p) = input_cross {
            for (n, pt) in self.n.iter_mut().zip(p).take(traj.horizon()).skip(1) {
                add_in(n, pt.as_slice());
            }
        }
        self.has_n = cross.is_some() || input_cross.is_some();
    }

    fn factor(&mut self, problem: &PlanningProblem, k: usize, extra: Option<&StageExtra>) -> bool {
        let r = problem.control_weight();
        // Smallest pivot accepted: a fraction of the control weight's smallest diagonal.
        let pivot_floor = 1e-10 * 2.0 * r.diagonal().iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
        copy_in(&mut self.r2, r);
        self.r2 *= 2.0;
        self.s_mat.copy_from(&self.hess[k - 1]);
        self.z_mat.fill_with_identity();
        for t in (0..k).rev() {
            let (a, b) = (&self.a[t], &self.b[t]);
            self.s_next[t].copy_from(&self.s_mat);
            self.sb.gemm(1.0, &self.s_mat, b, 0.0);
            let quu = &mut self.chol[t];
            quu.copy_from(&self.r2);
            quu.gemm_tr(1.0, b, &self.sb, 1.0);
            if let Some(e) = extra {
                add_in(quu, e.ruu[t].as_slice());
            }
            let qux = &mut self.qux[t];
            qux.gemm_tr(1.0, &self.sb, a, 0.0);
            if self.has_n && t > 0 {
                *qux += self.n[t].transpose();
            }
            // Positive definite by a margin (relative to the control weight), so
            // an indefinite model cannot slip through on round-off.
            if !cholesky_in_place(quu, pivot_floor) {
                return false;
            }
            self.gain_x[t].copy_from(qux);
            neg_chol_solve(&self.chol[t], &mut self.gain_x[t]);
            self.gain_l[t].gemm_tr(1.0, b, &self.z_mat, 0.0);
            neg_chol_solve(&self.chol[t], &mut self.gain_l[t]);
            if t > 0 {
                // S_t = H_t + A^T S A + Q_ux^T K_x, Z_t = A^T Z + Q_ux^T K_lambda.
                self.xx.gemm(1.0, &self.s_mat, a, 0.0);
                self.xx2.copy_from(&self.hess[t - 1]);
                self.xx2.gemm_tr(1.0, a, &self.xx, 1.0);
                self.xx2.gemm_tr(1.0, &self.qux[t], &self.gain_x[t], 1.0);
                // Symmetrised against round-off.
                let nx = self.xx2.nrows();
                for i in 0..nx {
                    for j in 0..i {
                        let v = 0.5 * (self.xx2[(i, j)] + self.xx2[(j, i)]);
                        self.xx2[(i, j)] = v;
                        self.xx2[(j, i)] = v;
                    }
                }
                std::mem::swap(&mut self.s_mat, &mut self.xx2);
                self.xx.gemm_tr(1.0, a, &self.z_mat, 0.0);
                self.xx.gemm_tr(1.0, &self.qux[t], &self.gain_l[t], 1.0);
                std::mem::swap(&mut self.z_mat, &mut self.xx);
            }
        }
        // F_{t+1} = A F_t + B (K_x F_t + K_lambda), F_0 = 0.
        self.f_t.fill(0.0);
        for t in 0..k {
            self.vf[t].copy_from(&self.gain_l[t]);
            self.vf[t].gemm(1.0, &self.gain_x[t], &self.f_t, 1.0);
            self.f_t2.gemm(1.0, &self.a[t], &self.f_t, 0.0);
            self.f_t2.gemm(1.0, &self.b[t], &self.vf[t], 1.0);
            std::mem::swap(&mut self.f_t, &mut self.f_t2);
        }
        self.f_lu.copy_from(&self.f_t);
        self.free.clear();
        self.free.extend(problem.goal_mask().iter().enumerate().filter(|(_, &c)| !c).map(|(i, _)| i));
        for &i in &self.free {
            for j in 0..self.f_lu.ncols() {
                self.f_lu[(i, j)] = if i == j { 1.0 } else { 0.0 };
            }
        }
        self.f_ok = lu_in_place(&mut self.f_lu, &mut self.f_perm);
        self.f_ok
    }

    fn export_gains(&self, out: &mut [f64]) {
        let block = self.gain_x.first().map_or(0, |g| g.len());
        for (o, g) in out.chunks_exact_mut(block.max(1)).zip(&self.gain_x) {
            o.copy_from_slice(g.as_slice());
        }
    }

    fn solve_factored(
        &mut self,
        traj: &Trajectory,
        extra: Option<&StageExtra>,
        u: &[f64],
        target: &DVector<f64>,
        controls: &mut [f64],
    ) -> Option<DVector<f64>> {
        let nu = self.ut.nrows();
        let k = traj.horizon();
        for t in 0..k {
            self.ut.as_mut_slice().copy_from_slice(&u[t * nu..(t + 1) * nu]);
            self.x_t.as_mut_slice().copy_from_slice(traj.states[t].as_slice());
            let ct = &mut self.offsets[t];
            ct.as_mut_slice().copy_from_slice(traj.states[t + 1].as_slice());
            ct.gemv(-1.0, &self.a[t], &self.x_t, 1.0);
            ct.gemv(-1.0, &self.b[t], &self.ut, 1.0);
        }
        // s_K = g_K - H_K x_K.
        self.s_vec.as_mut_slice().copy_from_slice(traj.stage_grad[k - 1].as_slice());
        self.x_t.as_mut_slice().copy_from_slice(traj.states[k].as_slice());
        self.s_vec.gemv(-1.0, &self.hess[k - 1], &self.x_t, 1.0);
        for t in (0..k).rev() {
            let (a, b) = (&self.a[t], &self.b[t]);
            // lin = S_{t+1} c_t + s_{t+1}; q_u = B^T lin + ru_t (- N_t^T x_t).
            self.lin.copy_from(&self.s_vec);
            self.lin.gemv(1.0, &self.s_next[t], &self.offsets[t], 1.0);
            self.qu.gemv_tr(1.0, b, &self.lin, 0.0);
            if let Some(e) = extra {
                add_in(&mut self.qu, e.ru[t].as_slice());
            }
            if traj.has_input_grad {
                // The belief term's gradient in u_t through A_t (a spread that follows the iterate).
                add_in(&mut self.qu, traj.input_grad[t].as_slice());
            }
            let with_n = self.has_n && t > 0;
            self.x_t.as_mut_slice().copy_from_slice(traj.states[t].as_slice());
            if with_n {
                self.qu.gemv_tr(-1.0, &self.n[t], &self.x_t, 1.0);
            }
            let k0 = &mut self.gain_0[t];
            k0.copy_from(&self.qu);
            neg_chol_solve(&self.chol[t], k0);
            if t > 0 {
                // s_t = g_t - H_t x_t (- N_t u_t) + A^T lin + Q_ux^T k_0.
                self.s_vec2.as_mut_slice().copy_from_slice(traj.stage_grad[t - 1].as_slice());
                self.s_vec2.gemv(-1.0, &self.hess[t - 1], &self.x_t, 1.0);
                if with_n {
                    self.ut.as_mut_slice().copy_from_slice(&u[t * nu..(t + 1) * nu]);
                    self.s_vec2.gemv(-1.0, &self.n[t], &self.ut, 1.0);
                }
                self.s_vec2.gemv_tr(1.0, a, &self.lin, 1.0);
                self.s_vec2.gemv_tr(1.0, &self.qux[t], &self.gain_0[t], 1.0);
                std::mem::swap(&mut self.s_vec, &mut self.s_vec2);
            }
        }
        // Forward: a_{t+1} = A a_t + B (K_x a_t + k_0) + c_t; v_t = (K_x a_t + k_0) + vf_t lambda.
        self.a_t.as_mut_slice().copy_from_slice(traj.states[0].as_slice());
        for t in 0..k {
            self.ut.copy_from(&self.gain_0[t]);
            self.ut.gemv(1.0, &self.gain_x[t], &self.a_t, 1.0);
            controls[t * nu..(t + 1) * nu].copy_from_slice(self.ut.as_slice());
            self.a_t2.copy_from(&self.offsets[t]);
            self.a_t2.gemv(1.0, &self.a[t], &self.a_t, 1.0);
            self.a_t2.gemv(1.0, &self.b[t], &self.ut, 1.0);
            std::mem::swap(&mut self.a_t, &mut self.a_t2);
        }
        // rhs = target - a_K, in place of a_t2.
        for (r, (g, a)) in self.a_t2.as_mut_slice().iter_mut().zip(target.iter().zip(self.a_t.iter())) {
            *r = g - a;
        }
        for &i in &self.free {
            self.a_t2[i] = 0.0;
        }
        if !self.f_ok {
            return None;
        }
        let lambda = &mut self.s_vec;
        lu_solve(&self.f_lu, &self.f_perm, &self.a_t2, lambda);
        if lambda.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let lambda = &self.s_vec;
        for t in 0..k {
            self.ut.gemv(1.0, &self.vf[t], lambda, 0.0);
            for (c, d) in controls[t * nu..(t + 1) * nu].iter_mut().zip(self.ut.iter()) {
                *c += d;
            }
        }
        if controls.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(DVector::from_column_slice(lambda.as_slice()))
    }
}

/// In-place LU factorisation with partial pivoting of the small square `m`
/// (L below the diagonal, unit diagonal implied; U on and above), the row
/// order into `perm`; false when a pivot is zero or not finite (singular).
fn lu_in_place<D: Dim>(m: &mut OMatrix<f64, D, D>, perm: &mut [usize]) -> bool
where
    DefaultAllocator: Allocator<D, D>,
{
    let n = m.nrows();
    for (i, p) in perm.iter_mut().enumerate() {
        *p = i;
    }
    for j in 0..n {
        let mut best = j;
        for i in j + 1..n {
            if m[(i, j)].abs() > m[(best, j)].abs() {
                best = i;
            }
        }
        let pivot = m[(best, j)];
        if pivot == 0.0 || !pivot.is_finite() {
            return false;
        }
        if best != j {
            m.swap_rows(best, j);
            perm.swap(best, j);
        }
        for i in j + 1..n {
            let f = m[(i, j)] / pivot;
            m[(i, j)] = f;
            for c in j + 1..n {
                let v = m[(j, c)];
                m[(i, c)] -= f * v;
            }
        }
    }
    true
}

/// x = M^{-1} b from [`lu_in_place`]'s factors and row order.
fn lu_solve<D: Dim>(lu: &OMatrix<f64, D, D>, perm: &[usize], b: &OVector<f64, D>, x: &mut OVector<f64, D>)
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let n = lu.nrows();
    for i in 0..n {
        let mut v = b[perm[i]];
        for k in 0..i {
            v -= lu[(i, k)] * x[k];
        }
        x[i] = v;
    }
    for i in (0..n).rev() {
        let mut v = x[i];
        for k in i + 1..n {
            v -= lu[(i, k)] * x[k];
        }
        x[i] = v / lu[(i, i)];
    }
}

/// In-place Cholesky factorisation of the small SPD matrix `m` (its lower
/// triangle becomes L, the upper is zeroed); false when a pivot's square is
/// below `pivot_floor` (not positive definite by that margin) or not finite.
fn cholesky_in_place<D: Dim>(m: &mut OMatrix<f64, D, D>, pivot_floor: f64) -> bool
where
    DefaultAllocator: Allocator<D, D>,
{
    let n = m.nrows();
    for j in 0..n {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= m[(j, k)] * m[(j, k)];
        }
        if !(d >= pivot_floor) || !d.is_finite() {
            return false;
        }
        let l = d.sqrt();
        m[(j, j)] = l;
        for i in j + 1..n {
            let mut v = m[(i, j)];
            for k in 0..j {
                v -= m[(i, k)] * m[(j, k)];
            }
            m[(i, j)] = v / l;
        }
        for i in 0..j {
            m[(i, j)] = 0.0;
        }
    }
    true
}

/// x <- -(L L^T)^{-1} x for every column of `x`.
fn neg_chol_solve<D: Dim, C: Dim>(l: &OMatrix<f64, D, D>, x: &mut OMatrix<f64, D, C>)
where
    DefaultAllocator: Allocator<D, D> + Allocator<D, C>,
{
    let n = l.nrows();
    for c in 0..x.ncols() {
        for i in 0..n {
            let mut v = x[(i, c)];
            for k in 0..i {
                v -= l[(i, k)] * x[(k, c)];
            }
            x[(i, c)] = v / l[(i, i)];
        }
        for i in (0..n).rev() {
            let mut v = x[(i, c)];
            for k in i + 1..n {
                v -= l[(k, i)] * x[(k, c)];
            }
            x[(i, c)] = v / l[(i, i)];
        }
        for i in 0..n {
            x[(i, c)] = -x[(i, c)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    fn random(rng: &mut SmallRng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
    }

    /// Random Jacobians near the identity, a PSD node Hessian and a gradient at stage t.
    fn random_stage(rng: &mut SmallRng, traj: &mut Trajectory, t: usize) {
        let (nx, nu) = (traj.a[t].nrows(), traj.b[t].ncols());
        traj.a[t] = DMatrix::identity(nx, nx) + 0.3 * random(rng, nx, nx);
        traj.b[t] = DMatrix::identity(nx, nu) + 0.3 * random(rng, nx, nu);
        let l = random(rng, nx, nx);
        traj.stage_hess[t] = &l * l.transpose();
        traj.stage_grad[t] = random(rng, nx, 1).column(0).into_owned();
    }

    /// The Riccati step against the dense KKT system of the same
    /// equality-constrained QP (condensed by forward substitution), without
    /// and with cross blocks between consecutive states.
    #[test]
    fn matches_a_dense_kkt_solve() {
        let problem = PlanningProblem::light_dark().unwrap();
        let (nx, nu, k) = (2, 2, 6);
        for seed in 0..10u64 {
            let with_cross = seed >= 5;
            let mut rng = SmallRng::seed_from_u64(seed);
            let mut traj = Trajectory::new(nx, nu, k);
            for t in 0..k {
                random_stage(&mut rng, &mut traj, t);
                if with_cross && t >= 1 {
                    // A segment-like PSD block on (y_{t-1}, y_t): (1-s, s)(1-s, s)^T (x) L L^T.
                    let l = random(&mut rng, nx, nx);
                    let h = &l * l.transpose();
                    let s = 0.3;
                    traj.stage_hess[t - 1] += (s * s) * &h;
                    traj.stage_hess[t] += ((1.0 - s) * (1.0 - s)) * &h;
                    traj.stage_cross[t] = (s * (1.0 - s)) * &h;
                }
            }
            for t in 0..=k {
                traj.states[t] = random(&mut rng, nx, 1).column(0).into_owned();
            }
            let u: Vec<f64> = (0..k * nu).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut controls = vec![0.0; k * nu];
            let mut qp = RiccatiQp::new(nx, nu, k);
            qp.load(&traj, &traj.stage_hess, with_cross.then_some(&traj.stage_cross[..]), None);
            assert!(qp.factor(&problem, &traj, None));
            let lambda = qp.solve_factored(&problem, &traj, None, &u, None, &mut controls).unwrap();

            // Y = Y_aff + M v over y_1..y_K; the block-tridiagonal Hessian H.
            let nv = k * nu;
            let ny = k * nx;
            let mut y_aff = DVector::<f64>::zeros(ny);
            let mut m = DMatrix::<f64>::zeros(ny, nv);
            let mut prev = traj.states[0].clone();
            let mut mprev = DMatrix::<f64>::zeros(nx, nv);
            for t in 0..k {
                let ut = DVector::from_column_slice(&u[t * nu..(t + 1) * nu]);
                let c = &traj.states[t + 1] - &traj.a[t] * &traj.states[t] - &traj.b[t] * ut;
                let y = &traj.a[t] * &prev + c;
                let mut mt = &traj.a[t] * &mprev;
                mt.view_mut((0, t * nu), (nx, nu)).copy_from(&traj.b[t]);
                y_aff.rows_mut(t * nx, nx).copy_from(&y);
                m.view_mut((t * nx, 0), (nx, nv)).copy_from(&mt);
                prev = y;
                mprev = mt;
            }
            let mut hbig = DMatrix::<f64>::zeros(ny, ny);
            let mut xbar = DVector::<f64>::zeros(ny);
            let mut g = DVector::<f64>::zeros(ny);
            for t in 1..=k {
                hbig.view_mut(((t - 1) * nx, (t - 1) * nx), (nx, nx)).copy_from(&traj.stage_hess[t - 1]);
                if t >= 2 {
                    let c = &traj.stage_cross[t - 1];
                    hbig.view_mut(((t - 2) * nx, (t - 1) * nx), (nx, nx)).copy_from(c);
                    hbig.view_mut(((t - 1) * nx, (t - 2) * nx), (nx, nx)).copy_from(&c.transpose());
                }
                xbar.rows_mut((t - 1) * nx, nx).copy_from(&traj.states[t]);
                g.rows_mut((t - 1) * nx, nx).copy_from(&traj.stage_grad[t - 1]);
            }
            let p = m.transpose() * &hbig * &m + DMatrix::<f64>::identity(nv, nv) * (2.0 * 0.065);
            let q = m.transpose() * (&hbig * (&y_aff - &xbar) + &g);
            let term = m.rows((k - 1) * nx, nx).into_owned();
            let mut kkt = DMatrix::<f64>::zeros(nv + nx, nv + nx);
            kkt.view_mut((0, 0), (nv, nv)).copy_from(&p);
            kkt.view_mut((0, nv), (nv, nx)).copy_from(&term.transpose());
            kkt.view_mut((nv, 0), (nx, nv)).copy_from(&term);
            let mut rhs = DVector::<f64>::zeros(nv + nx);
            rhs.rows_mut(0, nv).copy_from(&(-q));
            rhs.rows_mut(nv, nx).copy_from(&(problem.goal() - y_aff.rows((k - 1) * nx, nx)));
            let sol = kkt.lu().solve(&rhs).unwrap();
            for j in 0..nv {
                assert!((controls[j] - sol[j]).abs() < 1e-9 * (1.0 + sol[j].abs()), "seed {seed} v[{j}]: {} vs {}", controls[j], sol[j]);
            }
            for i in 0..nx {
                assert!((lambda[i] - sol[nv + i]).abs() < 1e-8 * (1.0 + sol[nv + i].abs()), "seed {seed} lambda[{i}]");
            }
        }
    }

    /// The fixed-size core gives the runtime-sized core's answer (the same
    /// operations in the same order), with and without cross blocks and extra terms.
    #[test]
    fn fixed_size_core_matches_the_runtime_sized_one() {
        let problem = PlanningProblem::light_dark().unwrap();
        let (nx, nu, k) = (2, 2, 7);
        for seed in 0..6u64 {
            let mut rng = SmallRng::seed_from_u64(100 + seed);
            let mut traj = Trajectory::new(nx, nu, k);
            for t in 0..k {
                random_stage(&mut rng, &mut traj, t);
                if seed % 2 == 1 && t >= 1 {
                    traj.stage_cross[t] = 0.1 * random(&mut rng, nx, nx);
                }
            }
            for t in 0..=k {
                traj.states[t] = random(&mut rng, nx, 1).column(0).into_owned();
            }
            let extra = StageExtra {
                ruu: (0..k).map(|_| DMatrix::identity(nu, nu) * rng.random_range(0.0..2.0)).collect(),
                ru: (0..k).map(|_| random(&mut rng, nu, 1).column(0).into_owned()).collect(),
            };
            let u: Vec<f64> = (0..k * nu).map(|_| rng.random_range(-1.0..1.0)).collect();
            let cross = (seed % 2 == 1).then_some(&traj.stage_cross[..]);
            let with_extra = seed >= 2;
            let mut out = Vec::new();
            for mut qp in [RiccatiQp::new(nx, nu, k), RiccatiQp::new_dynamic(nx, nu, k)] {
                assert!(matches!(qp.core, Core::S22(_)) == out.is_empty());
                qp.load(&traj, &traj.stage_hess, cross, None);
                let e = with_extra.then_some(&extra);
                assert!(qp.factor(&problem, &traj, e));
                let mut controls = vec![0.0; k * nu];
                let lambda = qp.solve_factored(&problem, &traj, e, &u, None, &mut controls).unwrap();
                out.push((controls, lambda));
            }
            for (a, b) in out[0].0.iter().zip(&out[1].0) {
                assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "seed {seed}: {a} vs {b}");
            }
            assert!((&out[0].1 - &out[1].1).amax() <= 1e-10 * (1.0 + out[1].1.amax()));
        }
    }

    #[test]
    fn reports_an_indefinite_model() {
        let problem = PlanningProblem::light_dark().unwrap();
        let (nx, nu, k) = (2, 2, 3);
        let mut traj = Trajectory::new(nx, nu, k);
        for t in 0..k {
            traj.a[t] = DMatrix::identity(nx, nx);
            traj.b[t] = DMatrix::identity(nx, nu);
            traj.stage_hess[t] = DMatrix::identity(nx, nx) * -10.0;
        }
        let mut qp = RiccatiQp::new(nx, nu, k);
        qp.load(&traj, &traj.stage_hess, None, None);
        assert!(!qp.factor(&problem, &traj, None));
    }
}
