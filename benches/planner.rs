//! Criterion benchmarks: the belief cost (fast vs literal), the planner on
//! the paper's Table I grid (light-dark, NOTES.md defaults), and a unicycle
//! with range-bearing landmarks (the line search's closed-loop trials
//! against the open-loop ones).
//!
//! cargo bench --bench planner            (all)
//! cargo bench --bench planner -- plan/   (one group)

use std::hint::black_box;
use std::time::Duration;

use beliefplan::*;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn problem() -> PlanningProblem {
    PlanningProblem::light_dark().unwrap()
}

fn belief(n: usize) -> ParticleBelief {
    GaussianMixture::light_dark().sample(n, 1).unwrap()
}

const NS: [usize; 4] = [100, 1_000, 10_000, 100_000];

fn cost(c: &mut Criterion) {
    let p = problem();
    let k = 20;
    let u: Vec<f64> = (0..2 * k).map(|i| 0.1 * (i as f64).sin()).collect();
    let mut g = c.benchmark_group("cost");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(2)).sample_size(20);
    for &n in &NS {
        let b = belief(n);
        let m = BeliefMoments::from_belief(&b, &MapEstimator::default());
        let bc = BeliefCost::new(&p, &m, k, &u).unwrap();
        g.bench_with_input(BenchmarkId::new("fast_gradient", n), &n, |bench, _| {
            bench.iter(|| black_box(bc.evaluate_with_gradient(black_box(&u)).unwrap()))
        });
        g.bench_with_input(BenchmarkId::new("scatter_pass", n), &n, |bench, _| {
            bench.iter(|| black_box(b.scatter_about(black_box(&m.map)).unwrap()))
        });
        g.bench_with_input(BenchmarkId::new("map_estimate", n), &n, |bench, _| {
            bench.iter(|| black_box(MapEstimator::default().estimate(black_box(&b))))
        });
        g.bench_with_input(BenchmarkId::new("reference_gradient", n), &n, |bench, _| {
            bench.iter(|| black_box(bc.evaluate_reference(&b, black_box(&u)).unwrap()))
        });
    }
    g.finish();
}

/// The planner on the paper's Table I grid, three ways: the default (each QP
/// first without bounds by Riccati, Clarabel only when a bound binds), and every
/// QP through Clarabel in sparse and in condensed form.
fn plan(c: &mut Criterion) {
    let mut g = c.benchmark_group("plan");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(2)).sample_size(20);
    let grid: Vec<(usize, usize)> = NS.iter().map(|&n| (20, n)).chain([10, 50, 100].iter().map(|&k| (k, 1000))).collect();
    for (k, n) in grid {
        let b = belief(n);
        for (name, form, screening) in [
            ("default", QpForm::Sparse, true),
            ("clarabel_sparse", QpForm::Sparse, false),
            ("clarabel_condensed", QpForm::Condensed, false),
        ] {
            // The Clarabel rows: every QP by Clarabel (no bound-free step, no Riccati IPM).
            let settings = SqpSettings::builder().qp_form(form).bound_screening(screening).riccati_ipm(screening).build().unwrap();
            let mut solver = SqpSolver::new(problem(), settings).unwrap();
            let id = BenchmarkId::new(format!("{name}/K{k}"), n);
            g.bench_with_input(id, &n, |bench, _| {
                bench.iter(|| {
                    let s = solver.plan(black_box(&b), k, None).unwrap();
                    assert_eq!(s.status, SqpStatus::Solved);
                    black_box(s)
                })
            });
        }
    }
    g.finish();
}

fn replan(c: &mut Criterion) {
    // A receding-horizon replan: warm start from the previous plan shifted by one step.
    let mut g = c.benchmark_group("replan");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(2)).sample_size(20);
    for &k in &[20usize, 100] {
        let b = belief(1000);
        let mut solver = SqpSolver::new(problem(), SqpSettings::default()).unwrap();
        let first = solver.plan(&b, k, None).unwrap();
        let warm = first.shifted_controls(false);
        g.bench_with_input(BenchmarkId::new("warm_K", k), &k, |bench, _| {
            bench.iter(|| black_box(solver.plan(black_box(&b), k, Some(&warm)).unwrap()))
        });
    }
    g.finish();
}

/// A unicycle (x, y, heading), (v, omega) in [-1, 1]^2, two range-bearing
/// landmarks, a goal on the position (as tests/unicycle.rs).
fn unicycle_problem(goal: [f64; 2]) -> PlanningProblem {
    let q = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1e-4, 1e-4, 4e-4]));
    let landmarks = vec![Landmark::new([2.0, 3.0], 0.05, 0.1).unwrap(), Landmark::new([5.0, -1.0], 0.05, 0.1).unwrap()];
    PlanningProblem::new(
        std::sync::Arc::new(UnicycleDynamics::new(0.5, q).unwrap()),
        std::sync::Arc::new(RangeBearingSensor::new(3, [0, 1], 2, landmarks, 1.0, 0.3, 4).unwrap()),
        nalgebra::DVector::from_vec(vec![goal[0], goal[1], 0.0]),
        nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.1, 0.02])),
    )
    .unwrap()
    .with_goal_indices(&[0, 1])
    .unwrap()
    .with_control_box(nalgebra::DVector::from_vec(vec![-1.0, -1.0]), nalgebra::DVector::from_vec(vec![1.0, 1.0]))
    .unwrap()
}

/// First plans of the unicycle: the goal (6, 1) at K = 30 and a far goal
/// (-4, 5) at K = 100 (where the open-loop trials end at max_iterations),
/// with closed-loop and open-loop line-search trials.
fn unicycle(c: &mut Criterion) {
    let mut g = c.benchmark_group("unicycle");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(2)).sample_size(20);
    let cov = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.04, 0.04, 0.05]));
    let b = GaussianMixture::new(vec![(1.0, nalgebra::DVector::from_vec(vec![0.0, 0.0, -0.3]), cov)]).unwrap().sample(1000, 3).unwrap();
    for (name, goal, k) in [("near_K30", [6.0, 1.0], 30usize), ("far_K100", [-4.0, 5.0], 100)] {
        for closed in [true, false] {
            let settings = SqpSettings::builder().closed_loop_search(closed).build().unwrap();
            let mut solver = SqpSolver::new(unicycle_problem(goal), settings).unwrap();
            let id = BenchmarkId::new(format!("{name}/{}", if closed { "closed_loop" } else { "open_loop" }), 1000);
            g.bench_with_input(id, &k, |bench, &k| bench.iter(|| black_box(solver.plan(black_box(&b), k, None).unwrap())));
        }
    }
    g.finish();
}

criterion_group!(benches, cost, plan, replan, unicycle);
criterion_main!(benches);
