//! Our planner and Platt's Problem 1 on the same light-dark belief, from Rust alone.
//!
//! cargo run --release --example platt_vs_ours -- [N] [K]

use std::time::Instant;

use beliefplan::*;

fn main() -> Result<()> {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let n = args.first().copied().unwrap_or(1000);
    let k = args.get(1).copied().unwrap_or(20);
    let belief = GaussianMixture::light_dark().sample(n, 0)?;

    let mut ours = SqpSolver::new(PlanningProblem::light_dark()?, SqpSettings::default())?;
    let t = Instant::now();
    let plan = ours.plan(&belief, k, None)?;
    let t_ours = t.elapsed().as_secs_f64();
    println!(
        "ours:  {:?}, {} iterations, {:.3} ms, {} variables, terminal error {:.1e}",
        plan.status,
        plan.iterations,
        t_ours * 1e3,
        plan.controls.len(),
        plan.state(k).iter().fold(0.0f64, |m, v| m.max(v.abs()))
    );

    let platt = PlattPlanner::new(PlattModel::light_dark(), PlattSettings::default())?;
    let t = Instant::now();
    let theirs = platt.plan(&belief, k)?;
    let t_platt = t.elapsed().as_secs_f64();
    println!(
        "Platt: {:?}, {} iterations, {:.1} ms, {} variables ({} by the paper's count), {} rows ({}), max violation {:.1e}",
        theirs.status,
        theirs.iterations,
        t_platt * 1e3,
        theirs.variables,
        theirs.paper_variables,
        theirs.constraint_rows,
        theirs.paper_constraints,
        theirs.max_violation
    );
    println!("Platt / ours: {:.0}x", t_platt / t_ours);
    Ok(())
}
