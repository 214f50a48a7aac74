//! Criterion benchmark of one particle-filter step on light-dark (2-D):
//! predict + update + resample (forced, ess_threshold = 1) + MAP estimate,
//! on one belief stepped repeatedly as the closed loop does; and the filter
//! step alone (no MAP) from 1e5 to 1e6 particles, on one thread and on the
//! default rayon pool (the per-particle cost across the cache sizes); and the
//! step's halves, predict and update, at 1e5 on one thread.
//!
//! cargo bench --bench filter

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use beliefplan::*;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn step(c: &mut Criterion) {
    let mut g = c.benchmark_group("filter");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(3)).sample_size(20);
    for &n in &[1_000usize, 10_000, 100_000] {
        let belief = GaussianMixture::light_dark().sample(n, 1).unwrap();
        let settings = FilterSettings { ess_threshold: 1.0, ..Default::default() };
        let mut pf =
            ParticleFilter::new(Arc::new(LinearDynamics::light_dark(1e-4).unwrap()), Arc::new(LightDarkSensor::paper()), settings, 7)
                .unwrap();
        // As in the closed loop: one belief, stepped again and again.
        let mut bel = belief.clone();
        g.bench_with_input(BenchmarkId::new("step_with_map", n), &n, |b, _| {
            b.iter(|| {
                pf.step(&mut bel, &[0.0, 0.0], &[1.9, 0.3]).unwrap();
                black_box(bel.map_estimate())
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("filter_step");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(3)).sample_size(10);
    for &n in &[100_000usize, 500_000, 1_000_000] {
        for (name, parallel_threshold) in [("one_thread", usize::MAX), ("parallel", FilterSettings::default().parallel_threshold)] {
            let settings = FilterSettings { ess_threshold: 1.0, parallel_threshold, ..Default::default() };
            let mut pf =
                ParticleFilter::new(Arc::new(LinearDynamics::light_dark(1e-4).unwrap()), Arc::new(LightDarkSensor::paper()), settings, 7)
                    .unwrap();
            let mut bel = GaussianMixture::light_dark().sample(n, 1).unwrap();
            g.throughput(criterion::Throughput::Elements(n as u64));
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| black_box(pf.step(&mut bel, &[0.0, 0.0], &[1.9, 0.3]).unwrap()))
            });
        }
    }
    g.finish();
    // The step's two halves on one thread at 1e5: predict (noise and motion) and update (likelihood, weights, resampling).
    let mut g = c.benchmark_group("filter_parts");
    g.warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(3)).sample_size(10);
    let n = 100_000;
    let settings = FilterSettings { ess_threshold: 1.0, parallel_threshold: usize::MAX, ..Default::default() };
    let mut pf =
        ParticleFilter::new(Arc::new(LinearDynamics::light_dark(1e-4).unwrap()), Arc::new(LightDarkSensor::paper()), settings, 7).unwrap();
    let mut bel = GaussianMixture::light_dark().sample(n, 1).unwrap();
    g.throughput(criterion::Throughput::Elements(n as u64));
    g.bench_with_input(BenchmarkId::new("predict_one_thread", n), &n, |b, _| b.iter(|| pf.predict(&mut bel, &[0.0, 0.0]).unwrap()));
    g.bench_with_input(BenchmarkId::new("update_one_thread", n), &n, |b, _| {
        b.iter(|| black_box(pf.update(&mut bel, &[1.9, 0.3]).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
