//! Criterion benchmarks of the comparison method, Platt's Problem 1 (build +
//! Clarabel solve), beside ours on the same cells, so the Rust numbers stand
//! without Python.
//!
//! cargo bench --bench platt
//!
//! Cells: K = 20 with N in {100, 1000}, N = 1000 with K in {10, 50}; with
//! BELIEFPLAN_BENCH_FULL=1 also N = 1e4 (K = 20) and K = 100 (N = 1000),
//! about 14 s and 6.5 s per Platt solve here, ten samples each. N = 1e5 (over
//! 120 s per solve) is left to `beliefplan table`.

use std::hint::black_box;
use std::time::Duration;

use beliefplan::*;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn belief(n: usize) -> ParticleBelief {
    GaussianMixture::light_dark().sample(n, 1).unwrap()
}

fn platt(c: &mut Criterion) {
    let mut g = c.benchmark_group("platt");
    g.warm_up_time(Duration::from_millis(200)).measurement_time(Duration::from_secs(5)).sample_size(10);
    let planner = PlattPlanner::new(PlattModel::light_dark(), PlattSettings::default()).unwrap();
    let mut ours = SqpSolver::new(PlanningProblem::light_dark().unwrap(), SqpSettings::default()).unwrap();
    let mut cells = vec![(20, 100), (20, 1000), (10, 1000), (50, 1000)];
    if std::env::var("BELIEFPLAN_BENCH_FULL").is_ok_and(|v| v == "1") {
        cells.extend([(20, 10_000), (100, 1000)]);
    }
    for (k, n) in cells {
        let b = belief(n);
        let s = planner.plan(&b, k).unwrap();
        assert!(s.is_success(), "Platt K={k} N={n}: {}", s.solver_status);
        g.bench_with_input(BenchmarkId::new(format!("platt/K{k}"), n), &n, |bench, _| {
            bench.iter(|| black_box(planner.plan(black_box(&b), k).unwrap()))
        });
        g.bench_with_input(BenchmarkId::new(format!("ours/K{k}"), n), &n, |bench, _| {
            bench.iter(|| black_box(ours.plan(black_box(&b), k, None).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, platt);
criterion_main!(benches);
