//! The built-in unicycle with a range-bearing sensor and a goal on the
//! position only: every QP path (Riccati interior point, Clarabel sparse and
//! condensed) meets the position goal and leaves the heading free; the filter
//! and the true system keep the heading wrapped; a belief straddling
//! theta = pi plans from a MAP near pi.

use std::f64::consts::PI;
use std::sync::Arc;

use beliefplan::*;
use nalgebra::{DMatrix, DVector};

fn landmarks() -> Vec<Landmark> {
    vec![Landmark::new([2.0, 3.0], 0.05, 0.1).unwrap(), Landmark::new([5.0, -1.0], 0.05, 0.1).unwrap()]
}

fn problem() -> PlanningProblem {
    let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4, 4e-4]));
    PlanningProblem::new(
        Arc::new(UnicycleDynamics::new(0.5, q).unwrap()),
        Arc::new(RangeBearingSensor::new(3, [0, 1], 2, landmarks(), 1.0, 0.3, 4).unwrap()),
        DVector::from_vec(vec![6.0, 1.0, 0.0]),
        DMatrix::from_diagonal(&DVector::from_vec(vec![0.1, 0.02])),
    )
    .unwrap()
    .with_goal_indices(&[0, 1])
    .unwrap()
    // Forward and reverse driving (v in [-1, 1]); a unicycle that may only
    // drive forward and must turn around converges slowly (issue 12's note).
    .with_control_box(DVector::from_vec(vec![-1.0, -1.0]), DVector::from_vec(vec![1.0, 1.0]))
    .unwrap()
}

/// Particles about (0, 0, pi - 0.1), the heading spread over the cut at pi.
fn straddling_belief(seed: u64) -> ParticleBelief {
    let cov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.05, 0.05, 0.04]));
    let mut b = GaussianMixture::new(vec![(1.0, DVector::from_vec(vec![0.0, 0.0, PI - 0.1]), cov)]).unwrap().sample(1000, seed).unwrap();
    let wrapped: Vec<f64> = b.particles().chunks(3).flat_map(|p| [p[0], p[1], beliefplan::models::angle::wrap_angle(p[2])]).collect();
    b.particles_mut().copy_from_slice(&wrapped);
    b
}

fn settings(qp_form: QpForm, riccati_ipm: bool) -> SqpSettings {
    SqpSettings::builder().qp_form(qp_form).riccati_ipm(riccati_ipm).build().unwrap()
}

#[test]
fn every_qp_path_meets_the_position_goal_and_leaves_the_heading_free() {
    let k = 30;
    let b = straddling_belief(1);
    let mut plans = Vec::new();
    for (form, ipm) in [(QpForm::Sparse, true), (QpForm::Sparse, false), (QpForm::Condensed, false)] {
        let mut solver = SqpSolver::new(problem(), settings(form, ipm)).unwrap();
        let plan = solver.plan(&b, k, None).unwrap();
        assert_eq!(plan.status, SqpStatus::Solved, "{form:?} ipm {ipm}: {}", plan.message);
        let xk = plan.state(k);
        assert!((xk[0] - 6.0).abs() <= 1e-6 && (xk[1] - 1.0).abs() <= 1e-6, "{form:?}: terminal {xk:?}");
        assert_eq!(plan.terminal_multiplier[2], 0.0, "the free heading has no multiplier");
        for t in 0..k {
            let u = plan.control(t);
            assert!(u[0].abs() <= 1.0 + 1e-9 && u[1].abs() <= 1.0 + 1e-9, "bounds at {t}: {u:?}");
        }
        // The MAP starts near pi, not near 0 (the particles straddle the cut).
        assert!(beliefplan::models::angle::wrap_angle(plan.state(0)[2] - (PI - 0.1)).abs() < 0.15, "MAP heading {}", plan.state(0)[2]);
        plans.push(plan);
    }
    for p in &plans[1..] {
        let gap = p.controls.iter().zip(&plans[0].controls).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(gap < 1e-4, "the QP paths agree ({gap})");
    }
}

#[test]
fn an_angle_goal_is_met_on_the_circle() {
    // Goal heading pi with the full state constrained: a terminal heading of -pi (or pi + 2 pi k) meets it.
    let p = problem().with_goal_indices(&[0, 1, 2]).unwrap();
    let mut p = p;
    p.set_goal(DVector::from_vec(vec![6.0, 1.0, PI])).unwrap();
    let moments = BeliefMoments::new(DVector::from_vec(vec![0.0, 0.0, 0.0]), DMatrix::identity(3, 3) * 0.01).unwrap();
    let mut solver = SqpSolver::new(p, SqpSettings::default()).unwrap();
    let plan = solver.solve(&moments, 40, None).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    let xk = plan.state(40);
    assert!(beliefplan::models::angle::wrap_angle(xk[2] - PI).abs() <= 1e-6, "{xk:?}");
    assert!((xk[0] - 6.0).abs() <= 1e-6 && (xk[1] - 1.0).abs() <= 1e-6);
}

#[test]
fn the_filter_and_the_true_system_keep_the_heading_wrapped() {
    let p = problem();
    let mut b = straddling_belief(2);
    let mut filter = ParticleFilter::new(p.dynamics_arc(), p.information_arc(), FilterSettings::default(), 5).unwrap();
    let mut truth = TrueSystem::new(p.dynamics_arc(), p.information_arc(), DVector::from_vec(vec![0.0, 0.0, PI - 0.05]), 9).unwrap();
    for t in 0..60 {
        // Turning left all the time: the heading crosses pi many times.
        let u = [0.5, 1.0];
        truth.step(&u).unwrap();
        let z = truth.observe();
        filter.step(&mut b, &u, z.as_slice()).unwrap();
        assert!(truth.state()[2] > -PI && truth.state()[2] <= PI, "true heading at {t}");
        assert!(b.particles().chunks(3).all(|x| x[2] > -PI && x[2] <= PI), "particle headings at {t}");
    }
    let map = MapEstimator::default().estimate_on(&b, &[2]).unwrap();
    let err = beliefplan::models::angle::wrap_angle(map[2] - truth.state()[2]).abs();
    assert!(err < 0.3, "the filter tracks the heading ({err})");
    assert!(((map[0] - truth.state()[0]).powi(2) + (map[1] - truth.state()[1]).powi(2)).sqrt() < 0.3);
}

#[test]
fn goal_indices_are_checked() {
    assert!(problem().with_goal_indices(&[]).is_err());
    assert!(problem().with_goal_indices(&[0, 0]).is_err());
    assert!(problem().with_goal_indices(&[3]).is_err());
}
