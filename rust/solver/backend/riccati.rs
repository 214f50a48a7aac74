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

use nalgebra::{DMatrix, DVector};

use super::{QpBackend, QpModel, QpOutcome, QpStep};
use crate::cost::Trajectory;
use crate::error::Result;
use crate::problem::PlanningProblem;

/// Extra per-stage control terms of an LQ solve: 1/2 v_t^T ruu_t v_t + ru_t^T v_t
/// (the interior-point method's barrier model of the control bounds).
pub(crate) struct StageExtra {
    pub ruu: Vec<DMatrix<f64>>,
    pub ru: Vec<DVector<f64>>,
}

/// The bound-free backend. A solve is three passes over its buffers (kept
/// between solves, so a solve allocates nothing per stage):
/// - [`Self::load`] copies the node Hessians, folding the cross blocks into
///   stage form (N_t) when there are some;
/// - [`Self::factor`], the matrix pass: S_t, Z_t, the Cholesky factors of
///   Q_uu, the gains K_x, K_lambda and F_K (depends on the curvature and the
///   Jacobians only);
/// - [`Self::solve_factored`], the vector pass: offsets, s_t, k_0, the
///   forward rollout, lambda and the controls (depends on the gradients).
///
/// The interior-point method factors once per iteration and runs the vector
/// pass for its predictor, corrector and refinement.
pub(crate) struct RiccatiQp {
    nx: usize,
    nu: usize,
    /// Node Hessians (index t-1 for node t), the cross blocks folded in.
    hess: Vec<DMatrix<f64>>,
    /// N_t (index t), valid when `has_n`.
    n: Vec<DMatrix<f64>>,
    has_n: bool,
    /// S_{t+1}, used at stage t.
    s_next: Vec<DMatrix<f64>>,
    /// Lower Cholesky factor of Q_uu at stage t.
    chol: Vec<DMatrix<f64>>,
    /// Q_ux at stage t (N_t^T included).
    qux: Vec<DMatrix<f64>>,
    gain_x: Vec<DMatrix<f64>>,
    gain_l: Vec<DMatrix<f64>>,
    /// The control's lambda part K_x F_t + K_lambda at stage t.
    vf: Vec<DMatrix<f64>>,
    /// LU factors of F_K (from the last `factor`).
    f_lu: Option<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>,
    gain_0: Vec<DVector<f64>>,
    offsets: Vec<DVector<f64>>,
    // Scratch.
    s_mat: DMatrix<f64>,
    z_mat: DMatrix<f64>,
    sb: DMatrix<f64>,
    xx: DMatrix<f64>,
    xx2: DMatrix<f64>,
    f_t: DMatrix<f64>,
    f_t2: DMatrix<f64>,
    s_vec: DVector<f64>,
    s_vec2: DVector<f64>,
    lin: DVector<f64>,
    qu: DVector<f64>,
    a_t: DVector<f64>,
    a_t2: DVector<f64>,
    ut: DVector<f64>,
}

impl RiccatiQp {
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        let m = |r, c| vec![DMatrix::zeros(r, c); horizon];
        Self {
            nx,
            nu,
            hess: m(nx, nx),
            n: m(nx, nu),
            has_n: false,
            s_next: m(nx, nx),
            chol: m(nu, nu),
            qux: m(nu, nx),
            gain_x: m(nu, nx),
            gain_l: m(nu, nx),
            vf: m(nu, nx),
            f_lu: None,
            gain_0: vec![DVector::zeros(nu); horizon],
            offsets: vec![DVector::zeros(nx); horizon],
            s_mat: DMatrix::zeros(nx, nx),
            z_mat: DMatrix::zeros(nx, nx),
            sb: DMatrix::zeros(nx, nu),
            xx: DMatrix::zeros(nx, nx),
            xx2: DMatrix::zeros(nx, nx),
            f_t: DMatrix::zeros(nx, nx),
            f_t2: DMatrix::zeros(nx, nx),
            s_vec: DVector::zeros(nx),
            s_vec2: DVector::zeros(nx),
            lin: DVector::zeros(nx),
            qu: DVector::zeros(nu),
            a_t: DVector::zeros(nx),
            a_t2: DVector::zeros(nx),
            ut: DVector::zeros(nu),
        }
    }
}

impl QpBackend for RiccatiQp {
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome> {
        let lambda = self.solve_model(model, None, &mut step.controls);
        match lambda {
            Some(lambda) => {
                step.terminal_multiplier.copy_from_slice(lambda.as_slice());
                step.bound_duals.iter_mut().for_each(|z| *z = 0.0);
                step.iterations = 0;
                Ok(QpOutcome::Solved)
            }
            None => Ok(QpOutcome::Failed("Riccati recursion broke down (indefinite Q_uu or singular F_K)".into())),
        }
    }
}

/// In-place Cholesky factorisation of the small SPD matrix `m` (its lower
/// triangle becomes L, the upper is zeroed); false when a pivot's square is
/// below `pivot_floor` (not positive definite by that margin) or not finite.
fn cholesky_in_place(m: &mut DMatrix<f64>, pivot_floor: f64) -> bool {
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
fn neg_chol_solve(l: &DMatrix<f64>, x: &mut DMatrix<f64>) {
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

impl RiccatiQp {
    /// The model's LQ solve (its cross blocks folded), with `extra` stage
    /// terms; the terminal multiplier, or `None` on a breakdown.
    pub(super) fn solve_model(&mut self, model: &QpModel<'_>, extra: Option<&StageExtra>, controls: &mut [f64]) -> Option<DVector<f64>> {
        self.load(model.traj, model.hess, model.cross);
        if !self.factor(model.problem, model.traj, extra) {
            return None;
        }
        self.solve_factored(model.problem, model.traj, extra, model.u, None, controls)
    }

    /// Copies the node Hessians `hess` (index t-1 for node t), with the
    /// cross blocks `cross` folded in through `traj`'s Jacobians ([`super::fold_cross`]).
    pub(super) fn load(&mut self, traj: &Trajectory, hess: &[DMatrix<f64>], cross: Option<&[DMatrix<f64>]>) {
        match cross {
            Some(cross) => super::fold_cross(traj, hess, cross, &mut self.hess, &mut self.n),
            None => {
                for (h, src) in self.hess.iter_mut().zip(hess) {
                    h.copy_from(src);
                }
            }
        }
        self.has_n = cross.is_some();
    }

    /// The matrix pass (backward S_t, Z_t, gains; forward F_t) with the loaded
    /// Hessians, `traj`'s Jacobians and `extra`'s control curvature. False on
    /// a breakdown: some Q_uu not positive definite (possible only with an
    /// indefinite model: the reduced problem is then not convex), or a
    /// singular F_K (the goal is not reachable through the linearised
    /// dynamics without the bounds either; Clarabel then decides).
    pub(super) fn factor(&mut self, problem: &PlanningProblem, traj: &Trajectory, extra: Option<&StageExtra>) -> bool {
        let k = traj.horizon();
        let r = problem.control_weight();
        // Smallest pivot accepted: a fraction of the control weight's smallest diagonal.
        let pivot_floor = 1e-10 * 2.0 * r.diagonal().iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
        self.s_mat.copy_from(&self.hess[k - 1]);
        self.z_mat.fill_with_identity();
        for t in (0..k).rev() {
            let (a, b) = (&traj.a[t], &traj.b[t]);
            self.s_next[t].copy_from(&self.s_mat);
            self.sb.gemm(1.0, &self.s_mat, b, 0.0);
            let quu = &mut self.chol[t];
            quu.copy_from(r);
            *quu *= 2.0;
            quu.gemm_tr(1.0, b, &self.sb, 1.0);
            if let Some(e) = extra {
                *quu += &e.ruu[t];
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
                for i in 0..self.nx {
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
            self.f_t2.gemm(1.0, &traj.a[t], &self.f_t, 0.0);
            self.f_t2.gemm(1.0, &traj.b[t], &self.vf[t], 1.0);
            std::mem::swap(&mut self.f_t, &mut self.f_t2);
        }
        let lu = self.f_t.clone().lu();
        let ok = lu.is_invertible();
        self.f_lu = Some(lu);
        ok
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
        let nu = self.nu;
        let k = traj.horizon();
        for t in 0..k {
            self.ut.copy_from_slice(&u[t * nu..(t + 1) * nu]);
            let ct = &mut self.offsets[t];
            ct.copy_from(&traj.states[t + 1]);
            ct.gemv(-1.0, &traj.a[t], &traj.states[t], 1.0);
            ct.gemv(-1.0, &traj.b[t], &self.ut, 1.0);
        }
        // s_K = g_K - H_K x_K.
        self.s_vec.copy_from(&traj.stage_grad[k - 1]);
        self.s_vec.gemv(-1.0, &self.hess[k - 1], &traj.states[k], 1.0);
        for t in (0..k).rev() {
            let (a, b) = (&traj.a[t], &traj.b[t]);
            // lin = S_{t+1} c_t + s_{t+1}; q_u = B^T lin + ru_t (- N_t^T x_t).
            self.lin.copy_from(&self.s_vec);
            self.lin.gemv(1.0, &self.s_next[t], &self.offsets[t], 1.0);
            self.qu.gemv_tr(1.0, b, &self.lin, 0.0);
            if let Some(e) = extra {
                self.qu += &e.ru[t];
            }
            let nt = (self.has_n && t > 0).then(|| &self.n[t]);
            if let Some(nt) = nt {
                self.qu.gemv_tr(-1.0, nt, &traj.states[t], 1.0);
            }
            let k0 = &mut self.gain_0[t];
            k0.copy_from(&self.qu);
            neg_chol_solve_vec(&self.chol[t], k0);
            if t > 0 {
                // s_t = g_t - H_t x_t (- N_t u_t) + A^T lin + Q_ux^T k_0.
                self.s_vec2.copy_from(&traj.stage_grad[t - 1]);
                self.s_vec2.gemv(-1.0, &self.hess[t - 1], &traj.states[t], 1.0);
                if let Some(nt) = nt {
                    self.ut.copy_from_slice(&u[t * nu..(t + 1) * nu]);
                    self.s_vec2.gemv(-1.0, nt, &self.ut, 1.0);
                }
                self.s_vec2.gemv_tr(1.0, a, &self.lin, 1.0);
                self.s_vec2.gemv_tr(1.0, &self.qux[t], &self.gain_0[t], 1.0);
                std::mem::swap(&mut self.s_vec, &mut self.s_vec2);
            }
        }
        // Forward: a_{t+1} = A a_t + B (K_x a_t + k_0) + c_t; v_t = (K_x a_t + k_0) + vf_t lambda.
        self.a_t.copy_from(&traj.states[0]);
        for t in 0..k {
            self.ut.copy_from(&self.gain_0[t]);
            self.ut.gemv(1.0, &self.gain_x[t], &self.a_t, 1.0);
            controls[t * nu..(t + 1) * nu].copy_from_slice(self.ut.as_slice());
            self.a_t2.copy_from(&self.offsets[t]);
            self.a_t2.gemv(1.0, &traj.a[t], &self.a_t, 1.0);
            self.a_t2.gemv(1.0, &traj.b[t], &self.ut, 1.0);
            std::mem::swap(&mut self.a_t, &mut self.a_t2);
        }
        let target = target.unwrap_or(problem.goal());
        let rhs = target - &self.a_t;
        let lambda = self.f_lu.as_ref()?.solve(&rhs)?;
        if lambda.iter().any(|v| !v.is_finite()) {
            return None;
        }
        for t in 0..k {
            self.ut.gemv(1.0, &self.vf[t], &lambda, 0.0);
            for (c, d) in controls[t * nu..(t + 1) * nu].iter_mut().zip(self.ut.iter()) {
                *c += d;
            }
        }
        if controls.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(lambda)
    }
}

/// x <- -(L L^T)^{-1} x.
fn neg_chol_solve_vec(l: &DMatrix<f64>, x: &mut DVector<f64>) {
    let n = l.nrows();
    for i in 0..n {
        let mut v = x[i];
        for k in 0..i {
            v -= l[(i, k)] * x[k];
        }
        x[i] = v / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut v = x[i];
        for k in i + 1..n {
            v -= l[(k, i)] * x[k];
        }
        x[i] = v / l[(i, i)];
    }
    x.neg_mut();
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    fn random(rng: &mut SmallRng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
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
                traj.a[t] = DMatrix::identity(nx, nx) + 0.3 * random(&mut rng, nx, nx);
                traj.b[t] = DMatrix::identity(nx, nu) + 0.3 * random(&mut rng, nx, nu);
                let l = random(&mut rng, nx, nx);
                traj.stage_hess[t] = &l * l.transpose();
                traj.stage_grad[t] = random(&mut rng, nx, 1).column(0).into_owned();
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
            qp.load(&traj, &traj.stage_hess, with_cross.then_some(&traj.stage_cross[..]));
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
        qp.load(&traj, &traj.stage_hess, None);
        assert!(!qp.factor(&problem, &traj, None));
    }
}
