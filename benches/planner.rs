//! Criterion benchmarks: the belief cost (fast vs literal) and the planner on
//! the paper's Table I grid (light-dark, NOTES.md defaults).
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

criterion_group!(benches, cost, plan, replan);
criterion_main!(benches);
