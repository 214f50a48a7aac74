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
        let mut best: Option<(f64, Vec<f64>)> = None;
        for start in &starts {
            let mut trial: Vec<f64> = (0..w).flat_map(|_| start.iter().copied()).collect();
            fit_stage(problem, &x, (&targets[s..s + w], mask, 0.0), &mut trial, FIRST_STAGE_ITERATIONS);
            let f = fit_stage(problem, &x, (&targets[s..s + w], mask, 1.0), &mut trial, ITERATIONS);
            if f.is_finite() && best.as_ref().is_none_or(|(bf, _)| f < *bf) {
                best = Some((f, trial));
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

/// Rollout of `u` from `x0`: the tracking residuals (stacked W x n_x, zero
/// off `mask`, angles wrapped), those of the window's intermediate states
/// scaled by `intermediate` and the last by sqrt(W); the Jacobians too when
/// `jac` is given.
fn residuals(
    problem: &PlanningProblem,
    x0: &DVector<f64>,
    (targets, mask, intermediate): (&[DVector<f64>], &[bool], f64),
    u: &[f64],
    jac: Option<&mut DMatrix<f64>>,
) -> DVector<f64> {
    let (nx, nu, w) = (problem.state_dim(), problem.control_dim(), targets.len());
    let dynamics = problem.dynamics();
    let angles = problem.angles();
    let mut r = DVector::zeros(w * nx);
    let (mut x, mut next) = (x0.clone(), DVector::zeros(nx));
    let (mut a, mut b) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
    // sens[j] = dx_t / du_j for the current t (j < t), updated in place.
    let want_jac = jac.is_some();
    let mut sens: Vec<DMatrix<f64>> = if want_jac { vec![DMatrix::zeros(nx, nu); w] } else { Vec::new() };
    let mut tmp = DMatrix::zeros(nx, nu);
    let mut ut = DVector::zeros(nu);
    let mut jac = jac;
    for t in 0..w {
        ut.copy_from_slice(&u[t * nu..(t + 1) * nu]);
        if want_jac {
            dynamics.jacobians(&x, &ut, &mut a, &mut b);
            for m in sens[..t].iter_mut() {
                tmp.gemm(1.0, &a, m, 0.0);
                std::mem::swap(m, &mut tmp);
            }
            sens[t].copy_from(&b);
        }
        dynamics.step(&x, &ut, &mut next);
        std::mem::swap(&mut x, &mut next);
        let scale = if t + 1 == w { (w as f64).sqrt() } else { intermediate };
        for i in 0..nx {
            if mask[i] {
                let e = x[i] - targets[t][i];
                r[t * nx + i] = scale * if angles.contains(&i) { wrap_angle(e) } else { e };
            }
        }
        if let Some(j) = jac.as_deref_mut() {
            for (c, m) in sens[..=t].iter().enumerate() {
                for i in 0..nx {
                    if mask[i] {
                        for q in 0..nu {
                            j[(t * nx + i, c * nu + q)] = scale * m[(i, q)];
                        }
                    }
                }
            }
        }
    }
    r
}

/// Levenberg-Marquardt on one window's controls `u` (projected onto the
/// control set), `iterations` at most: with `intermediate` = 0 toward the
/// window's last target alone (a unicycle facing away must turn before it
/// can follow the line, which a fit to every point would not let it:
/// stopping is a local minimum there), with 1 along all of them. Returns
/// the fit's cost at the end.
fn fit_stage(problem: &PlanningProblem, x0: &DVector<f64>, fit: (&[DVector<f64>], &[bool], f64), u: &mut [f64], iterations: usize) -> f64 {
    let targets = fit.0;
    let (nx, n) = (problem.state_dim(), u.len());
    let set = problem.control_set();
    let cost = |r: &DVector<f64>, u: &[f64]| r.norm_squared() + CONTROL_REGULARISATION * u.iter().map(|v| v * v).sum::<f64>();
    let mut jac = DMatrix::zeros(targets.len() * nx, n);
    let mut r = residuals(problem, x0, fit, u, Some(&mut jac));
    let mut f = cost(&r, u);
    let mut lambda = 1e-3;
    let mut trial = u.to_vec();
    for _ in 0..iterations {
        if !f.is_finite() {
            return f;
        }
        let mut h = jac.tr_mul(&jac);
        let mut g = jac.tr_mul(&r);
        for i in 0..n {
            g[i] += CONTROL_REGULARISATION * u[i];
            h[(i, i)] += CONTROL_REGULARISATION;
        }
        let scale = (0..n).map(|i| h[(i, i)]).fold(0.0f64, f64::max).max(1e-12);
        let mut improved = false;
        for _ in 0..8 {
            let mut hd = h.clone();
            for i in 0..n {
                hd[(i, i)] += lambda * scale;
            }
            let Some(chol) = hd.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = chol.solve(&g);
            for i in 0..n {
                trial[i] = u[i] - step[i];
            }
            set.project_sequence(&mut trial);
            let rt = residuals(problem, x0, fit, &trial, None);
            let ft = cost(&rt, &trial);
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
        r = residuals(problem, x0, fit, u, Some(&mut jac));
        f = cost(&r, u);
        if f_old - f <= 1e-10 * f_old.max(1e-12) {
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
