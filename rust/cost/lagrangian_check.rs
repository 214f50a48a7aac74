//! Test: the exact model's reduced Hessian (stage Hessians, the dynamics'
//! curvature in `stage_hess_exact` and `input_cross`, 2V) against central
//! differences of the Lagrangian's gradient, grad J + C^T nu.

#![cfg(test)]
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::{BeliefCost, BeliefMoments};
use crate::models::{Landmark, RangeSensor, UnicycleDynamics};
use crate::problem::PlanningProblem;
use std::ops::AddAssign;

/// dx_t/du (n_x x K n_u) for t = 0..K from the trajectory's Jacobians.
fn sensitivities(a: &[DMatrix<f64>], b: &[DMatrix<f64>], nx: usize, nu: usize) -> Vec<DMatrix<f64>> {
    let k = a.len();
    let mut m = vec![DMatrix::zeros(nx, k * nu)];
    for t in 0..k {
        let mut next = &a[t] * &m[t];
        next.view_mut((0, t * nu), (nx, nu)).copy_from(&b[t]);
        m.push(next);
    }
    m
}

/// grad of J + nu^T x_K at u.
fn lagrangian_gradient(cost: &BeliefCost<'_>, u: &[f64], nu_t: &DVector<f64>, nx: usize, nuu: usize) -> DVector<f64> {
    let mut traj = cost.trajectory();
    cost.rollout(u, &mut traj);
    cost.stage_costs(&mut traj, true);
    let mut g = vec![0.0; u.len()];
    cost.gradient(&mut traj, &mut g);
    let m = sensitivities(&traj.a, &traj.b, nx, nuu);
    DVector::from_vec(g) + m.last().unwrap().tr_mul(nu_t)
}

#[test]
fn the_exact_model_is_the_lagrangian_hessian() {
    let nx = 3;
    let p = PlanningProblem::new(
        Arc::new(UnicycleDynamics::new(0.5, DMatrix::identity(3, 3) * 1e-4).unwrap()),
        Arc::new(RangeSensor::new(3, [0, 1], vec![Landmark::new([2.0, 3.0], 0.05, 0.1).unwrap()], 1.0).unwrap()),
        DVector::from_vec(vec![6.0, 1.0, 0.0]),
        DMatrix::from_diagonal(&DVector::from_vec(vec![0.1, 0.02])),
    )
    .unwrap()
    .with_goal_indices(&[0, 1])
    .unwrap();
    let k = 6;
    let u: Vec<f64> = (0..2 * k).map(|i| 0.6 + 0.3 * (i as f64 * 1.3).sin()).collect();
    let moments = BeliefMoments::new(DVector::from_vec(vec![0.0, 0.0, 0.4]), DMatrix::identity(3, 3) * 0.05).unwrap();
    let cost = BeliefCost::new(&p, &moments, k, &u).unwrap();
    let nu_t = DVector::from_vec(vec![0.7, -1.3, 0.0]);
    // The model.
    let mut traj = cost.trajectory();
    cost.rollout(&u, &mut traj);
    cost.stage_costs(&mut traj, true);
    let mut g = vec![0.0; 2 * k];
    cost.gradient(&mut traj, &mut g);
    cost.add_dynamics_curvature(&mut traj, nu_t.as_slice());
    let m = sensitivities(&traj.a, &traj.b, nx, 2);
    let mut h = DMatrix::zeros(2 * k, 2 * k);
    for t in 1..=k {
        h += m[t].transpose() * &traj.stage_hess_exact[t - 1] * &m[t];
    }
    for t in 1..k {
        let mut e = DMatrix::zeros(2, 2 * k);
        e.view_mut((0, 2 * t), (2, 2)).fill_with_identity();
        let cross = m[t].transpose() * &traj.input_cross[t] * &e;
        h += &cross + cross.transpose();
    }
    for t in 0..k {
        h.view_mut((2 * t, 2 * t), (2, 2)).add_assign(p.control_weight() * 2.0);
    }
    // Central differences of the Lagrangian's gradient.
    let mut fd = DMatrix::zeros(2 * k, 2 * k);
    for j in 0..2 * k {
        let (mut up, mut um) = (u.clone(), u.clone());
        up[j] += 1e-5;
        um[j] -= 1e-5;
        let col = (lagrangian_gradient(&cost, &up, &nu_t, nx, 2) - lagrangian_gradient(&cost, &um, &nu_t, nx, 2)) / 2e-5;
        fd.set_column(j, &col);
    }
    let err = (&h - &fd).amax();
    assert!(err < 1e-5 * fd.amax().max(1.0), "model vs differences: {err:e} (scale {:e})\n{h:.4}\n{fd:.4}", fd.amax());
}
