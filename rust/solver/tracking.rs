//! A first guess for nonlinear dynamics: controls whose rollout follows a
//! sequence of target states (the straight line to the goal, or a global
//! route around the obstacles), by damped Gauss-Newton (Levenberg-Marquardt)
//! on the tracking error, window by window along the horizon.
//!
//! With linear dynamics the convex problem is solved from zero controls;
//! a nonholonomic model linearised at zero controls cannot move sideways (a
//! unicycle at v = 0: dx/domega = 0), so its QP from zero has no feasible
//! point. The tracking fit starts just off the centre of the control box
//! (zero when unbounded), which breaks that symmetry, and works with any
//! model that gives its Jacobians (the built-in ones or a Python one).

use nalgebra::{DMatrix, DVector};

use crate::models::angle::wrap_angle;
use crate::problem::PlanningProblem;

/// Steps optimised together: the fit is O(K W^2) instead of O(K^3).
const WINDOW: usize = 40;
/// Gauss-Newton iterations of a window's final fit, and of each start's first one.
const ITERATIONS: usize = 30;
const FIRST_STAGE_ITERATIONS: usize = 10;
/// Weight of the controls' energy against the tracking error.
const CONTROL_REGULARISATION: f64 = 1e-4;

/// The tracking error, relative to the route's length, at which a fit's
/// start is kept without trying the others.
const TRACKING_TOLERANCE: f64 = 1e-3;

/// The fit's tracking cost (its weights: 1 for the intermediate targets,
/// W for the last) of a rollout that misses every target by
/// `TRACKING_TOLERANCE` times the length of the window's route from `x0`
/// through `targets` (on `mask`'s components, angles wrapped; at least 1e-3).
fn tracking_tolerance(problem: &PlanningProblem, x0: &DVector<f64>, targets: &[DVector<f64>], mask: &[bool]) -> f64 {
    let angles = problem.angles();
    let mut length = 0.0;
    let mut prev = x0;
    for target in targets {
        let d2: f64 = (0..x0.len())
            .filter(|&i| mask[i])
            .map(|i| {
                let d = target[i] - prev[i];
                let d = if angles.contains(&i) { wrap_angle(d) } else { d };
                d * d
            })
            .sum();
        length += d2.sqrt();
        prev = target;
    }
    let miss = TRACKING_TOLERANCE * f64::max(length, 1e-3);
    let weights = (2 * targets.len()).saturating_sub(1) as f64;
    miss * miss * weights
}

/// Targets x_1..x_K on `mask`'s components: the straight line from `x0` to
/// the goal (angles along the shortest arc).
pub(crate) fn straight_line_targets(problem: &PlanningProblem, x0: &DVector<f64>, horizon: usize) -> Vec<DVector<f64>> {
    let mut residual = DVector::zeros(x0.len());
    problem.goal_residual(x0.as_slice(), residual.as_mut_slice());
    (1..=horizon).map(|t| x0 + &residual * (t as f64 / horizon as f64)).collect()
}

/// The starts of the fit: the centre of each control's box (zero without
/// one), nudged 1 % of the half-width off it, and that centre moved half the
/// half-width (0.5 without a box) up and down along each control in turn: a
/// unicycle facing away from its target needs a start that already turns,
/// since slowing down is a local minimum of the fit from a straight start.
fn start_controls(problem: &PlanningProblem) -> Vec<DVector<f64>> {
    let nu = problem.control_dim();
    let mut centre = DVector::zeros(nu);
    let mut half = DVector::from_element(nu, 1.0);
    for i in 0..nu {
        let (lo, hi) =
            (problem.control_lower().map_or(f64::NEG_INFINITY, |l| l[i]), problem.control_upper().map_or(f64::INFINITY, |h| h[i]));
        (centre[i], half[i]) = match (lo.is_finite(), hi.is_finite()) {
            (true, true) => (0.5 * (lo + hi), 0.5 * (hi - lo)),
            (true, false) => (lo + lo.abs().max(1.0), lo.abs().max(1.0)),
            (false, true) => (hi - hi.abs().max(1.0), hi.abs().max(1.0)),
            (false, false) => (0.0, 1.0),
        };
    }
    if let Some(r) = problem.u_max() {
        half.iter_mut().for_each(|h| *h = h.min(r));
    }
    let mut starts = vec![&centre + &half * 0.01];
    for i in 0..nu {
        for sign in [1.0, -1.0] {
            let mut s = &centre + &half * 0.01;
            s[i] = centre[i] + sign * 0.5 * half[i];
            starts.push(s);
        }
    }
    for s in starts.iter_mut() {
        problem.control_set().project(s.as_mut_slice());
    }
    starts
}

/// Controls (flat K x n_u) whose rollout from `x0` follows `targets`
/// (x_1..x_K) on the components where `mask` is true, inside the control set.
pub(crate) fn tracking_controls(problem: &PlanningProblem, x0: &DVector<f64>, targets: &[DVector<f64>], mask: &[bool]) -> Vec<f64> {
    let (nu, k) = (problem.control_dim(), targets.len());
    let starts = start_controls(problem);
    let mut u = vec![0.0; k * nu];
    let mut x = x0.clone();
    let mut s = 0;
    while s < k {
        let w = WINDOW.min(k - s);
        // Both stages from each start; the best final fit (the first of equal ones).
        // A start whose rollout already follows the targets to within
        // `TRACKING_TOLERANCE` of the window's route length ends the search:
        // the later starts are for robots that must first turn round.
        let window_targets = &targets[s..s + w];
        let good_enough = tracking_tolerance(problem, &x, window_targets, mask);
        let mut best: Option<(f64, Vec<f64>)> = None;
        for start in &starts {
            let mut trial: Vec<f64> = (0..w).flat_map(|_| start.iter().copied()).collect();
            fit_stage(problem, &x, (window_targets, mask, 0.0), &mut trial, FIRST_STAGE_ITERATIONS, good_enough);
            let f = fit_stage(problem, &x, (window_targets, mask, 1.0), &mut trial, ITERATIONS, good_enough);
            let tracking = f - CONTROL_REGULARISATION * trial.iter().map(|v| v * v).sum::<f64>();
            if f.is_finite() && best.as_ref().is_none_or(|(bf, _)| f < *bf) {
                best = Some((f, trial));
            }
            if tracking <= good_enough {
                break;
            }
        }
        let window = best.map_or_else(|| (0..w).flat_map(|_| starts[0].iter().copied()).collect(), |(_, u)| u);
        u[s * nu..(s + w) * nu].copy_from_slice(&window);
        // Advance the window's start state.
        let dynamics = problem.dynamics();
        let mut next = DVector::zeros(x.len());
        for t in 0..w {
            let ut = DVector::from_column_slice(&u[(s + t) * nu..(s + t + 1) * nu]);
            dynamics.step(&x, &ut, &mut next);
            std::mem::swap(&mut x, &mut next);
        }
        s += w;
    }
    u
}

/// One window's fit: its targets, the components fitted (`mask`), and the
/// weight of the intermediate targets (the last one weighs sqrt(W)).
type Fit<'a> = (&'a [DVector<f64>], &'a [bool], f64);

/// The buffers of one window's fit, allocated once per window and start:
/// the rollout, its Jacobians, the residuals and the Riccati gains.
struct FitWorkspace {
    /// x_0..x_W of the current iterate, and of the trial.
    states: Vec<DVector<f64>>,
    trial_states: Vec<DVector<f64>>,
    /// Residuals x_{t+1} - target_t (masked, angles wrapped), unscaled.
    errors: Vec<DVector<f64>>,
    a: Vec<DMatrix<f64>>,
    b: Vec<DMatrix<f64>>,
    /// Feedback gains K_t (n_u x n_x) and feedforward k_t of the step.
    gains: Vec<DMatrix<f64>>,
    feedforward: Vec<DVector<f64>>,
    // Riccati temporaries.
    p: DMatrix<f64>,
    pv: DVector<f64>,
    pa: DMatrix<f64>,
    pb: DMatrix<f64>,
    quu: DMatrix<f64>,
    qux: DMatrix<f64>,
    qu: DVector<f64>,
    /// -k_t as the one column the Cholesky solve takes.
    qu_column: DMatrix<f64>,
    next_p: DMatrix<f64>,
    next_pv: DVector<f64>,
    dx: DVector<f64>,
    dx_next: DVector<f64>,
    du: DVector<f64>,
}

impl FitWorkspace {
    fn new(nx: usize, nu: usize, w: usize) -> Self {
        Self {
            states: vec![DVector::zeros(nx); w + 1],
            trial_states: vec![DVector::zeros(nx); w + 1],
            errors: vec![DVector::zeros(nx); w],
            a: vec![DMatrix::zeros(nx, nx); w],
            b: vec![DMatrix::zeros(nx, nu); w],
            gains: vec![DMatrix::zeros(nu, nx); w],
            feedforward: vec![DVector::zeros(nu); w],
            p: DMatrix::zeros(nx, nx),
            pv: DVector::zeros(nx),
            pa: DMatrix::zeros(nx, nx),
            pb: DMatrix::zeros(nx, nu),
            quu: DMatrix::zeros(nu, nu),
            qux: DMatrix::zeros(nu, nx),
            qu: DVector::zeros(nu),
            qu_column: DMatrix::zeros(nu, 1),
            next_p: DMatrix::zeros(nx, nx),
            next_pv: DVector::zeros(nx),
            dx: DVector::zeros(nx),
            dx_next: DVector::zeros(nx),
            du: DVector::zeros(nu),
        }
    }
}

/// The weight of the residual after step t: `intermediate` for the
/// window's intermediate targets, sqrt(W) for its last.
fn residual_scale(t: usize, w: usize, intermediate: f64) -> f64 {
    if t + 1 == w {
        (w as f64).sqrt()
    } else {
        intermediate
    }
}

/// Rolls `u` out from `x0` into `states` (x_0..x_W) and returns the fit's
/// cost: sum_t s_t^2 |e_t|^2 + rho |u|^2 with e_t the masked residual of
/// x_{t+1} (angles wrapped), written into `errors` when given.
fn rollout(
    problem: &PlanningProblem,
    x0: &DVector<f64>,
    (targets, mask, intermediate): Fit,
    u: &[f64],
    states: &mut [DVector<f64>],
    mut errors: Option<&mut [DVector<f64>]>,
    ut: &mut DVector<f64>,
) -> f64 {
    let (nx, nu, w) = (problem.state_dim(), problem.control_dim(), targets.len());
    let dynamics = problem.dynamics();
    let angles = problem.angles();
    states[0].copy_from(x0);
    let mut cost = CONTROL_REGULARISATION * u.iter().map(|v| v * v).sum::<f64>();
    for t in 0..w {
        ut.copy_from_slice(&u[t * nu..(t + 1) * nu]);
        let (done, rest) = states.split_at_mut(t + 1);
        dynamics.step(&done[t], ut, &mut rest[0]);
        let x = &rest[0];
        let s2 = residual_scale(t, w, intermediate).powi(2);
        for i in 0..nx {
            let e = if mask[i] {
                let e = x[i] - targets[t][i];
                if angles.contains(&i) {
                    wrap_angle(e)
                } else {
                    e
                }
            } else {
                0.0
            };
            cost += s2 * e * e;
            if let Some(errs) = errors.as_deref_mut() {
                errs[t][i] = e;
            }
        }
    }
    cost
}

/// Solves a small symmetric positive-definite system in place by Cholesky:
/// `m` (n x n, overwritten by its factor) and the right-hand sides, the
/// columns of `rhs` (overwritten by the solutions). False when `m` is not
/// positive definite.
fn cholesky_solve(m: &mut DMatrix<f64>, rhs: &mut [&mut DMatrix<f64>]) -> bool {
    let n = m.nrows();
    for j in 0..n {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= m[(j, k)] * m[(j, k)];
        }
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        m[(j, j)] = d;
        for i in j + 1..n {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= m[(i, k)] * m[(j, k)];
            }
            m[(i, j)] = s / d;
        }
    }
    for r in rhs.iter_mut() {
        for c in 0..r.ncols() {
            for i in 0..n {
                let mut s = r[(i, c)];
                for k in 0..i {
                    s -= m[(i, k)] * r[(k, c)];
                }
                r[(i, c)] = s / m[(i, i)];
            }
            for i in (0..n).rev() {
                let mut s = r[(i, c)];
                for k in i + 1..n {
                    s -= m[(k, i)] * r[(k, c)];
                }
                r[(i, c)] = s / m[(i, i)];
            }
        }
    }
    true
}

/// The largest diagonal entry of the Gauss-Newton matrix J^T J + rho I of
/// the window (J: the residuals' Jacobian in the controls), by the backward
/// recursion G_t = s_t^2 D + A_{t+1}^T G_{t+1} A_{t+1} (D: the mask), the
/// diagonal of control t being that of B_t^T G_t B_t: the scale of the
/// Levenberg-Marquardt damping, in O(W) instead of forming J^T J.
fn damping_scale(ws: &mut FitWorkspace, (targets, mask, intermediate): Fit) -> f64 {
    let w = targets.len();
    let mut largest = 0.0f64;
    ws.p.fill(0.0);
    for t in (0..w).rev() {
        if t + 1 < w {
            ws.pa.gemm(1.0, &ws.p, &ws.a[t + 1], 0.0);
            ws.p.gemm_tr(1.0, &ws.a[t + 1], &ws.pa, 0.0);
        }
        let s2 = residual_scale(t, w, intermediate).powi(2);
        for (i, &m) in mask.iter().enumerate() {
            if m {
                ws.p[(i, i)] += s2;
            }
        }
        ws.pb.gemm(1.0, &ws.p, &ws.b[t], 0.0);
        for q in 0..ws.b[t].ncols() {
            largest = largest.max(ws.b[t].column(q).dot(&ws.pb.column(q)));
        }
    }
    (largest + CONTROL_REGULARISATION).max(1e-12)
}

/// The damped Gauss-Newton step of the fit (`damping` on every control),
/// by a Riccati recursion over the window's linearisation: the same step
/// as (J^T J + (rho + damping) I)^{-1} (J^T r + rho u), in O(W) instead of
/// O(W^3). Writes u + step into `trial`; false when a stage's control block
/// is not positive definite.
fn gauss_newton_step(ws: &mut FitWorkspace, (targets, mask, intermediate): Fit, u: &[f64], damping: f64, trial: &mut [f64]) -> bool {
    let (w, nu) = (targets.len(), ws.b[0].ncols());
    ws.p.fill(0.0);
    ws.pv.fill(0.0);
    for t in (0..w).rev() {
        // The residual's cost at x_{t+1}: 1/2 s^2 |D (x + dx - target)|^2.
        let s2 = residual_scale(t, w, intermediate).powi(2);
        for (i, &m) in mask.iter().enumerate() {
            if m {
                ws.p[(i, i)] += s2;
                ws.pv[i] += s2 * ws.errors[t][i];
            }
        }
        let (a, b) = (&ws.a[t], &ws.b[t]);
        ws.pb.gemm(1.0, &ws.p, b, 0.0);
        ws.quu.gemm_tr(1.0, b, &ws.pb, 0.0);
        ws.qu.gemv_tr(1.0, b, &ws.pv, 0.0);
        for q in 0..nu {
            ws.quu[(q, q)] += CONTROL_REGULARISATION + damping;
            ws.qu[q] += CONTROL_REGULARISATION * u[t * nu + q];
        }
        ws.pa.gemm(1.0, &ws.p, a, 0.0);
        ws.qux.gemm_tr(1.0, b, &ws.pa, 0.0);
        // K_t = -Quu^{-1} Qux, k_t = -Quu^{-1} Qu.
        ws.gains[t].copy_from(&ws.qux);
        ws.qu_column.copy_from_slice(ws.qu.as_slice());
        if !cholesky_solve(&mut ws.quu, &mut [&mut ws.gains[t], &mut ws.qu_column]) {
            return false;
        }
        ws.gains[t].neg_mut();
        for q in 0..nu {
            ws.feedforward[t][q] = -ws.qu_column[(q, 0)];
        }
        if t > 0 {
            // P_t = A^T P A + Qux^T K, p_t = A^T p + Qux^T k.
            ws.next_p.gemm_tr(1.0, a, &ws.pa, 0.0);
            ws.next_p.gemm_tr(1.0, &ws.qux, &ws.gains[t], 1.0);
            ws.next_pv.gemv_tr(1.0, a, &ws.pv, 0.0);
            ws.next_pv.gemv_tr(1.0, &ws.qux, &ws.feedforward[t], 1.0);
            let n = ws.p.nrows();
            for i in 0..n {
                for j in 0..n {
                    ws.p[(i, j)] = 0.5 * (ws.next_p[(i, j)] + ws.next_p[(j, i)]);
                }
            }
            ws.pv.copy_from(&ws.next_pv);
        }
    }
    ws.dx.fill(0.0);
    for t in 0..w {
        ws.du.copy_from(&ws.feedforward[t]);
        ws.du.gemv(1.0, &ws.gains[t], &ws.dx, 1.0);
        for q in 0..nu {
            trial[t * nu + q] = u[t * nu + q] + ws.du[q];
        }
        ws.dx_next.gemv(1.0, &ws.a[t], &ws.dx, 0.0);
        ws.dx_next.gemv(1.0, &ws.b[t], &ws.du, 1.0);
        std::mem::swap(&mut ws.dx, &mut ws.dx_next);
    }
    trial.iter().all(|v| v.is_finite())
}

/// Levenberg-Marquardt on one window's controls `u` (projected onto the
/// control set), `iterations` at most: with `intermediate` = 0 toward the
/// window's last target alone (a unicycle facing away must turn before it
/// can follow the line, which a fit to every point would not let it:
/// stopping is a local minimum there), with 1 along all of them. Each step
/// is the damped Gauss-Newton step of the window's linearisation, by a
/// Riccati recursion. Returns the fit's cost at the end.
fn fit_stage(problem: &PlanningProblem, x0: &DVector<f64>, fit: Fit, u: &mut [f64], iterations: usize, good_enough: f64) -> f64 {
    let (nx, nu, w) = (problem.state_dim(), problem.control_dim(), fit.0.len());
    let set = problem.control_set();
    let dynamics = problem.dynamics();
    let mut ws = FitWorkspace::new(nx, nu, w);
    let mut ut = DVector::zeros(nu);
    let linearise = |ws: &mut FitWorkspace, u: &[f64], ut: &mut DVector<f64>| {
        for t in 0..w {
            ut.copy_from_slice(&u[t * nu..(t + 1) * nu]);
            dynamics.jacobians(&ws.states[t], ut, &mut ws.a[t], &mut ws.b[t]);
        }
    };
    let mut f = rollout(problem, x0, fit, u, &mut ws.states, Some(&mut ws.errors), &mut ut);
    linearise(&mut ws, u, &mut ut);
    let mut lambda = 1e-3;
    let mut trial = u.to_vec();
    for _ in 0..iterations {
        if !f.is_finite() {
            return f;
        }
        let scale = damping_scale(&mut ws, fit);
        let mut improved = false;
        for _ in 0..8 {
            if !gauss_newton_step(&mut ws, fit, u, lambda * scale, &mut trial) {
                lambda *= 10.0;
                continue;
            }
            set.project_sequence(&mut trial);
            let ft = rollout(problem, x0, fit, &trial, &mut ws.trial_states, None, &mut ut);
            if ft.is_finite() && ft < f {
                u.copy_from_slice(&trial);
                lambda = (lambda * 0.3).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            return f;
        }
        let f_old = f;
        f = rollout(problem, x0, fit, u, &mut ws.states, Some(&mut ws.errors), &mut ut);
        linearise(&mut ws, u, &mut ut);
        if f_old - f <= 1e-10 * f_old.max(1e-12) {
            return f;
        }
        if f - CONTROL_REGULARISATION * u.iter().map(|v| v * v).sum::<f64>() <= good_enough {
            return f;
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{LightDarkSensor, UnicycleDynamics};
    use std::sync::Arc;

    fn unicycle_problem(goal: [f64; 3]) -> PlanningProblem {
        PlanningProblem::new(
            Arc::new(UnicycleDynamics::new(0.5, DMatrix::identity(3, 3) * 1e-4).unwrap()),
            Arc::new(LightDarkSensor::new(3, 0, 2.0, 0.0).unwrap()),
            DVector::from_row_slice(&goal),
            DMatrix::identity(2, 2) * 0.1,
        )
        .unwrap()
        .with_goal_indices(&[0, 1])
        .unwrap()
        .with_control_box(DVector::from_vec(vec![0.0, -1.0]), DVector::from_vec(vec![1.0, 1.0]))
        .unwrap()
    }

    #[test]
    fn a_unicycle_facing_away_turns_and_reaches_the_line_s_end() {
        let p = unicycle_problem([3.0, 2.0, 0.0]);
        let x0 = DVector::from_vec(vec![0.0, 0.0, std::f64::consts::PI]);
        let k = 40;
        let targets = straight_line_targets(&p, &x0, k);
        let u = tracking_controls(&p, &x0, &targets, p.goal_mask());
        let mut x = x0.clone();
        let mut next = DVector::zeros(3);
        for t in 0..k {
            let ut = DVector::from_column_slice(&u[2 * t..2 * t + 2]);
            assert!(ut[0] >= 0.0 && ut[0] <= 1.0 && ut[1].abs() <= 1.0, "bounds held");
            p.dynamics().step(&x, &ut, &mut next);
            std::mem::swap(&mut x, &mut next);
        }
        let miss = ((x[0] - 3.0).powi(2) + (x[1] - 2.0).powi(2)).sqrt();
        assert!(miss < 0.5, "the fit ends {miss} from the goal");
    }
}
