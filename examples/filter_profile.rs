//! Times the parts of one filter step at N = 1e5 (a quick look; the criterion
//! bench `filter` is the measurement).
use std::sync::Arc;
use std::time::Instant;
use beliefplan::*;

fn main() -> Result<()> {
    let n = 100_000;
    let base = GaussianMixture::light_dark().sample(n, 1)?;
    let mut pf = ParticleFilter::new(
        Arc::new(LinearDynamics::light_dark(1e-4)?),
        Arc::new(LightDarkSensor::paper()),
        FilterSettings { ess_threshold: 1.0, ..Default::default() },
        7,
    )?;
    for _ in 0..3 {
        let mut b = base.clone();
        let t = Instant::now();
        pf.predict(&mut b, &[0.1, 0.0])?;
        let t1 = t.elapsed();
        let ll = pf.log_likelihoods(&b, &[1.9, 0.3])?;
        let t2 = t.elapsed();
        b.add_log_weights(&ll)?;
        let t3 = t.elapsed();
        pf.resample(&mut b)?;
        let t4 = t.elapsed();
        let m = b.map_estimate();
        let t5 = t.elapsed();
        println!("predict {:?} loglik {:?} reweight {:?} resample {:?} map {:?} ({m})", t1, t2 - t1, t3 - t2, t4 - t3, t5 - t4);
    }
    Ok(())
}
