//! Times the parts of a plan on light-dark at N = 100 and 1e5: the
//! `BeliefSummary` pass, the MAP (the grid's binning and smoothing), the SQP
//! alone (from the plan's moments) and the whole plan (all of them); the best
//! of nine batches.
//!
//! cargo run --release --example plan_parts
//! RAYON_NUM_THREADS=1 cargo run --release --example plan_parts   (one thread)
use beliefplan::belief::summary::BeliefSummary;
use beliefplan::cost::BeliefMoments;
use beliefplan::*;
use std::time::Instant;
fn best<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    (0..9)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() / reps as f64 * 1e6
        })
        .fold(f64::INFINITY, f64::min)
}
fn main() {
    for &n in &[100usize, 100_000] {
        let b = GaussianMixture::light_dark().sample(n, 1).unwrap();
        let est = MapEstimator::default();
        let reps = if n > 1000 { 200 } else { 2000 };
        let s = BeliefSummary::of(&b);
        let moments = BeliefMoments::from_belief(&b, &est);
        let mut solver = SqpSolver::new(PlanningProblem::light_dark().unwrap(), SqpSettings::default()).unwrap();
        {
            let ts = best(reps, || {
                std::hint::black_box(BeliefSummary::of(&b));
            });
            let tm = best(reps, || {
                std::hint::black_box(est.estimate_summarised(&b, &s));
            });
            let tq = best(reps, || {
                std::hint::black_box(solver.solve(&moments, 20, None).unwrap());
            });
            let tp = best(reps, || {
                std::hint::black_box(solver.plan(&b, 20, None).unwrap());
            });
            println!("N={n}: summary {ts:.1} us, map {tm:.1} us, sqp {tq:.1} us, plan {tp:.1} us");
        }
    }
}
