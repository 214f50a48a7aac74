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

/// The curvature of one LQ solve: node Hessians, the state-control cross
/// terms N_t (index t), and extra control terms.
#[derive(Clone, Copy)]
pub(crate) struct LqTerms<'a> {
    pub hess: &'a [DMatrix<f64>],
    pub n: Option<&'a [DMatrix<f64>]>,
    pub extra: Option<&'a StageExtra>,
}

/// The bound-free backend; its per-step gain buffers are kept between solves.
pub(crate) struct RiccatiQp {
    gain_x: Vec<DMatrix<f64>>,
    gain_0: Vec<DVector<f64>>,
    gain_l: Vec<DMatrix<f64>>,
    offsets: Vec<DVector<f64>>,
    /// The model folded into stage form (when it has cross blocks).
    fold_hess: Vec<DMatrix<f64>>,
    fold_n: Vec<DMatrix<f64>>,
    /// The terminal target of the next solves instead of the problem's goal
    /// (the interior-point method solves for steps: y_K = goal - x_K(v)).
    pub(super) target: Option<DVector<f64>>,
}

impl RiccatiQp {
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        Self {
            gain_x: vec![DMatrix::zeros(nu, nx); horizon],
            gain_0: vec![DVector::zeros(nu); horizon],
            gain_l: vec![DMatrix::zeros(nu, nx); horizon],
            offsets: vec![DVector::zeros(nx); horizon],
            fold_hess: vec![DMatrix::zeros(nx, nx); horizon],
            fold_n: vec![DMatrix::zeros(nx, nu); horizon],
            target: None,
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

impl RiccatiQp {
    /// The model's LQ solve (its cross blocks folded), with `extra` stage
    /// terms; the terminal multiplier, or `None` on a breakdown.
    pub(super) fn solve_model(&mut self, model: &QpModel<'_>, extra: Option<&StageExtra>, controls: &mut [f64]) -> Option<DVector<f64>> {
        self.solve_model_on(model, model.traj, model.u, extra, controls)
    }

    /// [`Self::solve_model`] with the trajectory data `traj` (Jacobians,
    /// states, stage gradients) and linearisation controls `u` given apart
    /// from the model's Hessians (the interior-point method's step form).
    pub(super) fn solve_model_on(
        &mut self,
        model: &QpModel<'_>,
        traj: &Trajectory,
        u: &[f64],
        extra: Option<&StageExtra>,
        controls: &mut [f64],
    ) -> Option<DVector<f64>> {
        match model.cross {
            Some(cross) => {
                let (mut hess, mut n) = (std::mem::take(&mut self.fold_hess), std::mem::take(&mut self.fold_n));
                super::fold_cross(traj, model.hess, cross, &mut hess, &mut n);
                let lambda = self.solve_lq(model.problem, traj, LqTerms { hess: &hess, n: Some(&n), extra }, u, controls);
                (self.fold_hess, self.fold_n) = (hess, n);
                lambda
            }
            None => self.solve_lq(model.problem, traj, LqTerms { hess: model.hess, n: None, extra }, u, controls),
        }
    }

    /// Controls (into `controls`) and terminal multiplier of the bound-free QP
    /// with the stage Hessians `hess` and the state-control cross terms `n`
    /// (N_t, index t), or `None` when the recursion breaks
    /// down: some Q_uu not positive definite (possible only with indefinite
    /// `hess`: the reduced problem is then not convex), or singular F_K (the
    /// goal is not reachable through the linearised dynamics without the
    /// bounds either; Clarabel then decides).
    pub(super) fn solve_lq(
        &mut self,
        problem: &PlanningProblem,
        traj: &Trajectory,
        terms: LqTerms<'_>,
        u: &[f64],
        controls: &mut [f64],
    ) -> Option<DVector<f64>> {
        let LqTerms { hess, n, extra } = terms;
        let nu = problem.control_dim();
        let k = traj.horizon();
        for t in 0..k {
            let ut = DVector::from_column_slice(&u[t * nu..(t + 1) * nu]);
            let ct = &mut self.offsets[t];
            ct.copy_from(&traj.states[t + 1]);
            ct.gemv(-1.0, &traj.a[t], &traj.states[t], 1.0);
            ct.gemv(-1.0, &traj.b[t], &ut, 1.0);
        }
        self.backward(problem, traj, hess, n, extra, u)?;
        let lambda = self.forward(problem, traj, controls)?;
        Some(lambda)
    }

    /// Backward pass: S, s, Z at t+1 give the policy at t.
    fn backward(
        &mut self,
        problem: &PlanningProblem,
        traj: &Trajectory,
        hess: &[DMatrix<f64>],
        n: Option<&[DMatrix<f64>]>,
        extra: Option<&StageExtra>,
        u: &[f64],
    ) -> Option<()> {
        let nx = problem.state_dim();
        let nu = problem.control_dim();
        let k = traj.horizon();
        let r = 2.0 * problem.control_weight();
        // Smallest pivot accepted: a fraction of the control weight's smallest diagonal.
        let pivot_floor = 1e-10 * r.diagonal().iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
        let mut s_mat = hess[k - 1].clone();
        let mut s_vec = &traj.stage_grad[k - 1] - &hess[k - 1] * &traj.states[k];
        let mut z_mat = DMatrix::<f64>::identity(nx, nx);
        for t in (0..k).rev() {
            let a = &traj.a[t];
            let b = &traj.b[t];
            let sb = &s_mat * b;
            let mut quu = &r + b.transpose() * &sb;
            let mut qux = sb.transpose() * a;
            let lin = &s_mat * &self.offsets[t] + &s_vec;
            let mut qu = b.transpose() * &lin;
            // dy_t^T N_t dv_t in absolute y, v: y^T N v - xbar^T N v - y^T N ubar.
            let nt = n.filter(|_| t > 0).map(|n| &n[t]);
            if let Some(e) = extra {
                quu += &e.ruu[t];
                qu += &e.ru[t];
            }
            if let Some(nt) = nt {
                qux += nt.transpose();
                qu.gemv_tr(-1.0, nt, &traj.states[t], 1.0);
            }
            let zu = b.transpose() * &z_mat;
            let chol = quu.cholesky()?;
            // Positive definite by a margin (relative to the control weight), so
            // an indefinite model cannot slip through on round-off.
            if chol.l_dirty().diagonal().iter().any(|d| !(d * d >= pivot_floor)) {
                return None;
            }
            let kx = -chol.solve(&qux);
            let k0 = -chol.solve(&qu);
            let kl = -chol.solve(&zu);
            if t > 0 {
                // V_t: S_t = H_t + A^T S A + Q_ux^T K_x (K_x = -Q_uu^{-1} Q_ux), etc.
                let h = &hess[t - 1];
                let mut hterm = &traj.stage_grad[t - 1] - h * &traj.states[t];
                if let Some(nt) = nt {
                    let ut = DVector::from_column_slice(&u[t * nu..(t + 1) * nu]);
                    hterm.gemv(-1.0, nt, &ut, 1.0);
                }
                let at = a.transpose();
                let mut s_next = h + &at * &s_mat * a + qux.transpose() * &kx;
                // Symmetrise against round-off.
                s_next = 0.5 * (&s_next + s_next.transpose());
                let s_vec_next = hterm + &at * &lin + qux.transpose() * &k0;
                let z_next = &at * &z_mat + qux.transpose() * &kl;
                s_mat = s_next;
                s_vec = s_vec_next;
                z_mat = z_next;
            }
            self.gain_x[t] = kx;
            self.gain_0[t] = k0;
            self.gain_l[t] = kl;
        }
        Some(())
    }

    /// Forward pass, affine in lambda (x_t = a_t + F_t lambda), then lambda
    /// from F_K lambda = goal - a_K and the controls.
    fn forward(&mut self, problem: &PlanningProblem, traj: &Trajectory, controls: &mut [f64]) -> Option<DVector<f64>> {
        let nx = problem.state_dim();
        let nu = problem.control_dim();
        let k = traj.horizon();
        let mut a_t = traj.states[0].clone();
        let mut f_t = DMatrix::<f64>::zeros(nx, nx);
        let mut v0 = Vec::with_capacity(k);
        let mut vl = Vec::with_capacity(k);
        for t in 0..k {
            let va = &self.gain_x[t] * &a_t + &self.gain_0[t];
            let vf = &self.gain_x[t] * &f_t + &self.gain_l[t];
            a_t = &traj.a[t] * &a_t + &traj.b[t] * &va + &self.offsets[t];
            f_t = &traj.a[t] * &f_t + &traj.b[t] * &vf;
            v0.push(va);
            vl.push(vf);
        }
        let rhs = self.target.as_ref().unwrap_or(problem.goal()) - &a_t;
        let lambda = f_t.lu().solve(&rhs)?;
        if lambda.iter().any(|v| !v.is_finite()) {
            return None;
        }
        for t in 0..k {
            let vt = &v0[t] + &vl[t] * &lambda;
            controls[t * nu..(t + 1) * nu].copy_from_slice(vt.as_slice());
        }
        if controls.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(lambda)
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
            let lambda = if with_cross {
                let mut hess = vec![DMatrix::zeros(nx, nx); k];
                let mut n = vec![DMatrix::zeros(nx, nu); k];
                crate::solver::backend::fold_cross(&traj, &traj.stage_hess, &traj.stage_cross, &mut hess, &mut n);
                qp.solve_lq(&problem, &traj, LqTerms { hess: &hess, n: Some(&n), extra: None }, &u, &mut controls).unwrap()
            } else {
                qp.solve_lq(&problem, &traj, LqTerms { hess: &traj.stage_hess, n: None, extra: None }, &u, &mut controls).unwrap()
            };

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
        let mut controls = vec![0.0; k * nu];
        assert!(RiccatiQp::new(nx, nu, k)
            .solve_lq(&problem, &traj, LqTerms { hess: &traj.stage_hess, n: None, extra: None }, &vec![0.0; k * nu], &mut controls)
            .is_none());
    }
}
