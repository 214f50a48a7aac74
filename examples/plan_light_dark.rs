//! Plans the paper's light-dark problem from Rust alone and prints the plan.
//!
//! cargo run --release --example plan_light_dark -- [particles] [horizon]

use std::sync::Arc;

use beliefplan::*;
use nalgebra::{DMatrix, DVector};

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(1000, |a| a.parse().expect("particles: an integer"));
    let k: usize = args.next().map_or(20, |a| a.parse().expect("horizon: an integer"));
    let problem = PlanningProblem::new(
        Arc::new(LinearDynamics::light_dark(1e-4)?),
        Arc::new(LightDarkSensor::paper()),
        DVector::zeros(2),
        DMatrix::identity(2, 2) * 0.065,
    )?
    .with_control_bound(3.16)?;
    let belief = GaussianMixture::light_dark().sample(n, 0)?;
    let verbose = std::env::var("BELIEFPLAN_VERBOSE").is_ok();
    let mut solver = SqpSolver::new(problem, SqpSettings::builder().verbose(verbose).build()?)?;
    let plan = solver.plan(&belief, k, None)?;
    println!(
        "status {}  cost {:.6}  iterations {}  kkt {:.2e}  violation {:.2e}  time {:.3} ms ({} QP)",
        plan.status,
        plan.cost,
        plan.iterations,
        plan.kkt_residual,
        plan.constraint_violation,
        plan.timings.total * 1e3,
        plan.qp_form.name()
    );
    println!("timings: {:?}", plan.timings);
    for t in 0..=k {
        let x = plan.state(t);
        if t < k {
            let u = plan.control(t);
            println!("t={t:3}  x=({:+.4}, {:+.4})  u=({:+.4}, {:+.4})", x[0], x[1], u[0], u[1]);
        } else {
            println!("t={t:3}  x=({:+.4}, {:+.4})", x[0], x[1]);
        }
    }
    Ok(())
}
