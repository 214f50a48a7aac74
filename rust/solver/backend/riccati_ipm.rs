//! The SQP step's QP *with* the control bounds by a primal-dual
//! interior-point method whose Newton systems are Riccati solves: O(K (n_x +
//! n_u)^3) per iteration, against a general sparse factorisation for
//! Clarabel. The structure is the one MPC solvers exploit (HPIPM's Riccati
//! IPM): every bound touches one stage's control, so the scaled barrier's
//! curvature is block diagonal in the controls and each Newton system is an
//! equality-constrained LQ problem.
//!
//! The bounds are cones on affine functions of the controls, as Clarabel
//! poses them (the same rows, [`BoundRows`]): per step the second-order cone
//! s = (r, v_t) (|v_t| <= r), and the box sides s = h - v_j, s = v_j - l in
//! the nonnegative orthant; s = h - G v. Nesterov-Todd scaling W per cone
//! (W z = W^{-1} s = lambda) and Mehrotra's predictor-corrector, as in
//! CVXOPT's cone QP solver. Eliminating ds and dz leaves
//! (P + G^T W^{-2} G) dv + C^T lambda_K = -grad - G^T z - G^T W^{-2} (r_z + W (lambda \ d_s)),
//! a Riccati solve with the extra stage terms ([`StageExtra`]); the terminal
//! multiplier lambda_K comes out of it. Stops when the dual and primal
//! residuals and the complementarity meet the tolerance; reports `Failed`
//! otherwise (an indefinite model, no progress, an infeasible QP): the
//! workspace then hands the QP to Clarabel, which also tells infeasible from
//! failed.

use nalgebra::{DMatrix, DVector};

use super::riccati::{RiccatiQp, StageExtra};
use super::{QpBackend, QpModel, QpOutcome, QpStep};
use crate::constraints::BoundRows;
use crate::cost::Trajectory;
use crate::error::Result;

/// The relative error (dual, primal, gap over the residual's scale) at which
/// the best iterate is accepted when the Newton systems' accuracy runs out
/// before the tolerance is met.
const ACCEPTABLE: f64 = 1e-9;
/// A box side counts as active in the polished guess when the QP's
/// linearisation point lies within this (relative) distance of it.
const POLISH_ACTIVE: f64 = 1e-7;
/// The polishing penalty on an active side, relative to the model's largest
/// curvature: the control it fixes moves off its bound by about z / rho.
const POLISH_PENALTY: f64 = 1e12;

/// Fraction of the way to the cones' boundary a step may go.
const STEP_TO_BOUNDARY: f64 = 0.99;

/// One cone of the bounds: its rows (relative, in the [`BoundRows`] layout)
/// and what it constrains.
#[derive(Debug, Clone, Copy)]
enum Cone {
    /// s = (r, v_t) in the second-order cone; rows base..base + n_u + 1.
    Ball { stage: usize, radius: f64, base: usize },
    /// s = sign (bound - v_var) >= 0 (sign +1: upper side, -1: lower side).
    Side { var: usize, bound: f64, sign: f64, row: usize },
}

/// Runs `$body` with `$n` bound to cone `$i`'s dimension, as a literal for
/// the common sizes (1: one side of a box; 3 and 4: a ball on two or three
/// controls) so that the per-cone loops are unrolled, at run time otherwise.
macro_rules! with_cone_dim {
    ($dim:expr, |$n:ident| $body:block) => {
        match $dim {
            1 => {
                let $n: usize = 1;
                $body
            }
            3 => {
                let $n: usize = 3;
                $body
            }
            4 => {
                let $n: usize = 4;
                $body
            }
            d => {
                let $n: usize = d;
                $body
            }
        }
    };
}

/// Jordan algebra of one cone on slices: the SOC's (x0, x1) or a scalar.
mod jordan {
    /// x o y.
    #[inline(always)]
    pub fn product(soc: bool, x: &[f64], y: &[f64], out: &mut [f64]) {
        if !soc {
            out[0] = x[0] * y[0];
            return;
        }
        out[0] = x.iter().zip(y).map(|(a, b)| a * b).sum();
        for i in 1..x.len() {
            out[i] = x[0] * y[i] + y[0] * x[i];
        }
    }
    /// x0^2 - |x1|^2 as (x0 - |x1|)(x0 + |x1|) (no cancellation near the boundary).
    #[inline(always)]
    pub fn residual(x: &[f64]) -> f64 {
        let n1 = x[1..].iter().map(|v| v * v).sum::<f64>().sqrt();
        (x[0] - n1) * (x[0] + n1)
    }
    /// u with lambda o u = d.
    #[inline(always)]
    pub fn divide(soc: bool, lambda: &[f64], d: &[f64], out: &mut [f64]) {
        if !soc {
            out[0] = d[0] / lambda[0];
            return;
        }
        let n = lambda.len();
        let det = residual(lambda);
        let dot: f64 = (1..n).map(|i| lambda[i] * d[i]).sum();
        out[0] = (lambda[0] * d[0] - dot) / det;
        for i in 1..n {
            out[i] = (d[i] - out[0] * lambda[i]) / lambda[0];
        }
    }
    /// The largest a in [0, cap] with x + a d in the cone (interior kept by the caller's fraction).
    #[inline(always)]
    pub fn max_step(soc: bool, x: &[f64], d: &[f64], cap: f64) -> f64 {
        if !soc {
            return if d[0] < 0.0 { (-x[0] / d[0]).min(cap) } else { cap };
        }
        // (x0 + a d0)^2 - |x1 + a d1|^2 >= 0 and x0 + a d0 >= 0.
        let n = x.len();
        let qa = residual(d);
        let qb = 2.0 * (x[0] * d[0] - (1..n).map(|i| x[i] * d[i]).sum::<f64>());
        let qc = residual(x).max(0.0);
        let mut a = cap;
        if d[0] < 0.0 {
            a = a.min(-x[0] / d[0]);
        }
        // The smallest positive root of qa a^2 + qb a + qc (qc > 0 inside).
        let root = if qa.abs() < 1e-300 {
            if qb < 0.0 {
                -qc / qb
            } else {
                f64::INFINITY
            }
        } else {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                f64::INFINITY
            } else {
                let sq = disc.sqrt();
                let (r1, r2) = ((-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa));
                [r1, r2].into_iter().filter(|r| *r > 0.0).fold(f64::INFINITY, f64::min)
            }
        };
        a.min(root)
    }
}

/// Nesterov-Todd scaling of one cone at (s, z): W (symmetric) and W^{-1},
/// with W z = W^{-1} s = lambda.
#[inline(always)]
fn nt_scaling(soc: bool, s: &[f64], z: &[f64], w: &mut [f64], winv: &mut [f64], lambda: &mut [f64], wv: &mut [f64]) -> bool {
    if !soc {
        if !(s[0] > 0.0 && z[0] > 0.0) {
            return false;
        }
        w[0] = (s[0] / z[0]).sqrt();
        winv[0] = 1.0 / w[0];
        lambda[0] = (s[0] * z[0]).sqrt();
        return true;
    }
    let n = s.len();
    let (ss, zz) = (jordan::residual(s), jordan::residual(z));
    if !(ss > 0.0 && zz > 0.0 && s[0] > 0.0 && z[0] > 0.0) {
        return false;
    }
    let (sn, zn) = (ss.sqrt(), zz.sqrt());
    let eta = (sn / zn).sqrt();
    // w = s / |s|_J + J z / |z|_J, normalised, with w0 = sqrt(1 + |w1|^2) (as Clarabel does).
    let wv = &mut wv[..n];
    wv[0] = s[0] / sn + z[0] / zn;
    for i in 1..n {
        wv[i] = s[i] / sn - z[i] / zn;
    }
    let wres = jordan::residual(wv);
    if !(wres > 0.0) {
        return false;
    }
    let wscale = wres.sqrt();
    wv.iter_mut().for_each(|x| *x /= wscale);
    let w1sq: f64 = wv[1..].iter().map(|x| x * x).sum();
    wv[0] = (1.0 + w1sq).sqrt();
    // W = eta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]]; W^{-1} flips the sign of w1, over eta.
    for i in 0..n {
        for j in 0..n {
            let v = if i == 0 && j == 0 {
                wv[0]
            } else if i == 0 {
                wv[j]
            } else if j == 0 {
                wv[i]
            } else {
                f64::from(u8::from(i == j)) + wv[i] * wv[j] / (1.0 + wv[0])
            };
            let sign = if (i == 0) != (j == 0) { -1.0 } else { 1.0 };
            w[i * n + j] = eta * v;
            winv[i * n + j] = sign * v / eta;
        }
    }
    // lambda = W z = W^{-1} s, in Clarabel's stable form.
    let gamma = 0.5 * wscale;
    lambda[0] = gamma;
    let (cs, cz) = ((gamma + z[0] / zn) / sn, (gamma + s[0] / sn) / zn);
    let denom = s[0] / sn + z[0] / zn + 2.0 * gamma;
    for i in 1..n {
        lambda[i] = (cs * s[i] + cz * z[i]) / denom;
    }
    let scale = (sn * zn).sqrt();
    lambda.iter_mut().for_each(|x| *x *= scale);
    true
}

/// y = M x or y += M x (`add`), or with M^T (`transpose`), for the column-major
/// r x c data of M: the loops at literal sizes for the common small
/// dimensions (nalgebra's `gemv` on dynamic matrices costs more per call
/// than a 2 x 2 product itself).
#[inline(always)]
fn mv_kernel(r: usize, c: usize, m: &[f64], x: &[f64], y: &mut [f64], add: bool, transpose: bool) {
    if transpose {
        for j in 0..c {
            let col = &m[j * r..j * r + r];
            let dot: f64 = col.iter().zip(&x[..r]).map(|(a, b)| a * b).sum();
            y[j] = if add { y[j] + dot } else { dot };
        }
    } else {
        if !add {
            y[..r].fill(0.0);
        }
        for j in 0..c {
            let (col, xj) = (&m[j * r..j * r + r], x[j]);
            for (yi, a) in y[..r].iter_mut().zip(col) {
                *yi += a * xj;
            }
        }
    }
}

/// [`mv_kernel`] on a matrix, at a literal size when it is a common one.
fn small_mv(m: &DMatrix<f64>, x: &[f64], y: &mut [f64], add: bool, transpose: bool) {
    let (r, c) = m.shape();
    let d = m.as_slice();
    match (r, c) {
        (2, 2) => mv_kernel(2, 2, d, x, y, add, transpose),
        (3, 2) => mv_kernel(3, 2, d, x, y, add, transpose),
        (3, 3) => mv_kernel(3, 3, d, x, y, add, transpose),
        (2, 1) => mv_kernel(2, 1, d, x, y, add, transpose),
        (4, 2) => mv_kernel(4, 2, d, x, y, add, transpose),
        (4, 4) => mv_kernel(4, 4, d, x, y, add, transpose),
        _ => mv_kernel(r, c, d, x, y, add, transpose),
    }
}

/// Buffers of the linearised rollouts and adjoint passes.
struct RolloutScratch {
    /// dy_0..dy_K.
    dy: Vec<DVector<f64>>,
    /// Stage gradients (index t-1 for x_t).
    g: Vec<DVector<f64>>,
    lam: DVector<f64>,
    lam2: DVector<f64>,
    du: DVector<f64>,
}

impl RolloutScratch {
    fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        Self {
            dy: vec![DVector::zeros(nx); horizon + 1],
            g: vec![DVector::zeros(nx); horizon],
            lam: DVector::zeros(nx),
            lam2: DVector::zeros(nx),
            du: DVector::zeros(nu),
        }
    }

    /// dy (into `self.dy`) of the linearised rollout of v - u.
    fn rollout(&mut self, model: &QpModel<'_>, v: &[f64]) {
        let traj = model.traj;
        let nu = self.du.len();
        for t in 0..traj.horizon() {
            for a in 0..nu {
                self.du[a] = v[t * nu + a] - model.u[t * nu + a];
            }
            let (head, tail) = self.dy.split_at_mut(t + 1);
            let next = tail[0].as_mut_slice();
            small_mv(&traj.a[t], head[t].as_slice(), next, false, false);
            small_mv(&traj.b[t], self.du.as_slice(), next, true, false);
        }
    }

    /// The QP model's stage gradients g_t + H_t dy_t (+ the cross blocks'
    /// terms) at controls `v` into `out` (index t-1 for x_t); writes x_K(v)
    /// into `xk`.
    fn stage_gradients(&mut self, model: &QpModel<'_>, v: &[f64], out: &mut [DVector<f64>], xk: &mut DVector<f64>) {
        self.rollout(model, v);
        let traj = model.traj;
        let k = traj.horizon();
        for t in 1..=k {
            let g = &mut out[t - 1];
            g.copy_from(&traj.stage_grad[t - 1]);
            small_mv(&model.hess[t - 1], self.dy[t].as_slice(), g.as_mut_slice(), true, false);
            if let Some(cross) = model.cross {
                if t >= 2 {
                    small_mv(&cross[t - 1], self.dy[t - 1].as_slice(), g.as_mut_slice(), true, true);
                }
                if t < k {
                    small_mv(&cross[t], self.dy[t + 1].as_slice(), g.as_mut_slice(), true, false);
                }
            }
            // The dynamics' state-control curvature: d/dy_t of dy_t^T P_t dv_t.
            if let (Some(p), true) = (model.input_cross, t < k) {
                let nu = self.du.len();
                for a in 0..nu {
                    self.du[a] = v[t * nu + a] - model.u[t * nu + a];
                }
                g.gemv(1.0, &p[t], &self.du, 1.0);
            }
        }
        xk.copy_from(traj.terminal());
        *xk += &self.dy[k];
    }

    /// The QP model's gradient at `v` into `grad`: the stage gradients, then
    /// the adjoint pass.
    fn model_gradient(&mut self, model: &QpModel<'_>, v: &[f64], grad: &mut [f64], xk: &mut DVector<f64>) {
        let mut g = std::mem::take(&mut self.g);
        self.stage_gradients(model, v, &mut g, xk);
        let traj = model.traj;
        let (k, nu) = (traj.horizon(), self.du.len());
        let v2 = model.problem.control_weight();
        for t in (1..=k).rev() {
            // lam_t = g_t + A_t^T lam_{t+1}.
            self.lam2.copy_from(&g[t - 1]);
            if t < k {
                small_mv(&traj.a[t], self.lam.as_slice(), self.lam2.as_mut_slice(), true, true);
            }
            std::mem::swap(&mut self.lam, &mut self.lam2);
            small_mv(&traj.b[t - 1], self.lam.as_slice(), self.du.as_mut_slice(), false, true);
            // d/dv_{t-1} of dy_{t-1}^T P_{t-1} dv_{t-1} (P_0 unused: dy_0 = 0).
            if let (Some(p), true) = (model.input_cross, t >= 2) {
                self.du.gemv_tr(1.0, &p[t - 1], &self.dy[t - 1], 1.0);
            }
            if traj.has_input_grad {
                self.du += &traj.input_grad[t - 1];
            }
            for a in 0..nu {
                let j = (t - 1) * nu + a;
                let cv: f64 = (0..nu).map(|c| 2.0 * v2[(a, c)] * v[(t - 1) * nu + c]).sum();
                grad[j] = self.du[a] + cv + model.damping * (v[j] - model.u[j]);
            }
        }
        self.g = g;
    }
}

/// W^{-2} of one SOC from its W^{-1} = (1/eta) [[w0, -w1^T], [-w1, ...]]:
/// (1/eta^2) (2 v v^T - J), v = (w0, -w1), with 2 w0^2 - 1 computed without cancellation.
#[inline(always)]
fn soc_winv_squared(winv: &[f64], n: usize, out: &mut [f64]) {
    // eta^{-1} w0 = winv[(0,0)], eta^{-1} (-w1) = winv[(0, j)].
    let inv_eta_sq = {
        // |W^{-1} row 0|: w0^2 - |w1|^2 = 1, so eta^{-2} = winv00^2 - |winv0j|^2.
        let w00 = winv[0];
        let t: f64 = winv[1..n].iter().map(|x| x * x).sum::<f64>().sqrt();
        (w00 - t) * (w00 + t)
    };
    for i in 0..n {
        for j in 0..n {
            let jij = if i == j {
                if i == 0 {
                    1.0
                } else {
                    -1.0
                }
            } else {
                0.0
            };
            out[i * n + j] = 2.0 * winv[i] * winv[j] - jij * inv_eta_sq;
        }
    }
}

/// out = M x for the row-major n x n `m` (n = x.len()).
#[inline(always)]
fn mat_vec(m: &[f64], x: &[f64], out: &mut [f64]) {
    let n = x.len();
    for (row, o) in m.chunks_exact(n).zip(out.iter_mut()) {
        *o = row.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

/// Per-cone vectors (n_u + 1 each) and per-control vectors (K n_u each) of
/// one iteration, so that an iteration allocates nothing.
#[derive(Default)]
struct IterationScratch {
    c1: Vec<f64>,
    c2: Vec<f64>,
    c3: Vec<f64>,
    c4: Vec<f64>,
    v1: Vec<f64>,
    v2: Vec<f64>,
    v3: Vec<f64>,
    /// Stage gradients and control terms set aside during a refinement.
    saved_grad: Vec<DVector<f64>>,
    saved_ru: Vec<DVector<f64>>,
}

impl IterationScratch {
    fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        let c = || vec![0.0; nu + 1];
        let v = || vec![0.0; horizon * nu];
        Self {
            c1: c(),
            c2: c(),
            c3: c(),
            c4: c(),
            v1: v(),
            v2: v(),
            v3: v(),
            saved_grad: vec![DVector::zeros(nx); horizon],
            saved_ru: vec![DVector::zeros(nu); horizon],
        }
    }
}

/// The Riccati interior-point backend and its buffers (kept across solves).
pub(crate) struct RiccatiIpm {
    lq: RiccatiQp,
    nu: usize,
    horizon: usize,
    cones: Vec<Cone>,
    /// Start of each cone in the stacked s, z (the [`BoundRows`] order).
    offsets: Vec<usize>,
    dims: Vec<usize>,
    /// Whether each cone is a second-order cone (else a scalar side).
    soc: Vec<bool>,
    /// Start of each cone's n x n block (row-major) in `w`, `winv`, `w2`.
    block_offsets: Vec<usize>,
    rows: usize,
    extra: StageExtra,
    /// W per cone, its inverse and W^{-2} at the iteration's scaling, flat.
    w: Vec<f64>,
    winv: Vec<f64>,
    w2: Vec<f64>,
    /// goal - x_K(v) at the iteration's v (the Newton systems' terminal target).
    target: DVector<f64>,
    /// A copy of x_K for the refinement's residual.
    target_scratch: DVector<f64>,
    /// G^T (...) of the direction's right-hand side.
    rhs_b: Vec<f64>,
    scratch: RolloutScratch,
    xk: DVector<f64>,
    v: Vec<f64>,
    dv: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    h: Vec<f64>,
    lambda_sc: Vec<f64>,
    rz: Vec<f64>,
    ds: Vec<f64>,
    dz: Vec<f64>,
    ds_aff: Vec<f64>,
    dz_aff: Vec<f64>,
    d_s: Vec<f64>,
    lambda: DVector<f64>,
    grad: Vec<f64>,
    /// P_t^T dy_t(v) per control stage at the iteration's v (the input cross
    /// blocks' part of the control gradient; [`Self::recentre`]).
    input_cross_grad: Vec<DVector<f64>>,
    /// The model re-centred at the iterate: zero states, the Jacobians, and
    /// the stage gradients at v (each Newton system is solved for the step).
    delta: Trajectory,
    zero_controls: Vec<f64>,
    work: IterationScratch,
    tolerance: f64,
    max_iterations: u32,
}

impl RiccatiIpm {
    pub fn new(nx: usize, nu: usize, horizon: usize, rows: &BoundRows, tolerance: f64, max_iterations: u32) -> Self {
        let mut cones = Vec::new();
        if let Some(radius) = rows.radius() {
            for stage in 0..horizon {
                cones.push(Cone::Ball { stage, radius, base: stage * (nu + 1) });
            }
        }
        for b in rows.upper_rows() {
            cones.push(Cone::Side { var: b.var, bound: b.bound, sign: 1.0, row: b.row });
        }
        for b in rows.lower_rows() {
            cones.push(Cone::Side { var: b.var, bound: b.bound, sign: -1.0, row: b.row });
        }
        let dims: Vec<usize> = cones.iter().map(|c| if matches!(c, Cone::Ball { .. }) { nu + 1 } else { 1 }).collect();
        let offsets: Vec<usize> = cones
            .iter()
            .map(|c| match *c {
                Cone::Ball { base, .. } => base,
                Cone::Side { row, .. } => row,
            })
            .collect();
        let m = rows.len();
        let mut h = vec![0.0; m];
        for (c, &o) in cones.iter().zip(&offsets) {
            match *c {
                Cone::Ball { radius, .. } => h[o] = radius,
                Cone::Side { bound, sign, .. } => h[o] = sign * bound,
            }
        }
        let nv = horizon * nu;
        let soc: Vec<bool> = cones.iter().map(|c| matches!(c, Cone::Ball { .. })).collect();
        let block_offsets: Vec<usize> = dims
            .iter()
            .scan(0, |acc, &d| {
                let o = *acc;
                *acc += d * d;
                Some(o)
            })
            .collect();
        let blocks: usize = dims.iter().map(|d| d * d).sum();
        Self {
            lq: RiccatiQp::new(nx, nu, horizon),
            nu,
            horizon,
            w: vec![0.0; blocks],
            winv: vec![0.0; blocks],
            w2: vec![0.0; blocks],
            soc,
            block_offsets,
            target: DVector::zeros(nx),
            target_scratch: DVector::zeros(nx),
            rhs_b: vec![0.0; nv],
            scratch: RolloutScratch::new(nx, nu, horizon),
            xk: DVector::zeros(nx),
            cones,
            offsets,
            dims,
            rows: m,
            extra: StageExtra::new(nu, horizon),
            v: vec![0.0; nv],
            dv: vec![0.0; nv],
            s: vec![0.0; m],
            z: vec![0.0; m],
            h,
            lambda_sc: vec![0.0; m],
            rz: vec![0.0; m],
            ds: vec![0.0; m],
            dz: vec![0.0; m],
            ds_aff: vec![0.0; m],
            dz_aff: vec![0.0; m],
            d_s: vec![0.0; m],
            lambda: DVector::zeros(nx),
            grad: vec![0.0; nv],
            input_cross_grad: vec![DVector::zeros(nu); horizon],
            delta: Trajectory::new(nx, nu, horizon),
            zero_controls: vec![0.0; nv],
            work: IterationScratch::new(nx, nu, horizon),
            tolerance,
            max_iterations,
        }
    }

    fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i]..self.offsets[i] + self.dims[i]
    }

    /// G x for cone i (G = [0; -I] on v_t for a ball, sign e_var for a side).
    #[inline(always)]
    fn g_times(&self, i: usize, x: &[f64], out: &mut [f64]) {
        let nu = self.nu;
        match self.cones[i] {
            Cone::Ball { stage, .. } => {
                out[0] = 0.0;
                for a in 0..nu {
                    out[1 + a] = -x[stage * nu + a];
                }
            }
            Cone::Side { var, sign, .. } => out[0] = sign * x[var],
        }
    }

    /// out += G^T y for cone i.
    #[inline(always)]
    fn add_g_transpose(&self, i: usize, y: &[f64], out: &mut [f64]) {
        let nu = self.nu;
        match self.cones[i] {
            Cone::Ball { stage, .. } => {
                for a in 0..nu {
                    out[stage * nu + a] -= y[1 + a];
                }
            }
            Cone::Side { var, sign, .. } => out[var] += sign * y[0],
        }
    }

    /// r_z = G v + s - h.
    fn primal_residual(&mut self) {
        let mut gv = std::mem::take(&mut self.work.c1);
        for i in 0..self.cones.len() {
            with_cone_dim!(self.dims[i], |n| {
                let o = self.offsets[i];
                self.g_times(i, &self.v, &mut gv[..n]);
                let (s, h) = (&self.s[o..o + n], &self.h[o..o + n]);
                for (((r, g), s), h) in self.rz[o..o + n].iter_mut().zip(&gv[..n]).zip(s).zip(h) {
                    *r = g + s - h;
                }
            })
        }
        self.work.c1 = gv;
    }

    /// The barrier's curvature at the iteration's scaling: W^{-2} per cone
    /// and G^T W^{-2} G into the stage terms `extra.ruu`, then the LQ's
    /// factorisation (shared by the iteration's directions). False when the
    /// LQ breaks down (an indefinite model).
    fn factor_iteration(&mut self, model: &QpModel<'_>) -> bool {
        let nu = self.nu;
        for t in 0..self.horizon {
            // The damping's curvature mu I, then the barrier's.
            self.extra.ruu[t].fill_with_identity();
            self.extra.ruu[t] *= model.damping;
        }
        for i in 0..self.cones.len() {
            with_cone_dim!(self.dims[i], |n| {
                let bo = self.block_offsets[i];
                let (winv, w2) = (&self.winv[bo..bo + n * n], &mut self.w2[bo..bo + n * n]);
                match self.cones[i] {
                    Cone::Ball { stage, .. } => {
                        soc_winv_squared(winv, n, w2);
                        for a in 0..nu {
                            for c in 0..nu {
                                self.extra.ruu[stage][(a, c)] += w2[(1 + a) * n + 1 + c];
                            }
                        }
                    }
                    Cone::Side { var, .. } => {
                        w2[0] = winv[0] * winv[0];
                        self.extra.ruu[var / nu][(var % nu, var % nu)] += w2[0];
                    }
                }
            })
        }
        self.lq.factor(model.problem, model.traj, Some(&self.extra))
    }

    /// One Newton direction for the complementarity right-hand side `self.d_s`
    /// (into `self.dv` and (ds, dz) or their affine copies) on the
    /// iteration's factorisation ([`Self::factor_iteration`]) and re-centred
    /// model ([`Self::recentre`]); the terminal multiplier of the full step,
    /// or `None` when the LQ solve breaks down.
    fn direction(&mut self, model: &QpModel<'_>, affine: bool, refine: bool) -> Option<DVector<f64>> {
        let nu = self.nu;
        let mut u = std::mem::take(&mut self.work.c1);
        let mut wu = std::mem::take(&mut self.work.c2);
        let mut w2t = std::mem::take(&mut self.work.c3);
        let mut b = std::mem::take(&mut self.rhs_b);
        b.fill(0.0);
        for i in 0..self.cones.len() {
            with_cone_dim!(self.dims[i], |n| {
                let (o, bo) = (self.offsets[i], self.block_offsets[i]);
                let (r, blk) = (o..o + n, bo..bo + n * n);
                let soc = self.soc[i];
                jordan::divide(soc, &self.lambda_sc[r.clone()], &self.d_s[r.clone()], &mut u[..n]);
                // b = G^T (z + W^{-2} (r_z + W u)) = G^T (z + W^{-1} u + W^{-2} r_z): z and
                // W^{-1} u cancel to O(|z|), not to O(|W^{-2}|), near the solution.
                mat_vec(&self.winv[blk.clone()], &u[..n], &mut wu[..n]);
                mat_vec(&self.w2[blk], &self.rz[r.clone()], &mut w2t[..n]);
                for ((o, zj), wj) in w2t[..n].iter_mut().zip(&self.z[r]).zip(&wu[..n]) {
                    *o += zj + wj;
                }
                self.add_g_transpose(i, &w2t[..n], &mut b);
            })
        }
        // The step's LQ: stage gradients at v, control terms b + 2 V v, target goal - x_K(v).
        let v2 = model.problem.control_weight();
        for t in 0..self.horizon {
            for a in 0..nu {
                let j = t * nu + a;
                let cv: f64 = (0..nu).map(|c| 2.0 * v2[(a, c)] * self.v[t * nu + c]).sum();
                let g = if model.traj.has_input_grad { model.traj.input_grad[t][a] } else { 0.0 };
                let damped = model.damping * (self.v[j] - model.u[j]);
                self.extra.ru[t][a] = b[j] + cv + g + self.input_cross_grad[t][a] + damped;
            }
        }
        let lambda =
            self.lq.solve_factored(model.problem, &self.delta, Some(&self.extra), &self.zero_controls, Some(&self.target), &mut self.dv);
        let lambda = match lambda {
            Some(l) if refine => self.refine(model, l, &b),
            other => other,
        };
        self.rhs_b = b;
        let Some(lambda) = lambda else {
            (self.work.c1, self.work.c2, self.work.c3) = (u, wu, w2t);
            return None;
        };
        // Reused: gdv in wu, ds in w2t, inner in c4.
        let (mut gdv, mut ds) = (wu, w2t);
        let mut inner = std::mem::take(&mut self.work.c4);
        for i in 0..self.cones.len() {
            with_cone_dim!(self.dims[i], |n| {
                let (o, bo) = (self.offsets[i], self.block_offsets[i]);
                let (r, blk) = (o..o + n, bo..bo + n * n);
                self.g_times(i, &self.dv, &mut gdv[..n]);
                let winv = &self.winv[blk];
                let soc = self.soc[i];
                // ds = -r_z - G dv (the primal residual's own equation), then dz from
                // the linearised complementarity W dz + W^{-1} ds = lambda \ d_s: both
                // without the round-off of W^{-2} (condition ~ 1 / mu^2) near the solution.
                for a in 0..n {
                    ds[a] = -self.rz[r.start + a] - gdv[a];
                }
                jordan::divide(soc, &self.lambda_sc[r.clone()], &self.d_s[r.clone()], &mut u[..n]);
                mat_vec(winv, &ds[..n], &mut inner[..n]);
                for (x, ua) in inner[..n].iter_mut().zip(&u[..n]) {
                    *x = ua - *x;
                }
                let (ds_out, dz_out) = if affine { (&mut self.ds_aff, &mut self.dz_aff) } else { (&mut self.ds, &mut self.dz) };
                ds_out[r.clone()].copy_from_slice(&ds[..n]);
                mat_vec(winv, &inner[..n], &mut dz_out[r]);
            })
        }
        (self.work.c1, self.work.c2, self.work.c3, self.work.c4) = (u, gdv, ds, inner);
        Some(lambda)
    }

    /// The largest step in [0, 1] keeping s and z in the cones, times `fraction`.
    fn step_length(&self, ds: &[f64], dz: &[f64], fraction: f64) -> f64 {
        let mut alpha = 1.0f64 / fraction;
        for i in 0..self.cones.len() {
            with_cone_dim!(self.dims[i], |n| {
                let r = self.offsets[i]..self.offsets[i] + n;
                let soc = self.soc[i];
                alpha = jordan::max_step(soc, &self.s[r.clone()], &ds[r.clone()], alpha);
                alpha = jordan::max_step(soc, &self.z[r.clone()], &dz[r], alpha);
            })
        }
        (fraction * alpha).min(1.0)
    }

    /// The cones' degree sum (mu's divisor).
    fn degree(&self) -> f64 {
        self.cones.len().max(1) as f64
    }

    /// One step of iterative refinement of the Newton step (`self.dv`,
    /// `lambda`): the LQ's residual grad M(v + dv) + D dv + b + C^T lambda and
    /// x_K(v + dv) - goal, removed by a second solve with the same curvature.
    fn refine(&mut self, model: &QpModel<'_>, lambda: DVector<f64>, b: &[f64]) -> Option<DVector<f64>> {
        let (nu, k) = (self.nu, self.horizon);
        let mut trial = std::mem::take(&mut self.work.v1);
        let mut res = std::mem::take(&mut self.work.v2);
        let mut delta = std::mem::take(&mut self.work.v3);
        for ((t, a), d) in trial.iter_mut().zip(&self.v).zip(&self.dv) {
            *t = a + d;
        }
        // The model's gradient and x_K at v + dv.
        let mut xk = std::mem::replace(&mut self.xk, DVector::zeros(0));
        self.scratch.model_gradient(model, &trial, &mut res, &mut xk);
        model.terminal.add_multiplier_term(lambda.as_slice(), &mut res);
        // D dv: ruu holds the barrier's curvature D plus the damping's mu I,
        // which the model's gradient at v + dv already carries.
        for t in 0..k {
            let ruu = &self.extra.ruu[t];
            for a in 0..nu {
                let j = t * nu + a;
                let d: f64 = (0..nu).map(|c| ruu[(a, c)] * self.dv[t * nu + c]).sum::<f64>() - model.damping * self.dv[j];
                res[j] += d + b[j];
            }
        }
        // The terminal target goal - x_K(v + dv) (on the goal's components), in xk.
        self.target_scratch.copy_from(&xk);
        model.problem.goal_residual(self.target_scratch.as_slice(), xk.as_mut_slice());
        // The current stage gradients and control terms are set aside (swapped, not copied).
        std::mem::swap(&mut self.delta.stage_grad, &mut self.work.saved_grad);
        std::mem::swap(&mut self.extra.ru, &mut self.work.saved_ru);
        self.delta.stage_grad.iter_mut().for_each(|g| g.fill(0.0));
        for t in 0..k {
            for a in 0..nu {
                self.extra.ru[t][a] = res[t * nu + a];
            }
        }
        let dl = self.lq.solve_factored(model.problem, &self.delta, Some(&self.extra), &self.zero_controls, Some(&xk), &mut delta);
        std::mem::swap(&mut self.delta.stage_grad, &mut self.work.saved_grad);
        std::mem::swap(&mut self.extra.ru, &mut self.work.saved_ru);
        if dl.is_some() {
            for (d, e) in self.dv.iter_mut().zip(&delta) {
                *d += e;
            }
        }
        self.xk = xk;
        (self.work.v1, self.work.v2, self.work.v3) = (trial, res, delta);
        Some(lambda + dl?)
    }

    /// Writes the model's stage gradients at `self.v` into `self.delta` and
    /// goal - x_K(v) into `self.target`.
    fn recentre(&mut self, model: &QpModel<'_>) {
        self.scratch.stage_gradients(model, &self.v, &mut self.delta.stage_grad, &mut self.xk);
        model.problem.goal_residual(self.xk.as_slice(), self.target.as_mut_slice());
        // The control side of the dynamics' state-control curvature at v:
        // d/dv_t of dy_t^T P_t dv_t = P_t^T dy_t(v) (zero at t = 0, dy_0 = 0).
        for (t, g) in self.input_cross_grad.iter_mut().enumerate() {
            match model.input_cross {
                Some(p) if t >= 1 => g.gemv_tr(1.0, &p[t], &self.scratch.dy[t], 0.0),
                _ => g.fill(0.0),
            }
        }
    }

    /// The QP model's gradient at `self.v` into `self.grad` (adjoint pass through the linearised dynamics).
    fn model_gradient(&mut self, model: &QpModel<'_>) {
        self.scratch.model_gradient(model, &self.v, &mut self.grad, &mut self.xk);
    }

    /// |grad + C^T lambda + G^T z|_inf and the scale it is judged against
    /// (the largest of its three terms, at least 1).
    fn dual_residual(&mut self, model: &QpModel<'_>) -> (f64, f64) {
        self.model_gradient(model);
        let inf = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let mut terminal = std::mem::take(&mut self.work.v1);
        terminal.fill(0.0);
        model.terminal.add_multiplier_term(self.lambda.as_slice(), &mut terminal);
        let mut bounds = std::mem::take(&mut self.work.v2);
        bounds.fill(0.0);
        for i in 0..self.cones.len() {
            let r = self.range(i);
            self.add_g_transpose(i, &self.z[r], &mut bounds);
        }
        let scale = inf(&self.grad).max(inf(&terminal)).max(inf(&bounds)).max(1.0);
        let residual = (0..self.grad.len()).fold(0.0f64, |m, j| m.max((self.grad[j] + terminal[j] + bounds[j]).abs()));
        (self.work.v1, self.work.v2) = (terminal, bounds);
        (residual, scale)
    }

    /// s inside the cones at the start's distance from the bounds (at least
    /// `margin`), z the cones' identity. Nothing is carried over from an earlier solve (the terminal multiplier
    /// starts at zero): the same QP gives the same answer whatever the
    /// workspace's history.
    fn start(&mut self, u: &[f64], margin: f64) {
        self.v.copy_from_slice(u);
        self.lambda.fill(0.0);
        let mut gv = std::mem::take(&mut self.work.c1);
        for i in 0..self.cones.len() {
            let r = self.range(i);
            self.g_times(i, &self.v, &mut gv);
            for (k, j) in r.clone().enumerate() {
                self.s[j] = self.h[j] - gv[k];
                self.z[j] = if k == 0 { 1.0 } else { 0.0 };
            }
            let j0 = r.start;
            match self.cones[i] {
                Cone::Ball { .. } => {
                    let tail = (r.start + 1..r.end).map(|j| self.s[j] * self.s[j]).sum::<f64>().sqrt();
                    self.s[j0] = self.s[j0].max(tail + margin);
                }
                Cone::Side { .. } => self.s[j0] = self.s[j0].max(margin),
            }
        }
        self.work.c1 = gv;
    }
}

impl RiccatiIpm {
    /// The QP solved in one Riccati solve when its active set is known: with
    /// box bounds only, the sides the linearisation point `model.u` lies on
    /// (a function of the QP's data alone, so the answer does not depend on
    /// the backend's history) are held by a stiff penalty, the rest of the
    /// LQ solved exactly; the held controls are then set on their bounds,
    /// their duals read off the dual residual, and the point kept only when
    /// every dual is non-negative, every other side holds and the relative
    /// error meets the tolerance. Near an SQP's solution, where the active
    /// set no longer changes, this replaces the interior-point iterations
    /// and lands on the bounds exactly (no interior offset). False (the
    /// interior-point method then runs) otherwise.
    fn polish(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> bool {
        if self.cones.is_empty() {
            return false;
        }
        let nu = self.nu;
        let v2 = model.problem.control_weight();
        let curvature = model.hess.iter().map(|h| h.amax()).fold(2.0 * v2.amax(), f64::max).max(1.0);
        let rho = POLISH_PENALTY * curvature;
        for t in 0..self.horizon {
            // The damping's curvature (its gradient is 0 at v = u).
            self.extra.ruu[t].fill_with_identity();
            self.extra.ruu[t] *= model.damping;
        }
        let mut held = 0usize;
        self.z.fill(0.0);
        for c in &self.cones {
            if let Cone::Side { var, bound, row, .. } = *c {
                if (model.u[var] - bound).abs() <= POLISH_ACTIVE * bound.abs().max(1.0) {
                    self.extra.ruu[var / nu][(var % nu, var % nu)] += rho;
                    // Marks the side held (its dual is read off below).
                    self.z[row] = 1.0;
                    held += 1;
                }
            }
        }
        if held == 0 {
            return false;
        }
        self.v.copy_from_slice(model.u);
        self.recentre(model);
        for t in 0..self.horizon {
            for a in 0..nu {
                let cv: f64 = (0..nu).map(|c| 2.0 * v2[(a, c)] * self.v[t * nu + c]).sum();
                let g = if model.traj.has_input_grad { model.traj.input_grad[t][a] } else { 0.0 };
                self.extra.ru[t][a] = cv + g + self.input_cross_grad[t][a];
            }
        }
        for c in &self.cones {
            if let Cone::Side { var, bound, row, .. } = *c {
                if self.z[row] > 0.0 {
                    self.extra.ru[var / nu][var % nu] += rho * (model.u[var] - bound);
                }
            }
        }
        if !self.lq.factor(model.problem, model.traj, Some(&self.extra)) {
            return false;
        }
        let Some(lambda) =
            self.lq.solve_factored(model.problem, &self.delta, Some(&self.extra), &self.zero_controls, Some(&self.target), &mut self.dv)
        else {
            return false;
        };
        for (v, d) in self.v.iter_mut().zip(&self.dv) {
            *v += d;
        }
        // The held controls on their bounds; every other side, and every
        // ball (never held), must hold.
        for c in &self.cones {
            match *c {
                Cone::Side { var, bound, sign, row } => {
                    if self.z[row] > 0.0 {
                        // A held control the penalty could not keep on its
                        // bound: the LQ needs it elsewhere (an infeasible hold).
                        if (self.v[var] - bound).abs() > POLISH_ACTIVE * bound.abs().max(1.0) {
                            return false;
                        }
                        self.v[var] = bound;
                    } else if sign * (self.v[var] - bound) > 0.0 {
                        return false;
                    }
                }
                Cone::Ball { stage, radius, .. } => {
                    let norm = self.v[stage * nu..(stage + 1) * nu].iter().map(|x| x * x).sum::<f64>().sqrt();
                    if !(norm < radius) {
                        return false;
                    }
                }
            }
        }
        if self.v.iter().any(|x| !x.is_finite()) {
            return false;
        }
        // The duals that zero the dual residual on the held controls:
        // grad + C^T lambda + sign z = 0 there.
        self.lambda.copy_from(&lambda);
        self.model_gradient(model);
        let mut stationarity = std::mem::take(&mut self.work.v1);
        stationarity.copy_from_slice(&self.grad);
        model.terminal.add_multiplier_term(self.lambda.as_slice(), &mut stationarity);
        for i in 0..self.cones.len() {
            if let Cone::Side { var, sign, row, .. } = self.cones[i] {
                if self.z[row] > 0.0 {
                    self.z[row] = -sign * stationarity[var];
                }
            }
        }
        self.work.v1 = stationarity;
        if self.z.iter().any(|&z| z < 0.0) {
            return false;
        }
        // The terminal constraint at the held controls (model_gradient left x_K(v) in xk).
        self.target_scratch.copy_from(&self.xk);
        model.problem.goal_residual(self.target_scratch.as_slice(), self.xk.as_mut_slice());
        let scale = self.target_scratch.amax().max(1.0);
        if !(self.xk.amax() <= self.tolerance * scale) {
            return false;
        }
        let mut gv = std::mem::take(&mut self.work.c1);
        for i in 0..self.cones.len() {
            let r = self.range(i);
            self.g_times(i, &self.v, &mut gv);
            for (k, j) in r.enumerate() {
                self.s[j] = self.h[j] - gv[k];
            }
            if !self.soc[i] {
                self.s[self.offsets[i]] = self.s[self.offsets[i]].max(0.0);
            }
        }
        self.work.c1 = gv;
        if !(self.relative_error(model) <= self.tolerance) {
            return false;
        }
        step.iterations = 1;
        step.controls.copy_from_slice(&self.v);
        step.terminal_multiplier.copy_from_slice(self.lambda.as_slice());
        step.bound_duals.copy_from_slice(&self.z);
        true
    }
}

impl RiccatiIpm {
    /// The NT scaling of every cone at (s, z); false when one left its cone.
    fn scale_cones(&mut self) -> bool {
        for i in 0..self.cones.len() {
            let ok = with_cone_dim!(self.dims[i], |n| {
                let (o, bo) = (self.offsets[i], self.block_offsets[i]);
                let (r, blk) = (o..o + n, bo..bo + n * n);
                let soc = self.soc[i];
                let (s, z) = (&self.s[r.clone()], &self.z[r.clone()]);
                nt_scaling(soc, s, z, &mut self.w[blk.clone()], &mut self.winv[blk], &mut self.lambda_sc[r], &mut self.work.c1[..n])
            });
            if !ok {
                return false;
            }
        }
        true
    }

    /// d_s = -lambda o lambda (predictor), or with Mehrotra's correction
    /// - (W^{-1} ds_a) o (W dz_a) + sigma mu e (corrector, `centring` = Some(sigma mu)).
    fn complementarity_rhs(&mut self, centring: Option<f64>) {
        let mut tmp = std::mem::take(&mut self.work.c1);
        let mut tmp2 = std::mem::take(&mut self.work.c2);
        let mut a = std::mem::take(&mut self.work.c3);
        let mut bz = std::mem::take(&mut self.work.c4);
        for i in 0..self.cones.len() {
            with_cone_dim!(self.dims[i], |n| {
                let (o, bo) = (self.offsets[i], self.block_offsets[i]);
                let (r, blk) = (o..o + n, bo..bo + n * n);
                let soc = self.soc[i];
                jordan::product(soc, &self.lambda_sc[r.clone()], &self.lambda_sc[r.clone()], &mut tmp[..n]);
                tmp2[..n].iter_mut().for_each(|v| *v = 0.0);
                if centring.is_some() {
                    mat_vec(&self.winv[blk.clone()], &self.ds_aff[r.clone()], &mut a[..n]);
                    mat_vec(&self.w[blk], &self.dz_aff[r.clone()], &mut bz[..n]);
                    jordan::product(soc, &a[..n], &bz[..n], &mut tmp2[..n]);
                }
                for (k, j) in r.enumerate() {
                    let shift = if k == 0 { centring.unwrap_or(0.0) } else { 0.0 };
                    self.d_s[j] = -tmp[k] - tmp2[k] + shift;
                }
            })
        }
        (self.work.c1, self.work.c2, self.work.c3, self.work.c4) = (tmp, tmp2, a, bz);
    }

    /// Mehrotra's centring sigma from the affine step.
    fn centring(&self, mu: f64) -> f64 {
        let alpha = self.step_length(&self.ds_aff, &self.dz_aff, 1.0);
        let mu_aff = (0..self.rows).map(|j| (self.s[j] + alpha * self.ds_aff[j]) * (self.z[j] + alpha * self.dz_aff[j])).sum::<f64>()
            / self.degree();
        if mu > 0.0 {
            (mu_aff / mu).clamp(0.0, 1.0).powi(3)
        } else {
            0.0
        }
    }

    /// Moves (v, s, z, lambda) by `alpha` along the corrector's direction.
    fn take_step(&mut self, alpha: f64, lambda: DVector<f64>) {
        for j in 0..self.v.len() {
            self.v[j] += alpha * self.dv[j];
        }
        for j in 0..self.rows {
            self.s[j] += alpha * self.ds[j];
            self.z[j] += alpha * self.dz[j];
        }
        if alpha >= 1.0 {
            self.lambda = lambda;
        } else {
            for (l, n) in self.lambda.iter_mut().zip(lambda.iter()) {
                *l += alpha * (n - *l);
            }
        }
    }

    /// The relative error at the iterate: the dual residual and the gap over
    /// the dual scale, the primal residual over the bounds' own scale
    /// (max(1, |h|)): an infeasible QP's multipliers grow without bound, and
    /// must not make its primal residual look small.
    fn relative_error(&mut self, model: &QpModel<'_>) -> f64 {
        self.primal_residual();
        let primal = self.rz.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let h_scale = self.h.iter().fold(1.0f64, |m, x| m.max(x.abs()));
        let gap = self.s.iter().zip(&self.z).map(|(a, b)| a * b).sum::<f64>();
        let (dual, scale) = self.dual_residual(model);
        (dual / scale).max(primal / h_scale).max(gap.abs() / scale)
    }
}

impl RiccatiIpm {
    /// The last Newton system's state gains into `step` (the barrier's
    /// curvature on the active bounds in them: a state off its prediction
    /// moves the controls along the bounds, hardly across them).
    fn export_gains(&mut self, step: &mut QpStep) {
        self.lq.export_gains(&mut step.gains);
        step.has_gains = true;
    }
}

impl QpBackend for RiccatiIpm {
    fn solve(&mut self, model: &QpModel<'_>, step: &mut QpStep) -> Result<QpOutcome> {
        debug_assert_eq!(step.bound_duals.len(), self.rows);
        self.start(model.u, 1e-2);
        // The Jacobians and the model's curvature are the QP's: copied (the
        // cross blocks folded) once for all its Newton systems.
        self.lq.load(model.traj, model.hess, model.cross, model.input_cross);
        for t in 0..self.horizon {
            self.delta.a[t].copy_from(&model.traj.a[t]);
            self.delta.b[t].copy_from(&model.traj.b[t]);
        }
        step.has_gains = false;
        if self.polish(model, step) {
            self.export_gains(step);
            return Ok(QpOutcome::Solved);
        }
        self.start(model.u, 1e-2);
        let mut best = f64::INFINITY;
        // Whether the last factorisation is the best iterate's (its gains go with the step).
        let mut last_is_best = false;
        let mut failure = None;
        for iteration in 1..=self.max_iterations {
            step.iterations = iteration;
            self.primal_residual();
            if !self.scale_cones() {
                failure = Some(format!("left the cone at iteration {iteration}"));
                break;
            }
            let mu = self.s.iter().zip(&self.z).map(|(a, b)| a * b).sum::<f64>() / self.degree();
            // Near the solution the barrier's curvature (~ 1 / mu) costs the
            // Riccati solve its accuracy: refine the corrector's step once.
            let refine = best < 1e-6;
            if !self.factor_iteration(model) {
                failure = Some("the LQ solve broke down (indefinite model)".into());
                break;
            }
            self.recentre(model);
            self.complementarity_rhs(None);
            if self.direction(model, true, false).is_none() {
                failure = Some("the LQ solve broke down (indefinite model)".into());
                break;
            }
            let sigma = self.centring(mu);
            self.complementarity_rhs(Some(sigma * mu));
            let Some(lambda) = self.direction(model, false, refine) else {
                failure = Some("the LQ solve broke down (indefinite model)".into());
                break;
            };
            let alpha = self.step_length(&self.ds, &self.dz, STEP_TO_BOUNDARY);
            self.take_step(alpha, lambda);
            let error = self.relative_error(model);
            last_is_best = error.is_finite() && error < best;
            if last_is_best {
                best = error;
                step.controls.copy_from_slice(&self.v);
                step.terminal_multiplier.copy_from_slice(self.lambda.as_slice());
                step.bound_duals.copy_from_slice(&self.z);
            }
            if error <= self.tolerance {
                self.export_gains(step);
                return Ok(QpOutcome::Solved);
            }
            // The Newton systems lose accuracy as mu -> 0 (the barrier's
            // curvature grows like 1 / mu): once the error stops falling, the
            // best iterate stands if it meets the acceptable tolerance.
            if !(alpha > 1e-10) || self.v.iter().any(|x| !x.is_finite()) || error > 100.0 * best {
                break;
            }
        }
        if best <= ACCEPTABLE {
            if failure.is_none() && last_is_best {
                // (After a breakdown the last factorisation is partial, and
                // after a worse last iterate it is not the step's: no gains.)
                self.export_gains(step);
            }
            return Ok(QpOutcome::Solved);
        }
        let why = failure.unwrap_or_else(|| format!("stopped at a relative error of {best:.1e}"));
        Ok(QpOutcome::Failed(format!("Riccati IPM: {why}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::Trajectory;
    use crate::problem::PlanningProblem;
    use crate::solver::backend::{CondensedQp, SparseQp};
    use crate::solver::settings::SqpSettings;
    use crate::solver::terminal::TerminalJacobian;
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    fn random(rng: &mut SmallRng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
    }

    /// A random convex LQ model (with cross blocks) at controls `u` whose
    /// bound-free solution leaves the control set.
    fn model_data(seed: u64, k: usize) -> (Trajectory, Vec<f64>) {
        let (nx, nu) = (2, 2);
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut traj = Trajectory::new(nx, nu, k);
        for t in 0..k {
            traj.a[t] = DMatrix::identity(nx, nx);
            traj.b[t] = DMatrix::identity(nx, nu);
            let l = random(&mut rng, nx, nx);
            traj.stage_hess[t] = &l * l.transpose() * 3.0;
            traj.stage_grad[t] = (random(&mut rng, nx, 1) * 4.0).column(0).into_owned();
            if t >= 1 && seed % 2 == 1 {
                let l = random(&mut rng, nx, nx);
                let h = &l * l.transpose();
                traj.stage_hess[t - 1] += 0.25 * &h;
                traj.stage_hess[t] += 0.25 * &h;
                traj.stage_cross[t] = 0.25 * &h;
                traj.has_cross = true;
            }
        }
        let u: Vec<f64> = (0..k * nu).map(|_| rng.random_range(-0.2..0.2)).collect();
        traj.states[0] = DVector::from_vec(vec![0.0, 0.0]);
        for t in 0..k {
            traj.states[t + 1] = &traj.states[t] + DVector::from_column_slice(&u[t * nu..(t + 1) * nu]);
        }
        (traj, u)
    }

    /// With the dynamics' state-control curvature (the exact model of a
    /// nonlinear robot: an x_t-u_t block P_t per stage) and active bounds,
    /// the same solution as Clarabel on the condensed form, in as few
    /// iterations as without it. The Newton systems once left out P_t^T
    /// dy_t(v) from the control gradient: the method then stalled at a
    /// relative error proportional to |v - u|.
    #[test]
    fn matches_the_condensed_qp_with_state_control_curvature() {
        let k = 12;
        for seed in 0..6u64 {
            let problem = if seed % 2 == 0 {
                PlanningProblem::light_dark().unwrap().with_control_bound(0.5).unwrap()
            } else {
                PlanningProblem::light_dark()
                    .unwrap()
                    .with_control_box(DVector::from_vec(vec![-0.3, -0.4]), DVector::from_vec(vec![0.45, 0.3]))
                    .unwrap()
            };
            let (mut traj, u) = model_data(2 * seed, k);
            let mut rng = SmallRng::seed_from_u64(100 + seed);
            for t in 0..k {
                traj.stage_hess[t] += DMatrix::identity(2, 2);
                traj.input_cross[t] = if t >= 1 { random(&mut rng, 2, 2) * 0.3 } else { DMatrix::zeros(2, 2) };
            }
            traj.has_input_cross = true;
            let mut problem = problem;
            problem.set_goal(traj.states[0].clone() + DVector::from_vec(vec![0.8, -0.6])).unwrap();
            let mut terminal = TerminalJacobian::new(2, 2, k);
            terminal.compute(&traj);
            // dJ/du at u for the condensed form (the IPM takes it from the stage gradients).
            let zeros = vec![0.0; k * 2];
            let mut grad = vec![0.0; k * 2];
            let mut model = QpModel {
                problem: &problem,
                traj: &traj,
                hess: &traj.stage_hess,
                cross: None,
                input_cross: Some(&traj.input_cross[..]),
                grad: &zeros,
                u: &u,
                terminal: &terminal,
                damping: 0.0,
            };
            RolloutScratch::new(2, 2, k).model_gradient(&model, &u, &mut grad, &mut DVector::zeros(2));
            model.grad = &grad;
            let rows = problem.control_set().rows(k);
            let settings = SqpSettings::default();
            let mut reference = QpStep::new(2, k * 2, rows.len());
            let mut condensed = CondensedQp::new(&problem, k, &rows, &settings).unwrap();
            assert_eq!(condensed.solve(&model, &mut reference).unwrap(), QpOutcome::Solved, "seed {seed}: Clarabel");
            let mut ours = QpStep::new(2, k * 2, rows.len());
            let mut ipm = RiccatiIpm::new(2, 2, k, &rows, 1e-10, 60);
            assert_eq!(ipm.solve(&model, &mut ours).unwrap(), QpOutcome::Solved, "seed {seed}");
            eprintln!("seed {seed}: {} iterations (Clarabel {})", ours.iterations, reference.iterations);
            assert!(ours.iterations <= 25, "seed {seed}: {} iterations", ours.iterations);
            let active = rows.dual_terms(&reference.bound_duals, &reference.controls, &mut vec![0.0; k * 2]);
            assert!(active.is_finite());
            assert!(reference.bound_duals.iter().any(|z| *z > 1e-3), "seed {seed}: a bound is active");
            for j in 0..k * 2 {
                assert!(
                    (ours.controls[j] - reference.controls[j]).abs() < 1e-5,
                    "seed {seed} v[{j}]: {} vs {}",
                    ours.controls[j],
                    reference.controls[j]
                );
            }
        }
    }

    /// A QP linearised at a point on its solution's active bounds is solved
    /// by the polishing step alone (one iteration), to Clarabel's answer; a
    /// wrong guess (a side held that is not active) falls back to the
    /// interior-point method and still finds it.
    #[test]
    fn a_qp_at_its_active_bounds_is_polished_in_one_solve() {
        let k = 12;
        let (lo, hi) = (DVector::from_vec(vec![-0.3, -0.4]), DVector::from_vec(vec![0.45, 0.3]));
        for seed in [0u64, 2, 4, 6] {
            let mut problem = PlanningProblem::light_dark().unwrap().with_control_box(lo.clone(), hi.clone()).unwrap();
            let (traj, u) = model_data(seed, k);
            problem.set_goal(traj.states[0].clone() + DVector::from_vec(vec![0.8, -0.6])).unwrap();
            let rows = problem.control_set().rows(k);
            let settings = SqpSettings::default();
            // The same quadratic re-centred at controls `at`: states rolled out, stage gradients shifted by H dy.
            let recentred = |at: &[f64]| {
                let mut t2 = traj.clone();
                for t in 0..k {
                    t2.states[t + 1] = &t2.states[t] + DVector::from_column_slice(&at[t * 2..t * 2 + 2]);
                    let dy = &t2.states[t + 1] - &traj.states[t + 1];
                    t2.stage_grad[t] = &traj.stage_grad[t] + &traj.stage_hess[t] * dy;
                }
                t2
            };
            let solve = |at: &[f64], ipm: &mut RiccatiIpm| {
                let t2 = recentred(at);
                let mut terminal = TerminalJacobian::new(2, 2, k);
                terminal.compute(&t2);
                let zeros = vec![0.0; k * 2];
                let mut grad = vec![0.0; k * 2];
                let mut model = QpModel {
                    problem: &problem,
                    traj: &t2,
                    hess: &t2.stage_hess,
                    cross: None,
                    input_cross: None,
                    grad: &zeros,
                    u: at,
                    terminal: &terminal,
                    damping: 0.0,
                };
                RolloutScratch::new(2, 2, k).model_gradient(&model, at, &mut grad, &mut DVector::zeros(2));
                model.grad = &grad;
                let mut reference = QpStep::new(2, k * 2, rows.len());
                let mut condensed = CondensedQp::new(&problem, k, &rows, &settings).unwrap();
                assert_eq!(condensed.solve(&model, &mut reference).unwrap(), QpOutcome::Solved);
                let mut ours = QpStep::new(2, k * 2, rows.len());
                assert_eq!(ipm.solve(&model, &mut ours).unwrap(), QpOutcome::Solved, "seed {seed}");
                (ours, reference)
            };
            let mut ipm = RiccatiIpm::new(2, 2, k, &rows, 1e-10, 60);
            let (first, _) = solve(&u, &mut ipm);
            assert!(first.iterations > 1, "seed {seed}: the start is off the bounds");
            // On the first solution's bounds: the active sides, exactly.
            let mut at = first.controls.clone();
            let mut active = 0;
            for (j, v) in at.iter_mut().enumerate() {
                let (l, h) = (lo[j % 2], hi[j % 2]);
                if (*v - h).abs() < 1e-6 {
                    *v = h;
                    active += 1;
                } else if (*v - l).abs() < 1e-6 {
                    *v = l;
                    active += 1;
                }
            }
            assert!(active > 0, "seed {seed}: some bound is active");
            let (polished, reference) = solve(&at, &mut ipm);
            assert_eq!(polished.iterations, 1, "seed {seed}: polished");
            for j in 0..k * 2 {
                assert!((polished.controls[j] - reference.controls[j]).abs() < 1e-7, "seed {seed} v[{j}]");
                assert!(polished.controls[j] >= lo[j % 2] && polished.controls[j] <= hi[j % 2], "seed {seed} v[{j}] in the box");
            }
            // A side held that is not active: the guess fails, the IPM finds the same solution.
            let free = (0..k * 2).find(|&j| at[j] > lo[j % 2] + 0.05 && at[j] < hi[j % 2] - 0.05).unwrap();
            let mut wrong = at.clone();
            wrong[free] = hi[free % 2];
            let (fallback, reference) = solve(&wrong, &mut ipm);
            assert!(fallback.iterations > 1, "seed {seed}: the wrong guess is refused");
            for j in 0..k * 2 {
                assert!((fallback.controls[j] - reference.controls[j]).abs() < 1e-5, "seed {seed} v[{j}] after the fallback");
            }
        }
    }

    /// Same solution as Clarabel on the lifted form, with the ball and with a box.
    #[test]
    fn matches_clarabel_on_bounded_models() {
        let k = 12;
        for seed in 0..8u64 {
            let mut problem = PlanningProblem::light_dark().unwrap().with_control_bound(0.5).unwrap();
            if seed >= 4 {
                problem = problem.with_control_box(DVector::from_vec(vec![-0.3, -0.4]), DVector::from_vec(vec![0.45, 0.3])).unwrap();
            }
            if seed % 2 == 1 {
                // A (far) penalty, so that the lifted form's pattern holds the cross blocks.
                let mut pen = crate::cost::ObstaclePenalty::new(2).unwrap();
                pen.add_axis_aligned(DVector::from_vec(vec![50.0, 50.0]), &[1.0, 1.0], 1.0).unwrap();
                problem = problem.with_penalty(std::sync::Arc::new(pen)).unwrap();
            }
            let (traj, u) = model_data(seed, k);
            // A goal the bounds let us reach: the rollout of a feasible sequence.
            let goal = traj.states[0].clone() + DVector::from_vec(vec![0.8, -0.6]);
            problem.set_goal(goal).unwrap();
            let mut terminal = TerminalJacobian::new(2, 2, k);
            terminal.compute(&traj);
            let grad = vec![0.0; k * 2];
            let hess = traj.stage_hess.clone();
            let cross = traj.stage_cross.clone();
            let model = QpModel {
                problem: &problem,
                traj: &traj,
                hess: &hess,
                cross: traj.has_cross.then_some(&cross[..]),
                input_cross: None,
                grad: &grad,
                u: &u,
                terminal: &terminal,
                damping: 0.0,
            };
            let rows = problem.control_set().rows(k);
            let settings = SqpSettings::default();
            let mut reference = QpStep::new(2, k * 2, rows.len());
            let mut sparse = SparseQp::new(&problem, k, &rows, &settings).unwrap();
            assert_eq!(sparse.solve(&model, &mut reference).unwrap(), QpOutcome::Solved, "seed {seed}: Clarabel");
            let mut ours = QpStep::new(2, k * 2, rows.len());
            let mut ipm = RiccatiIpm::new(2, 2, k, &rows, 1e-10, 60);
            let outcome = ipm.solve(&model, &mut ours).unwrap();
            assert_eq!(outcome, QpOutcome::Solved, "seed {seed}");
            // The same QP again on the used backend: bitwise the same answer.
            let mut again = QpStep::new(2, k * 2, rows.len());
            assert_eq!(ipm.solve(&model, &mut again).unwrap(), QpOutcome::Solved);
            assert_eq!(again.controls, ours.controls, "seed {seed}: the backend's history changed the answer");
            assert_eq!(again.terminal_multiplier, ours.terminal_multiplier);
            let active = reference.controls.chunks(2).filter(|v| (v[0] * v[0] + v[1] * v[1]).sqrt() > 0.5 - 1e-6).count();
            assert!(active > 0 || seed >= 4, "seed {seed}: the ball is active somewhere");
            let dmax = (0..k * 2).map(|j| (ours.controls[j] - reference.controls[j]).abs()).fold(0.0, f64::max);
            let zmax = ours.bound_duals.iter().zip(&reference.bound_duals).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            eprintln!("seed {seed}: |dv| {dmax:.2e} |dz| {zmax:.2e} iterations {} vs Clarabel {}", ours.iterations, reference.iterations);
            for j in 0..k * 2 {
                assert!(
                    (ours.controls[j] - reference.controls[j]).abs() < 1e-5,
                    "seed {seed} v[{j}]: {} vs {}",
                    ours.controls[j],
                    reference.controls[j]
                );
            }
            for i in 0..2 {
                let (a, b) = (ours.terminal_multiplier[i], reference.terminal_multiplier[i]);
                assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "seed {seed} lambda[{i}]: {a} vs {b}");
            }
            // The bounds' stationarity terms A_c^T z (the split of z between a ball and a
            // box side active at the same control is not unique).
            let (mut ta, mut tb) = (vec![0.0; k * 2], vec![0.0; k * 2]);
            let ca = rows.dual_terms(&ours.bound_duals, &ours.controls, &mut ta);
            let cb = rows.dual_terms(&reference.bound_duals, &reference.controls, &mut tb);
            for j in 0..k * 2 {
                assert!((ta[j] - tb[j]).abs() < 1e-4 * (1.0 + tb[j].abs()), "seed {seed} A^T z [{j}]: {} vs {}", ta[j], tb[j]);
            }
            assert!(ca < 1e-8 && cb < 1e-7, "seed {seed}: complementarity {ca:.1e} (Clarabel {cb:.1e})");
        }
    }
    /// A damped QP (the Levenberg-Marquardt term mu/2 |v - u|^2 of the steps
    /// of nonlinear models): the interior-point method, Clarabel on the
    /// condensed and on the sparse form, and (no bound active) the bound-free
    /// Riccati solve give the same solution; a larger mu a shorter step. The
    /// interior-point method's refinement once counted the damping's
    /// curvature twice (it failed on every damped QP with active bounds).
    #[test]
    fn a_damped_qp_is_solved_alike_by_every_backend() {
        let k = 12;
        for seed in 0..4u64 {
            for (bound, active) in [(0.5, true), (100.0, false)] {
                let mut problem = PlanningProblem::light_dark().unwrap().with_control_bound(bound).unwrap();
                let (traj, u) = model_data(2 * seed, k);
                problem.set_goal(traj.states[0].clone() + DVector::from_vec(vec![0.8, -0.6])).unwrap();
                let mut terminal = TerminalJacobian::new(2, 2, k);
                terminal.compute(&traj);
                let rows = problem.control_set().rows(k);
                let settings = SqpSettings::default();
                let zeros = vec![0.0; k * 2];
                let mut last = f64::INFINITY;
                for mu in [0.0, 0.5, 5.0] {
                    let mut model = QpModel {
                        problem: &problem,
                        traj: &traj,
                        hess: &traj.stage_hess,
                        cross: None,
                        input_cross: None,
                        grad: &zeros,
                        u: &u,
                        terminal: &terminal,
                        damping: mu,
                    };
                    // dJ/du at u for the condensed form (the damping's gradient is 0 there).
                    let mut grad = vec![0.0; k * 2];
                    RolloutScratch::new(2, 2, k).model_gradient(&model, &u, &mut grad, &mut DVector::zeros(2));
                    model.grad = &grad;
                    let mut reference = QpStep::new(2, k * 2, rows.len());
                    let mut condensed = CondensedQp::new(&problem, k, &rows, &settings).unwrap();
                    assert_eq!(condensed.solve(&model, &mut reference).unwrap(), QpOutcome::Solved, "seed {seed} mu {mu}");
                    let mut others = Vec::new();
                    let mut step = QpStep::new(2, k * 2, rows.len());
                    assert_eq!(SparseQp::new(&problem, k, &rows, &settings).unwrap().solve(&model, &mut step).unwrap(), QpOutcome::Solved);
                    others.push(("sparse", step.controls.clone()));
                    assert_eq!(
                        RiccatiIpm::new(2, 2, k, &rows, 1e-10, 60).solve(&model, &mut step).unwrap(),
                        QpOutcome::Solved,
                        "seed {seed} mu {mu}: IPM"
                    );
                    others.push(("ipm", step.controls.clone()));
                    if !active {
                        assert_eq!(RiccatiQp::new(2, 2, k).solve(&model, &mut step).unwrap(), QpOutcome::Solved);
                        others.push(("riccati", step.controls.clone()));
                    }
                    for (name, v) in &others {
                        for (j, (&a, &b)) in v.iter().zip(&reference.controls).enumerate() {
                            assert!((a - b).abs() < 1e-5, "seed {seed} mu {mu} {name} v[{j}]: {a} vs {b}");
                        }
                    }
                    assert_eq!(active, reference.bound_duals.iter().any(|z| *z > 1e-3), "seed {seed}: bounds active");
                    let length = reference.controls.iter().zip(&u).map(|(v, u)| (v - u) * (v - u)).sum::<f64>().sqrt();
                    assert!(length < last, "seed {seed} mu {mu}: step {length} after {last}");
                    last = length;
                }
            }
        }
    }
}
