//! Steps a particle filter on light-dark (predict + update + resample, one
//! thread unless `--parallel`) and prints the time per particle and a
//! fingerprint of the belief: for profiling (callgrind's instruction counts)
//! and for checking that a change leaves the results bit-identical.
//! `--unicycle`: the robot of `unicycle-landmarks` instead (unicycle
//! dynamics, two range-bearing landmarks).
//!
//! cargo run --release --example filter_step -- [particles] [steps] [ess_threshold] [--parallel] [--unicycle]
//!
//! valgrind --tool=callgrind target/release/examples/filter_step 100000 3

use std::sync::Arc;
use std::time::Instant;

use beliefplan::*;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parallel = args.iter().any(|a| a == "--parallel");
    let mut nums = args.iter().filter(|a| !a.starts_with("--"));
    let n: usize = nums.next().map_or(100_000, |a| a.parse().expect("particles: an integer"));
    let steps: usize = nums.next().map_or(10, |a| a.parse().expect("steps: an integer"));
    let ess_threshold: f64 = nums.next().map_or(1.0, |a| a.parse().expect("ess_threshold: a number"));
    let settings = FilterSettings { ess_threshold, parallel_threshold: if parallel { 1 } else { usize::MAX }, ..Default::default() };
    let (mut pf, mut belief, z) = if args.iter().any(|a| a == "--unicycle") {
        // unicycle-landmarks: dt 0.5, its process noise, landmarks (2.5, 2) and (4, 2.5).
        let q = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1e-4, 1e-4, 2e-4]));
        let landmarks = vec![Landmark::new([2.5, 2.0], 0.05, 0.2)?, Landmark::new([4.0, 2.5], 0.05, 0.2)?];
        let sensor = RangeBearingSensor::new(3, [0, 1], 2, landmarks, 0.05, 0.01, 4)?;
        let pf = ParticleFilter::new(Arc::new(UnicycleDynamics::new(0.5, q)?), Arc::new(sensor), settings, 7)?;
        let cov = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.02, 0.02, 0.02]));
        let mean = |y: f64| nalgebra::DVector::from_vec(vec![0.0, y, 0.0]);
        let belief = GaussianMixture::new(vec![(0.5, mean(0.4), cov.clone()), (0.5, mean(-0.4), cov)])?.sample(n, 1)?;
        (pf, belief, vec![3.2, 4.3, 0.9, 0.8])
    } else {
        let pf = ParticleFilter::new(Arc::new(LinearDynamics::light_dark(1e-4)?), Arc::new(LightDarkSensor::paper()), settings, 7)?;
        (pf, GaussianMixture::light_dark().sample(n, 1)?, vec![1.9, 0.3])
    };
    // One step outside the timing: the filter's buffers are sized then.
    pf.step(&mut belief, &[0.1, 0.0], &z)?;
    let t = Instant::now();
    for k in 0..steps {
        pf.step(&mut belief, &[0.1, 0.01 * k as f64], &z)?;
    }
    let dt = t.elapsed().as_secs_f64() / steps.max(1) as f64;
    // Order-sensitive fingerprint of the particles and weights (bit patterns).
    let fold = |h: u64, v: &f64| (h ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3);
    let hp = belief.particles().iter().fold(0xcbf2_9ce4_8422_2325, fold);
    let hw = belief.log_weights().iter().fold(hp, fold);
    println!("N {n}  steps {steps}  {:.3} ms per step  {:.2} ns per particle  fingerprint {hw:016x}", dt * 1e3, dt * 1e9 / n as f64);
    Ok(())
}
