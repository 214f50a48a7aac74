//! Integration tests: the paper's planner on light-dark, end to end.

use std::sync::Arc;

use beliefplan::*;
use nalgebra::{DMatrix, DVector};

fn light_dark_problem(u_max: f64) -> PlanningProblem {
    PlanningProblem::light_dark().unwrap().with_control_bound(u_max).unwrap()
}

fn paper_belief(n: usize) -> ParticleBelief {
    GaussianMixture::light_dark().sample(n, 42).unwrap()
}

#[test]
fn paper_plan_is_solved_and_meets_the_constraints() {
    let belief = paper_belief(1000);
    for form in [QpForm::Condensed, QpForm::Sparse] {
        let settings = SqpSettings::builder().qp_form(form).build().unwrap();
        let mut solver = SqpSolver::new(light_dark_problem(3.16), settings).unwrap();
        let plan = solver.plan(&belief, 20, None).unwrap();
        assert_eq!(plan.status, SqpStatus::Solved, "{form:?}: {}", plan.message);
        let xk = plan.state(20);
        assert!(xk.iter().all(|v| v.abs() <= 1e-8), "terminal {xk:?}");
        for t in 0..20 {
            let n = plan.control(t).iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(n <= 3.16 + 1e-9, "|u_{t}| = {n}");
        }
        assert!(plan.kkt_residual <= 1e-8, "kkt {}", plan.kkt_residual);
        // The plan seeks the light: it goes right of the start before the goal.
        let max_x1 = (0..=20).map(|t| plan.state(t)[0]).fold(f64::MIN, f64::max);
        assert!(max_x1 > plan.state(0)[0] + 0.5, "max x1 {max_x1}");
    }
}

#[test]
fn qp_paths_agree_bound_free_riccati_sparse_and_condensed_clarabel() {
    let belief = paper_belief(500);
    let mut sols = Vec::new();
    for (form, screening) in [(QpForm::Sparse, true), (QpForm::Sparse, false), (QpForm::Condensed, false)] {
        let settings = SqpSettings::builder().qp_form(form).bound_screening(screening).riccati_ipm(false).build().unwrap();
        let mut solver = SqpSolver::new(light_dark_problem(3.16), settings).unwrap();
        let s = solver.plan(&belief, 30, None).unwrap();
        assert_eq!(s.status, SqpStatus::Solved);
        if screening {
            assert_eq!(s.clarabel_solves, 0, "bounds inactive: every QP is solved without Clarabel");
        } else {
            assert_eq!(s.bound_free_solves, 0);
            assert!(s.clarabel_solves > 0);
        }
        sols.push(s);
    }
    for s in &sols[1..] {
        let d = sols[0].controls.iter().zip(&s.controls).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(d < 1e-6, "controls differ by {d}");
        assert!((sols[0].cost - s.cost).abs() < 1e-9 * sols[0].cost.abs());
    }
}

#[test]
fn active_control_bound_goes_through_the_riccati_ipm_or_clarabel() {
    // u_max = 0.3: the unbounded optimum needs |u| up to about 1.1, so the cone binds.
    let belief = paper_belief(500);
    let mut plans = Vec::new();
    for (screening, ipm) in [(true, true), (false, true), (true, false), (false, false)] {
        let settings = SqpSettings::builder().bound_screening(screening).riccati_ipm(ipm).build().unwrap();
        let mut solver = SqpSolver::new(light_dark_problem(0.3), settings).unwrap();
        let s = solver.plan(&belief, 20, None).unwrap();
        assert_eq!(s.status, SqpStatus::Solved, "{}", s.message);
        if ipm {
            assert!(s.ipm_solves > 0 && s.clarabel_solves == 0, "the Riccati IPM solves every bounded QP");
        } else {
            assert!(s.clarabel_solves > 0 && s.ipm_solves == 0);
        }
        assert!(s.kkt_residual <= 1e-8 && s.constraint_violation <= 1e-8);
        let max_norm = (0..20).map(|t| s.control(t).iter().map(|v| v * v).sum::<f64>().sqrt()).fold(0.0, f64::max);
        assert!(max_norm <= 0.3 + 1e-9 && max_norm > 0.3 - 1e-6, "the bound is active: max |u| = {max_norm}");
        plans.push(s);
    }
    for p in &plans[1..] {
        let d = plans[0].controls.iter().zip(&p.controls).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        // The same optimum (to the SQP's tolerances; the controls are flat to 1e-6 along the bound).
        assert!(d < 1e-5, "screening / IPM on or off differ by {d}");
        assert!((plans[0].cost - p.cost).abs() < 1e-9 * plans[0].cost.abs(), "costs {} vs {}", plans[0].cost, p.cost);
    }
}

#[test]
fn fast_cost_equals_literal_per_particle_sum() {
    let belief = paper_belief(300);
    let problem = light_dark_problem(3.16);
    let moments = BeliefMoments::from_belief(&belief, &MapEstimator::default());
    let k = 15;
    let u: Vec<f64> = (0..2 * k).map(|i| 0.3 * ((i as f64) * 0.7).sin()).collect();
    let cost = BeliefCost::new(&problem, &moments, k, &u).unwrap();
    let (fast, gf) = cost.evaluate_with_gradient(&u).unwrap();
    let (lit, gl) = cost.evaluate_reference(&belief, &u).unwrap();
    assert!((fast - lit).abs() <= 1e-10 * lit.abs(), "fast {fast} literal {lit}");
    for (a, b) in gf.iter().zip(&gl) {
        assert!((a - b).abs() <= 1e-10 * (1.0 + b.abs()), "grad {a} vs {b}");
    }
}

#[test]
fn gradient_matches_finite_differences() {
    let belief = paper_belief(200);
    let problem = light_dark_problem(3.16);
    let moments = BeliefMoments::from_belief(&belief, &MapEstimator::default());
    let k = 10;
    let u: Vec<f64> = (0..2 * k).map(|i| 0.2 + 0.1 * (i as f64).cos()).collect();
    let cost = BeliefCost::new(&problem, &moments, k, &u).unwrap();
    let (_, g) = cost.evaluate_with_gradient(&u).unwrap();
    for i in 0..u.len() {
        let h = 1e-6;
        let mut up = u.clone();
        up[i] += h;
        let mut um = u.clone();
        um[i] -= h;
        let fd = (cost.evaluate(&up).unwrap() - cost.evaluate(&um).unwrap()) / (2.0 * h);
        assert!((fd - g[i]).abs() < 1e-6 * (1.0 + fd.abs()), "d/du[{i}]: {} vs fd {fd}", g[i]);
    }
}

#[test]
fn iterates_through_the_dark_still_reach_the_light_optimum() {
    // An initial guess that drives the MAP deep into the dark (x1 < 0, where
    // the clamped weight is flat and has a concave kink at 0) and back.
    let belief = paper_belief(1000);
    let mut solver = SqpSolver::new(light_dark_problem(3.16), SqpSettings::default()).unwrap();
    let reference = solver.plan(&belief, 20, None).unwrap();
    let mut u0 = vec![0.0; 40];
    for t in 0..5 {
        u0[2 * t] = -1.0;
    }
    for t in 5..20 {
        u0[2 * t] = 5.0 / 15.0 - 1.8 / 15.0;
    }
    let plan = solver.plan(&belief, 20, Some(&u0)).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    assert!(plan.constraint_violation <= 1e-8);
    assert!((plan.cost - reference.cost).abs() <= 1e-8 * reference.cost, "{} vs {}", plan.cost, reference.cost);
}

#[test]
fn start_in_the_dark_clamp_is_flat_tangent_heads_for_the_light() {
    let moments = BeliefMoments::new(DVector::from_vec(vec![-1.0, 1.0]), DMatrix::identity(2, 2) * 0.2).unwrap();
    let max_x1 = |sensor: LightDarkSensor| {
        let problem = PlanningProblem::new(
            Arc::new(LinearDynamics::light_dark(1e-4).unwrap()),
            Arc::new(sensor),
            DVector::zeros(2),
            DMatrix::identity(2, 2) * 0.065,
        )
        .unwrap()
        .with_control_bound(3.16)
        .unwrap();
        let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
        let plan = solver.solve(&moments, 20, None).unwrap();
        assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
        assert!(plan.constraint_violation <= 1e-8);
        (0..=20).map(|t| plan.state(t)[0]).fold(f64::MIN, f64::max)
    };
    // Clamp: the dark is flat, the minimum-energy path (a local optimum) stays dark.
    assert!(max_x1(LightDarkSensor::paper()) <= 1e-9);
    // Tangent: the cost is convex everywhere and the plan enters the light.
    assert!(max_x1(LightDarkSensor::paper().with_dark_extension(models::DarkExtension::Tangent)) > 0.5);
}

#[test]
fn warm_start_from_the_solution_converges_at_once() {
    let belief = paper_belief(1000);
    let mut solver = SqpSolver::new(light_dark_problem(3.16), SqpSettings::default()).unwrap();
    let first = solver.plan(&belief, 20, None).unwrap();
    let again = solver.plan(&belief, 20, Some(&first.controls)).unwrap();
    assert_eq!(again.status, SqpStatus::Solved);
    assert!(again.iterations <= 2, "warm start took {} iterations", again.iterations);
    assert!(again.iterations < first.iterations);
}

#[test]
fn unreachable_goal_is_an_error_and_infeasible_box_a_status() {
    let belief = paper_belief(200);
    let mut solver = SqpSolver::new(light_dark_problem(0.05), SqpSettings::default()).unwrap();
    match solver.plan(&belief, 20, None) {
        Err(BeliefPlanError::GoalUnreachable { reach, .. }) => assert!((reach - 1.0).abs() < 1e-12),
        other => panic!("expected GoalUnreachable, got {other:?}"),
    }
    // Reach bound passes, but the box forbids moving left: the QP is infeasible.
    let problem = light_dark_problem(3.16).with_control_box(DVector::from_vec(vec![0.0, -1.0]), DVector::from_vec(vec![1.0, 1.0])).unwrap();
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let plan = solver.plan(&belief, 20, None).unwrap();
    assert_eq!(plan.status, SqpStatus::Infeasible);
    assert!(plan.message.contains("cannot be reached"), "{}", plan.message);
    assert_eq!(plan.controls.len(), 40, "the iterate is still returned");
}

#[test]
fn iteration_limit_is_a_status_with_the_iterate() {
    let belief = paper_belief(200);
    let settings = SqpSettings::builder().max_iterations(1).build().unwrap();
    let mut solver = SqpSolver::new(light_dark_problem(3.16), settings).unwrap();
    let plan = solver.plan(&belief, 20, None).unwrap();
    assert_eq!(plan.status, SqpStatus::MaxIterations);
    assert_eq!(plan.iterations, 1);
    assert!(plan.cost.is_finite());
    assert!(plan.constraint_violation < 1e-8, "one QP step already meets the linear terminal constraint");
}

#[test]
fn bad_input_is_rejected_with_named_errors() {
    let belief = paper_belief(50);
    let mut solver = SqpSolver::new(light_dark_problem(3.16), SqpSettings::default()).unwrap();
    assert_eq!(solver.plan(&belief, 0, None).unwrap_err(), BeliefPlanError::InvalidHorizon(0));
    assert!(matches!(solver.plan(&belief, 5, Some(&[0.0; 3])), Err(BeliefPlanError::Shape { .. })));
    let mut u = vec![0.0; 10];
    u[3] = f64::NAN;
    assert!(matches!(solver.plan(&belief, 5, Some(&u)), Err(BeliefPlanError::NonFinite { .. })));
    let b3 = ParticleBelief::new(vec![0.0; 9], 3, None).unwrap();
    assert!(matches!(solver.plan(&b3, 5, None), Err(BeliefPlanError::Shape { .. })));
}

#[test]
fn same_input_same_plan() {
    let belief = paper_belief(1000);
    let mut s1 = SqpSolver::new(light_dark_problem(3.16), SqpSettings::default()).unwrap();
    let mut s2 = SqpSolver::new(light_dark_problem(3.16), SqpSettings::default()).unwrap();
    let a = s1.plan(&belief, 20, None).unwrap();
    let b = s2.plan(&belief, 20, None).unwrap();
    assert_eq!(a.controls, b.controls);
}

#[test]
fn infinite_box_sides_keep_the_bound_free_path() {
    let belief = paper_belief(300);
    let problem = light_dark_problem(3.16)
        .with_control_box(DVector::from_vec(vec![f64::NEG_INFINITY, -5.0]), DVector::from_vec(vec![f64::INFINITY, 5.0]))
        .unwrap();
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let plan = solver.plan(&belief, 20, None).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    assert_eq!(plan.clarabel_solves, 0, "inactive bounds with infinite sides need no Clarabel solve");
    // A lower bound of +inf (or an upper bound of -inf) is a named error.
    let bad =
        light_dark_problem(3.16).with_control_box(DVector::from_vec(vec![f64::INFINITY, 0.0]), DVector::from_vec(vec![f64::INFINITY, 1.0]));
    assert!(matches!(bad, Err(BeliefPlanError::InvalidParameter { .. })));
}

#[test]
fn huge_horizons_are_errors_not_panics() {
    let belief = paper_belief(100);
    let mut solver = SqpSolver::new(light_dark_problem(3.16), SqpSettings::default()).unwrap();
    assert!(matches!(solver.plan(&belief, usize::MAX, None), Err(BeliefPlanError::InvalidParameter { .. })));
    assert!(matches!(solver.plan(&belief, 1 << 40, None), Err(BeliefPlanError::InvalidParameter { .. })));
    let condensed = SqpSettings::builder().qp_form(QpForm::Condensed).build().unwrap();
    let mut solver = SqpSolver::new(light_dark_problem(3.16), condensed).unwrap();
    assert!(matches!(solver.plan(&belief, 50_000, None), Err(BeliefPlanError::InvalidParameter { .. })));
    assert!(GaussianMixture::light_dark().sample(usize::MAX, 0).is_err());
}

#[test]
fn a_diverging_prediction_leaves_the_belief_unchanged() {
    let i = DMatrix::<f64>::identity(2, 2);
    let dynamics = Arc::new(LinearDynamics::new(&i * 1e300, i.clone(), i.clone(), &i * 1e-4).unwrap());
    let mut pf = ParticleFilter::new(dynamics, Arc::new(LightDarkSensor::paper()), FilterSettings::default(), 1).unwrap();
    let mut b = paper_belief(200);
    pf.predict(&mut b, &[0.0, 0.0]).unwrap(); // |x| 1e300 is still finite
    let before = b.clone();
    assert!(pf.predict(&mut b, &[0.0, 0.0]).is_err(), "the second step overflows");
    assert_eq!(b.particles(), before.particles(), "the failed prediction was undone");
    assert!(pf.step(&mut b, &[0.0, 0.0], &[1.0, 0.0]).is_err());
    assert_eq!(b.particles(), before.particles());
}

/// Issue 10, item 3: with the bound active at every step (ball or box), the
/// QP's interior-point solution sits a little inside the bounds, so near the
/// solution its step can raise the merit by up to the QP's duality gap. The
/// line search allows that much: every plan ends solved, in a few iterations
/// (before: 3 of 10 seeds stalled at `max_iterations`, stationarity 2e-8 to 8e-8).
#[test]
fn plans_with_every_bound_active_are_solved_in_a_few_iterations() {
    for (name, problem) in [
        ("ball 0.1", light_dark_problem(0.1)),
        (
            "box 0.075",
            PlanningProblem::light_dark()
                .unwrap()
                .with_control_box(DVector::from_vec(vec![-0.075, -0.075]), DVector::from_vec(vec![0.075, 0.075]))
                .unwrap(),
        ),
    ] {
        for seed in 0..10u64 {
            let belief = GaussianMixture::light_dark().sample(1000, seed).unwrap();
            let mut problem = problem.clone();
            problem.set_goal(DVector::from_vec(vec![1.0, 1.0])).unwrap();
            let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
            let plan = solver.plan(&belief, 20, None).unwrap();
            assert_eq!(plan.status, SqpStatus::Solved, "{name} seed {seed}: {}", plan.message);
            assert!(plan.iterations <= 20, "{name} seed {seed}: {} iterations", plan.iterations);
            assert!(plan.constraint_violation <= 1e-8, "{name} seed {seed}");
            let xk = plan.state(20);
            assert!((xk[0] - 1.0).abs() <= 1e-8 && (xk[1] - 1.0).abs() <= 1e-8, "{name} seed {seed}: terminal {xk:?}");
        }
    }
}
