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

/// The cost whose spread follows the iterate is J(u) itself: its gradient
/// (through the dynamics' curvature) is the finite differences of its value.
#[test]
fn a_spread_that_follows_the_iterate_has_the_exact_gradient() {
    let p = problem();
    let b = straddling_belief(2);
    let moments = BeliefMoments::from_belief_on(&b, &MapEstimator::default(), &[2]).unwrap();
    let k = 8;
    let u: Vec<f64> = (0..k * 2).map(|i| 0.3 * ((i as f64) * 0.7).sin() + 0.2).collect();
    for terminal in [true, false] {
        let mut cost = BeliefCost::new(&p, &moments, k, &u).unwrap().following_the_iterate(true);
        if !terminal {
            cost = cost.without_terminal_stage();
        }
        assert!(cost.follows_the_iterate());
        let (_, g) = cost.evaluate_with_gradient(&u).unwrap();
        for j in 0..u.len() {
            let h = 1e-6;
            let (mut up, mut um) = (u.clone(), u.clone());
            up[j] += h;
            um[j] -= h;
            let fd = (cost.evaluate(&up).unwrap() - cost.evaluate(&um).unwrap()) / (2.0 * h);
            assert!((g[j] - fd).abs() <= 1e-6 * (1.0 + fd.abs()), "terminal {terminal}, u[{j}]: gradient {} vs differences {fd}", g[j]);
        }
        // The paper's cost (spread held at the nominal) differs from it away from the nominal.
        let held = BeliefCost::new(&p, &moments, k, &u).unwrap();
        let away: Vec<f64> = u.iter().map(|v| v + 0.3).collect();
        assert!((held.evaluate(&away).unwrap() - cost.evaluate(&away).unwrap()).abs() > 1e-6);
        assert!(
            (held.evaluate(&u).unwrap() - BeliefCost::new(&p, &moments, k, &u).unwrap().following_the_iterate(true).evaluate(&u).unwrap())
                .abs()
                < 1e-12
        );
    }
}

/// With the spread following the iterate the solver optimises J(u) itself:
/// every QP path ends feasible, at a plan whose exact cost is no higher than
/// that of the paper's plan (spread held at the start). Its model leaves out
/// the spread's own curvature, so it converges linearly (100 iterations
/// reach stationarity ~1e-4, not the 1e-8 tolerance: issue 12's note), and
/// the setting is off by default.
#[test]
fn following_the_iterate_lowers_the_exact_cost() {
    let k = 30;
    let b = straddling_belief(1);
    let moments = BeliefMoments::from_belief_on(&b, &MapEstimator::default(), &[2]).unwrap();
    let p = problem();
    let exact = |u: &[f64]| BeliefCost::new(&p, &moments, k, u).unwrap().following_the_iterate(true).evaluate(u).unwrap();
    for (form, ipm) in [(QpForm::Sparse, true), (QpForm::Sparse, false), (QpForm::Condensed, false)] {
        let held = SqpSolver::new(problem(), settings(form, ipm)).unwrap().plan(&b, k, None).unwrap();
        let s = SqpSettings::builder().qp_form(form).riccati_ipm(ipm).spread_follows_iterate(true).build().unwrap();
        let plan = SqpSolver::new(problem(), s).unwrap().plan(&b, k, None).unwrap();
        assert!(matches!(plan.status, SqpStatus::Solved | SqpStatus::MaxIterations), "{form:?} ipm {ipm}: {}", plan.message);
        let xk = plan.state(k);
        assert!((xk[0] - 6.0).abs() <= 1e-6 && (xk[1] - 1.0).abs() <= 1e-6, "{form:?}: terminal {xk:?}");
        let (a, h) = (exact(&plan.controls), exact(&held.controls));
        assert!(a <= h + 1e-9 * h.abs(), "{form:?} ipm {ipm}: exact cost {a} following, {h} held");
        eprintln!("{form:?} ipm {ipm}: exact J {a:.6} following ({} its, kkt {:.1e}) vs {h:.6} held", plan.iterations, plan.kkt_residual);
    }
}

/// A far position goal over a long horizon from a belief facing away: the
/// line search's closed-loop trials (the QP's Riccati feedback on the
/// reached state) against the open-loop u + a (v - u), whose early turn
/// rates swing the whole later path. Without the damping, so that the
/// trials alone are compared (damped, the closed-loop plan takes 100
/// iterations here instead of 79, the open-loop one ends closer: the damping
/// shortens the steps whose open-loop trials overshoot).
#[test]
fn closed_loop_trials_solve_a_long_plan_the_open_loop_ones_creep_on() {
    let mut p = problem();
    p.set_goal(DVector::from_vec(vec![-4.0, 5.0, 0.0])).unwrap();
    let cov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.04, 0.04, 0.05]));
    let b = GaussianMixture::new(vec![(1.0, DVector::from_vec(vec![0.0, 0.0, -0.3]), cov)]).unwrap().sample(1000, 3).unwrap();
    let k = 100;
    let mut results = Vec::new();
    for closed in [true, false] {
        let s = SqpSettings::builder().closed_loop_search(closed).damping(0.0).build().unwrap();
        let plan = SqpSolver::new(p.clone(), s).unwrap().plan(&b, k, None).unwrap();
        eprintln!("closed {closed}: {:?} in {} iterations, cost {}", plan.status, plan.iterations, plan.cost);
        results.push(plan);
    }
    let (closed, open) = (&results[0], &results[1]);
    assert_eq!(closed.status, SqpStatus::Solved, "{}", closed.message);
    let xk = closed.state(k);
    assert!((xk[0] + 4.0).abs() <= 1e-6 && (xk[1] - 5.0).abs() <= 1e-6, "terminal {xk:?}");
    assert!(closed.iterations < open.iterations, "{} vs {}", closed.iterations, open.iterations);
}

/// An observer that keeps what it saw where the test can read it after the solve.
struct Shared(std::sync::Arc<std::sync::Mutex<solver::RecordingObserver>>);
impl solver::SqpObserver for Shared {
    fn observe(&mut self, info: &solver::IterationInfo) {
        self.0.lock().unwrap().observe(info);
    }
}

/// The Levenberg-Marquardt damping of a long plan follows its line search:
/// after a cut step the next QP's mu is max(4 mu, floor) (the floor
/// `damping` 2 max V_ii), after a full step mu / 2, or 0 below the floor.
#[test]
fn the_damping_rises_after_a_cut_step_and_falls_after_a_full_one() {
    let mut p = problem();
    p.set_goal(DVector::from_vec(vec![-4.0, 5.0, 0.0])).unwrap();
    let floor = 0.1 * 2.0 * p.control_weight().diagonal().amax();
    let cov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.04, 0.04, 0.05]));
    let b = GaussianMixture::new(vec![(1.0, DVector::from_vec(vec![0.0, 0.0, -0.3]), cov)]).unwrap().sample(1000, 3).unwrap();
    let record = std::sync::Arc::new(std::sync::Mutex::new(solver::RecordingObserver::default()));
    let mut solver = SqpSolver::new(p, SqpSettings::default()).unwrap();
    solver.set_observer(Some(Box::new(Shared(record.clone()))));
    let plan = solver.plan(&b, 100, None).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    let seen = record.lock().unwrap().iterations.clone();
    assert_eq!(seen[0].damping, 0.0, "the first QP is undamped");
    for w in seen.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let expected = if a.alpha >= 1.0 {
            if a.damping / 2.0 < floor {
                0.0
            } else {
                a.damping / 2.0
            }
        } else {
            (4.0 * a.damping).max(floor).min(1e8 * floor)
        };
        assert!(
            (b.damping - expected).abs() <= 1e-12 * expected,
            "iteration {}: alpha {} mu {} -> {}",
            a.iteration,
            a.alpha,
            a.damping,
            b.damping
        );
    }
    assert!(seen.iter().any(|s| s.damping > 0.0), "no step was damped");
    assert_eq!(seen.last().unwrap().damping, 0.0, "the last steps are undamped");
}

/// The line search's value-only cost (no derivatives, the uncertainty term
/// by its value alone, no PSD projection) is the full evaluation's value bit
/// for bit: with the bearing's indefinite curvature and with an obstacle's
/// penalty, at random controls.
#[test]
fn the_value_alone_is_the_full_evaluations_bit_for_bit() {
    use rand::{Rng, SeedableRng};
    let mut pen = ObstaclePenalty::new(3).unwrap();
    // Mostly on the position (the heading weighs little).
    pen.add_ellipsoid(DVector::from_vec(vec![2.0, 0.5, 0.0]), DMatrix::from_diagonal(&DVector::from_vec(vec![4.0, 1.5, 0.01])), 1.0)
        .unwrap();
    let plain = problem();
    let walled = problem().with_penalty(Arc::new(pen)).unwrap();
    let moments = BeliefMoments::new(DVector::from_vec(vec![0.0, 0.0, 0.3]), DMatrix::identity(3, 3) * 0.05).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let k = 20;
    for p in [&plain, &walled] {
        for _ in 0..20 {
            let u: Vec<f64> = (0..2 * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let cost = BeliefCost::new(p, &moments, k, &u).unwrap();
            let value = cost.evaluate(&u).unwrap();
            let (full, _) = cost.evaluate_with_gradient(&u).unwrap();
            assert_eq!(value.to_bits(), full.to_bits(), "{value} vs {full}");
        }
    }
}
