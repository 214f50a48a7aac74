//! Probe: plan time of light-dark under several QP settings (a quick look, not a benchmark).
use beliefplan::*;
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

fn main() -> Result<()> {
    let belief = GaussianMixture::light_dark().sample(1000, 0)?;
    for &k in &[20usize, 100] {
        for form in [QpForm::Condensed, QpForm::Sparse] {
            for reuse in [true, false] {
                for tol in [1e-10, 1e-8] {
                    let problem = PlanningProblem::new(
                        Arc::new(LinearDynamics::light_dark(1e-4)?),
                        Arc::new(LightDarkSensor::paper()),
                        DVector::zeros(2),
                        DMatrix::identity(2, 2) * 0.065,
                    )?
                    .with_control_bound(3.16)?;
                    let s = SqpSettings::builder().qp_form(form).reuse_qp_solver(reuse).qp_tolerance(tol).build()?;
                    let mut solver = SqpSolver::new(problem, s)?;
                    let mut times = Vec::new();
                    let mut last = None;
                    for _ in 0..30 {
                        let p = solver.plan(&belief, k, None)?;
                        times.push(p.timings.total);
                        last = Some(p);
                    }
                    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
                    let p = last.unwrap();
                    println!("K={k:3} {:9} reuse={reuse:5} tol={tol:.0e}: median {:.3} ms  it {} qp_it {} status {} kkt {:.1e} viol {:.1e} comp {:.1e} {}", form.name(), times[15]*1e3, p.iterations, p.qp_iterations, p.status, p.kkt_residual, p.constraint_violation, p.complementarity, p.message);
                }
            }
        }
    }
    Ok(())
}
