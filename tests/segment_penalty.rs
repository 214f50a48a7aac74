//! The penalties sampled along the segments between consecutive MAP states:
//! derivatives against finite differences and the literal per-particle
//! reference, and plans that no longer step over a thin wall.

use std::sync::Arc;

use beliefplan::*;
use nalgebra::DVector;

/// A thin wall x1 in [0.95, 1.05], x2 in [-0.2, 0.6], covered by one ellipse.
const WALL: ([f64; 2], [f64; 2]) = ([0.95, -0.2], [1.05, 0.6]);

fn wall_penalty() -> ObstaclePenalty {
    let (lo, hi) = WALL;
    let c = DVector::from_vec(vec![0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])]);
    let half = [0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1])];
    let mut pen = ObstaclePenalty::new(2).unwrap();
    pen.add_from_geometry(c, &[half[0] * 2f64.sqrt(), half[1] * 2f64.sqrt()], None, 0.05, 100.0, 1e-6).unwrap();
    pen
}

fn problem(segment_samples: Option<usize>) -> PlanningProblem {
    let p = PlanningProblem::light_dark().unwrap().with_penalty(Arc::new(wall_penalty())).unwrap();
    match segment_samples {
        Some(m) => p.with_segment_samples(m).unwrap(),
        None => p,
    }
}

fn belief() -> ParticleBelief {
    GaussianMixture::light_dark().sample(300, 7).unwrap()
}

/// Controls that walk the MAP left through the wall's height, 0.3 per step.
fn through_the_wall(k: usize) -> Vec<f64> {
    (0..k).flat_map(|_| [-0.3, 0.0]).collect()
}

#[test]
fn gradient_with_segment_samples_matches_finite_differences() {
    let b = belief();
    let moments = BeliefMoments::from_belief(&b, &MapEstimator::default());
    let problem = problem(Some(8));
    let k = 10;
    let u = through_the_wall(k);
    let cost = BeliefCost::new(&problem, &moments, k, &u).unwrap();
    assert_eq!(cost.segment_samples(), 8);
    let (c, g) = cost.evaluate_with_gradient(&u).unwrap();
    let nodes_only = problem.clone().with_segment_samples(1).unwrap();
    let one = BeliefCost::new(&nodes_only, &moments, k, &u).unwrap();
    assert!(c > one.evaluate(&u).unwrap() + 1.0, "the segments inside the wall add to the cost");
    for j in 0..u.len() {
        let h = 1e-6;
        let (mut up, mut dn) = (u.clone(), u.clone());
        up[j] += h;
        dn[j] -= h;
        let fd = (cost.evaluate(&up).unwrap() - cost.evaluate(&dn).unwrap()) / (2.0 * h);
        assert!((fd - g[j]).abs() <= 1e-5 * g[j].abs().max(1.0), "d/du[{j}]: analytic {} vs fd {fd}", g[j]);
    }
    let (cr, gr) = cost.evaluate_reference(&b, &u).unwrap();
    assert!((cr - c).abs() <= 1e-9 * c.abs(), "reference {cr} vs fast {c}");
    for j in 0..u.len() {
        assert!((gr[j] - g[j]).abs() <= 1e-8 * g[j].abs().max(1.0), "reference gradient {j}");
    }
}

fn inside_wall(p: &[f64]) -> bool {
    let (lo, hi) = WALL;
    p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1]
}

/// Every segment of the MAP path, densely sub-sampled, outside the wall.
fn path_clear(s: &SqpSolution) -> bool {
    (0..s.horizon).all(|t| {
        let (a, b) = (s.state(t), s.state(t + 1));
        (0..=1000).all(|i| {
            let r = i as f64 / 1000.0;
            !inside_wall(&[a[0] + r * (b[0] - a[0]), a[1] + r * (b[1] - a[1])])
        })
    })
}

#[test]
fn plans_do_not_step_over_a_thin_wall() {
    let b = belief();
    for k in [6, 10, 20] {
        let mut solver = SqpSolver::new(problem(None), SqpSettings::default()).unwrap();
        let plan = solver.plan_two_phase(&b, k, None).unwrap().solution;
        assert_eq!(plan.status, SqpStatus::Solved, "K = {k}: {}", plan.message);
        assert!(path_clear(&plan), "K = {k}: a segment crosses the wall");
        assert!(plan.state(k).iter().all(|v| v.abs() < 1e-8));
    }
}
