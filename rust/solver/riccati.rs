//! The SQP step's QP *without* the control bounds, solved exactly by a
//! Riccati recursion in O(K (n_x + n_u)^3).
//!
//! Equality-constrained LQ problem (the QP model at the current iterate):
//! ```text
//! min  sum_{t=1..K} [ 1/2 y_t^T H_t y_t + h_t^T y_t ] + sum_{t=0..K-1} v_t^T V v_t
//! s.t. y_{t+1} = A_t y_t + B_t v_t + c_t,  y_0 = x_0,   y_K = goal
//! ```
//! with h_t = g_t - H_t xbar_t and c_t = xbar_{t+1} - A_t xbar_t - B_t ubar_t.
//! The terminal constraint is dualised: for a multiplier lambda the problem is
//! an unconstrained LQ whose value function is
//! V_t(x) = 1/2 x^T S_t x + (s_t + Z_t lambda)^T x + const, so the rolled-out
//! state is affine in lambda, x_K = a_K + F_K lambda, and lambda solves
//! F_K lambda = goal - a_K (n_x x n_x).
//!
//! The QP is convex, so when this solution meets the control bounds it is the
//! solution of the bounded QP too (with zero bound multipliers); the solver
//! then skips the interior-point solve. Otherwise Clarabel solves the QP.

use nalgebra::{DMatrix, DVector};

use crate::cost::Trajectory;
use crate::problem::PlanningProblem;

/// Controls and terminal multiplier of the bound-free QP with the stage
/// Hessians `hess` (`traj.stage_hess`, PSD, or `traj.stage_hess_exact`), or
/// `None` when the recursion breaks down: some Q_uu not positive definite
/// (possible only with indefinite `hess`: the reduced problem is then not
/// convex), or singular F_K (the goal is not reachable through the
/// linearised dynamics without the bounds either; Clarabel then decides).
pub(crate) fn solve_without_bounds(
    problem: &PlanningProblem,
    traj: &Trajectory,
    hess: &[DMatrix<f64>],
    u: &[f64],
) -> Option<(Vec<f64>, DVector<f64>)> {
    let nx = problem.state_dim();
    let nu = problem.control_dim();
    let k = traj.horizon();
    let r = 2.0 * problem.control_weight();
    // Smallest pivot accepted: a fraction of the control weight's smallest diagonal.
    let pivot_floor = 1e-10 * r.diagonal().iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
    // Offsets c_t.
    let mut c = Vec::with_capacity(k);
    for t in 0..k {
        let ut = DVector::from_column_slice(&u[t * nu..(t + 1) * nu]);
        let mut ct = traj.states[t + 1].clone();
        ct.gemv(-1.0, &traj.a[t], &traj.states[t], 1.0);
        ct.gemv(-1.0, &traj.b[t], &ut, 1.0);
        c.push(ct);
    }
    // Backward pass: S, s, Z at t+1 give the policy at t.
    let mut s_mat = hess[k - 1].clone();
    let mut s_vec = &traj.stage_grad[k - 1] - &hess[k - 1] * &traj.states[k];
    let mut z_mat = DMatrix::<f64>::identity(nx, nx);
    let mut gain_x = vec![DMatrix::zeros(nu, nx); k];
    let mut gain_0 = vec![DVector::zeros(nu); k];
    let mut gain_l = vec![DMatrix::zeros(nu, nx); k];
    for t in (0..k).rev() {
        let a = &traj.a[t];
        let b = &traj.b[t];
        let sb = &s_mat * b;
        let quu = &r + b.transpose() * &sb;
        let qux = sb.transpose() * a;
        let lin = &s_mat * &c[t] + &s_vec;
        let qu = b.transpose() * &lin;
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
            let hterm = &traj.stage_grad[t - 1] - h * &traj.states[t];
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
        gain_x[t] = kx;
        gain_0[t] = k0;
        gain_l[t] = kl;
    }
    // Forward pass, affine in lambda: x_t = a_t + F_t lambda.
    let mut a_t = traj.states[0].clone();
    let mut f_t = DMatrix::<f64>::zeros(nx, nx);
    let mut v0 = Vec::with_capacity(k);
    let mut vl = Vec::with_capacity(k);
    for t in 0..k {
        let va = &gain_x[t] * &a_t + &gain_0[t];
        let vf = &gain_x[t] * &f_t + &gain_l[t];
        a_t = &traj.a[t] * &a_t + &traj.b[t] * &va + &c[t];
        f_t = &traj.a[t] * &f_t + &traj.b[t] * &vf;
        v0.push(va);
        vl.push(vf);
    }
    let rhs = problem.goal() - &a_t;
    let lu = f_t.lu();
    let lambda = lu.solve(&rhs)?;
    if lambda.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut controls = vec![0.0; k * nu];
    for t in 0..k {
        let vt = &v0[t] + &vl[t] * &lambda;
        controls[t * nu..(t + 1) * nu].copy_from_slice(vt.as_slice());
    }
    if controls.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some((controls, lambda))
}

/// True when every control meets the norm bound and the box (with a relative
/// margin, so that a bound that is active at the optimum goes to Clarabel).
pub(crate) fn within_bounds(problem: &PlanningProblem, controls: &[f64]) -> bool {
    let nu = problem.control_dim();
    let margin = 1e-9;
    controls.chunks_exact(nu).all(|ut| {
        let norm_ok = problem.u_max().is_none_or(|umax| ut.iter().map(|v| v * v).sum::<f64>().sqrt() <= umax * (1.0 - margin));
        let hi_ok = problem
            .control_upper()
            .is_none_or(|hi| ut.iter().zip(hi.iter()).all(|(v, h)| !h.is_finite() || *v <= h - margin * (1.0 + h.abs())));
        let lo_ok = problem
            .control_lower()
            .is_none_or(|lo| ut.iter().zip(lo.iter()).all(|(v, l)| !l.is_finite() || *v >= l + margin * (1.0 + l.abs())));
        norm_ok && hi_ok && lo_ok
    })
}
