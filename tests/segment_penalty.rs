//! The penalties sampled along the segments between consecutive MAP states:
//! derivatives against finite differences and the literal per-particle
//! reference, and plans that no longer step over a thin wall.

use std::sync::Arc;

use beliefplan::*;
use nalgebra::DVector;

/// A thin wall x1 in [0.95, 1.05], x2 in [-0.2, 0.6], covered by discs
/// 0.1 apart (radius sqrt(2) x its half-width: they cover it), as the
/// loader covers with `max_aspect = 1`.
const WALL: ([f64; 2], [f64; 2]) = ([0.95, -0.2], [1.05, 0.6]);

fn wall_penalty() -> ObstaclePenalty {
    let (lo, hi) = WALL;
    let half = 0.5 * (hi[0] - lo[0]);
    let mut pen = ObstaclePenalty::new(2).unwrap();
    let n = ((hi[1] - lo[1]) / (2.0 * half)).round() as usize;
    for i in 0..n {
        let y = lo[1] + (i as f64 + 0.5) * (hi[1] - lo[1]) / n as f64;
        let c = DVector::from_vec(vec![0.5 * (lo[0] + hi[0]), y]);
        pen.add_from_geometry(c, &[half * 2f64.sqrt(), half * 2f64.sqrt()], None, 0.05, 100.0, 1e-6).unwrap();
    }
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
fn plans_around_a_thin_wall_are_clear_or_say_they_are_not() {
    let b = belief();
    let problem = problem(None).with_obstacle_map(wall_map()).unwrap();
    let mut good = 0;
    for k in [6, 10, 20] {
        let mut solver = SqpSolver::new(problem.clone(), SqpSettings::default()).unwrap();
        let two = solver.plan_two_phase(&b, k, None).unwrap();
        let clear = path_clear(&two.solution);
        assert_eq!(two.collision_free, Some(clear), "K = {k}: the core's check agrees with a dense sub-sampling");
        good += usize::from(clear && two.solution.status == SqpStatus::Solved);
        eprintln!(
            "K = {k}: {:?}, clear {clear}, starts {:?}",
            two.solution.status,
            two.candidates.iter().map(|c| (c.start, c.status, c.collision_free)).collect::<Vec<_>>()
        );
    }
    assert_eq!(good, 3, "solved and clear at every horizon");
}

#[test]
fn a_plan_through_the_wall_is_reported_as_colliding() {
    // The paper's penalty at the states only, started through the wall with
    // big steps: the core's segment check tells, whatever the solve's status.
    let b = belief();
    let problem = problem(Some(1)).with_obstacle_map(wall_map()).unwrap();
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let given = solver.plan_two_phase(&b, 10, Some(&through_the_wall(10))).unwrap();
    assert_eq!(given.collision_free, Some(path_clear(&given.solution)));
}

fn wall_map() -> geometry::ObstacleMap {
    let (lo, hi) = WALL;
    let wall = geometry::ConvexPolygon::rectangle(lo, hi).unwrap();
    let routes = geometry::RouteSettings { margin: 0.05, ..Default::default() };
    geometry::ObstacleMap::new(vec![wall], (0, 1), routes).unwrap()
}

#[test]
fn the_two_phase_plan_reports_its_starts_and_its_collision_check() {
    let b = belief();
    let problem = problem(None).with_obstacle_map(wall_map()).unwrap();
    for all_routes in [false, true] {
        let settings = SqpSettings::builder().all_routes(all_routes).build().unwrap();
        let mut solver = SqpSolver::new(problem.clone(), settings).unwrap();
        let two = solver.plan_two_phase(&b, 10, None).unwrap();
        assert!(!two.candidates.is_empty());
        // The convex start first when its path is clear, else the routes first.
        let convex_path = two.convex.as_ref().expect("phase 1 ran");
        let first_convex = all_routes || path_clear(convex_path);
        assert_eq!(two.candidates[0].start == solver::two_phase::StartKind::Convex, first_convex, "{:?}", two.candidates);
        let chosen = &two.candidates[two.chosen];
        assert_eq!(chosen.status, two.solution.status);
        assert_eq!(two.collision_free, Some(path_clear(&two.solution)), "the core's check agrees with a dense sub-sampling");
        assert_eq!(two.collision_free, Some(true));
        assert_eq!(two.solution.status, SqpStatus::Solved, "{}", two.solution.message);
        if all_routes {
            assert!(two.candidates.len() >= 2, "routes run too: {:?}", two.candidates);
            let best = two.candidates.iter().filter(|c| c.status == SqpStatus::Solved && c.collision_free == Some(true));
            let cheapest = best.map(|c| c.cost).fold(f64::INFINITY, f64::min);
            assert_eq!(chosen.cost, cheapest, "the cheapest good plan is kept");
        }
    }
    // Given controls: one start, no routes.
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let given = solver.plan_two_phase(&b, 10, Some(&through_the_wall(10))).unwrap();
    assert_eq!(given.candidates.len(), 1);
    assert_eq!(given.candidates[0].start, solver::two_phase::StartKind::Given);
}

/// The berth's spread: an extended Kalman filter along the plan. Where the
/// sensor is uninformative it is the prior propagation (S + t Q for A = I);
/// where it is informative it shrinks, below the prior and the sensor's own
/// noise, and never grows past the prior.
#[test]
fn the_predicted_spread_shrinks_where_the_plan_localises() {
    let problem = PlanningProblem::light_dark().unwrap();
    let scatter = nalgebra::DMatrix::from_diagonal(&DVector::from_vec(vec![0.5, 0.5]));
    let moments = BeliefMoments::new(DVector::from_vec(vec![2.5, 0.0]), scatter.clone()).unwrap();
    let k = 12;
    // Toward the light (x1 = 5, where the light-dark noise is smallest), 0.25 per step.
    let u: Vec<f64> = (0..k).flat_map(|_| [0.25, 0.0]).collect();
    let spread = cost::predicted_spread(&problem, &moments, k, &u);
    assert_eq!(spread.len(), k);
    let q = problem.dynamics().process_noise_covariance()[(0, 0)];
    for (t, s) in spread.iter().enumerate() {
        let prior = scatter[(0, 0)] + (t + 1) as f64 * q;
        assert!(s[(0, 0)] <= prior + 1e-12 && s[(1, 1)] <= prior + 1e-12, "stage {t}: {s}");
        assert!(s.symmetric_eigenvalues().iter().all(|&l| l > 0.0), "stage {t}: PD");
    }
    assert!(spread[k - 1][(0, 0)] < 0.05 * scatter[(0, 0)], "localised near the light: {}", spread[k - 1]);
    for t in 1..k {
        assert!(spread[t].trace() <= spread[t - 1].trace() + 1e-9 + 2.0 * q, "no growth beyond the process noise");
    }
}
