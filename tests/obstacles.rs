//! The obstacle penalty in the planner: the paper's two-phase solve (the
//! convex problem, beta = 0, then the obstacle problem, beta = 1, from its solution).

use std::sync::Arc;

use beliefplan::*;
use nalgebra::DVector;

/// Distance from x to the obstacle disc's centre.
fn clearance(s: &SqpSolution, c: [f64; 2]) -> f64 {
    (0..=s.horizon).map(|t| ((s.state(t)[0] - c[0]).powi(2) + (s.state(t)[1] - c[1]).powi(2)).sqrt()).fold(f64::INFINITY, f64::min)
}

#[test]
fn two_phase_solve_leaves_the_obstacle() {
    let belief = GaussianMixture::light_dark().sample(1000, 42).unwrap();
    let k = 20;
    // Phase 1: the convex problem.
    let mut convex = SqpSolver::new(PlanningProblem::light_dark().unwrap(), SqpSettings::default()).unwrap();
    let first = convex.plan(&belief, k, None).unwrap();
    assert_eq!(first.status, SqpStatus::Solved);
    // A disc of radius 0.3 centred on the convex plan's path (its state at t = 5).
    let c = [first.state(5)[0], first.state(5)[1]];
    assert!(clearance(&first, c) < 0.3, "the convex plan crosses the obstacle");
    let mut pen = ObstaclePenalty::new(2).unwrap();
    pen.add_from_geometry(DVector::from_vec(c.to_vec()), &[0.3, 0.3], None, 0.2, 100.0, 1e-6).unwrap();
    let problem = PlanningProblem::light_dark().unwrap().with_penalty(Arc::new(pen.clone())).unwrap().with_penalty_weight(1.0).unwrap();
    // Phase 2: from the convex solution.
    let mut obstacle = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let second = obstacle.plan(&belief, k, Some(&first.controls)).unwrap();
    assert_eq!(second.status, SqpStatus::Solved, "{}", second.message);
    assert!(second.constraint_violation <= 1e-8);
    assert!(clearance(&second, c) > 0.3, "the obstacle plan stays out of the disc: clearance {}", clearance(&second, c));
    let worst = (0..=k).map(|t| pen.value(&DVector::from_column_slice(second.state(t)))).fold(0.0, f64::max);
    assert!(worst < 100.0, "every MAP state is outside the covering ellipse (penalty {worst})");
    // Its cost with beta = 0 is higher than the convex optimum (it gave something up).
    assert!(second.cost >= first.cost);
}

#[test]
fn exact_curvature_reaches_the_same_optimum_as_the_projection() {
    let belief = GaussianMixture::light_dark().sample(1000, 7).unwrap();
    let k = 20;
    let mut convex = SqpSolver::new(PlanningProblem::light_dark().unwrap(), SqpSettings::default()).unwrap();
    let first = convex.plan(&belief, k, None).unwrap();
    let c = DVector::from_column_slice(first.state(6));
    let mut pen = ObstaclePenalty::new(2).unwrap();
    pen.add_from_geometry(c, &[0.4, 0.3], None, 0.2, 100.0, 1e-6).unwrap();
    // The penalty at the MAP states only: this test is about the curvature of
    // the paper's penalty (segment samples add a majorised, not exact, Hessian).
    let problem = PlanningProblem::light_dark()
        .unwrap()
        .with_penalty(Arc::new(pen))
        .unwrap()
        .with_penalty_weight(1.0)
        .unwrap()
        .with_segment_samples(1)
        .unwrap();
    let solve = |exact: bool| {
        let settings = SqpSettings::builder().exact_curvature(exact).max_iterations(1000).build().unwrap();
        SqpSolver::new(problem.clone(), settings).unwrap().plan(&belief, k, Some(&first.controls)).unwrap()
    };
    let (with, without) = (solve(true), solve(false));
    assert_eq!(with.status, SqpStatus::Solved, "{}", with.message);
    assert_eq!(without.status, SqpStatus::Solved, "{}", without.message);
    assert!(with.exact_curvature_steps > 0);
    assert_eq!(without.exact_curvature_steps, 0);
    assert!(with.iterations <= without.iterations, "{} vs {}", with.iterations, without.iterations);
    assert!((with.cost - without.cost).abs() <= 1e-8 * without.cost.abs().max(1.0));
    let gap = with.controls.iter().zip(&without.controls).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(gap < 1e-4, "same controls (gap {gap})");
}

#[test]
fn two_phase_solve_continues_the_penalty_from_deep_inside_a_wall() {
    let belief = GaussianMixture::light_dark().sample(1000, 11).unwrap();
    let k = 20;
    let mut convex = SqpSolver::new(PlanningProblem::light_dark().unwrap(), SqpSettings::default()).unwrap();
    let first = convex.plan(&belief, k, None).unwrap();
    // A wall of five discs across the convex path at t = 8, its centre on the path.
    let c = DVector::from_column_slice(first.state(8));
    let dir = DVector::from_column_slice(first.state(9)) - &c;
    let normal = DVector::from_vec(vec![-dir[1], dir[0]]).normalize();
    let mut pen = ObstaclePenalty::new(2).unwrap();
    for i in -2..=2 {
        pen.add_from_geometry(&c + 0.25 * i as f64 * &normal, &[0.2, 0.2], None, 0.1, 100.0, 1e-6).unwrap();
    }
    let problem = PlanningProblem::light_dark().unwrap().with_penalty(Arc::new(pen.clone())).unwrap();
    assert_eq!(problem.penalty_weight(), 1.0);
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let two = solver.plan_two_phase(&belief, k, None).unwrap();
    let convex_part = two.convex.as_ref().expect("phase 1 ran");
    assert_eq!(convex_part.status, SqpStatus::Solved);
    assert!(two.penalty_weights.len() > 1, "the start is deep in the wall: a continuation ({:?})", two.penalty_weights);
    assert!(two.penalty_weights.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(*two.penalty_weights.last().unwrap(), 1.0);
    assert_eq!(two.stage_iterations.len(), two.penalty_weights.len());
    assert_eq!(two.total_iterations, convex_part.iterations + two.stage_iterations.iter().sum::<usize>());
    assert_eq!(two.solution.status, SqpStatus::Solved, "{}", two.solution.message);
    assert!(two.solution.constraint_violation <= 1e-8);
    let worst = (0..=k).map(|t| pen.value(&DVector::from_column_slice(two.solution.state(t)))).fold(0.0, f64::max);
    assert!(worst < 100.0, "every MAP state outside the covering (penalty {worst})");
    assert_eq!(solver.problem().penalty_weight(), 1.0, "beta restored");
    // Given controls go straight to phase 2.
    let warm = solver.plan_two_phase(&belief, k, Some(&two.solution.controls)).unwrap();
    assert!(warm.convex.is_none());
    assert_eq!(warm.penalty_weights, vec![1.0], "a collision-free start needs no continuation");
    assert_eq!(warm.solution.status, SqpStatus::Solved);
    // Bad input is an error, and leaves beta as it was.
    assert!(solver.plan_two_phase(&belief, k, Some(&[0.0; 3])).is_err());
    assert_eq!(solver.problem().penalty_weight(), 1.0);
}
