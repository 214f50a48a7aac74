//! Integration tests of the solver's parts seen from outside: the observer,
//! the control set's exact projection inside a solve, the step kinds, and
//! the message of an unconverged solve.

use beliefplan::solver::{RecordingObserver, SqpObserver, StepKind};
use beliefplan::*;
use nalgebra::DVector;
use std::sync::{Arc, Mutex};

fn paper_belief(n: usize) -> ParticleBelief {
    GaussianMixture::light_dark().sample(n, 42).unwrap()
}

/// An observer that keeps what it saw where the test can read it after the solve.
struct Shared(Arc<Mutex<RecordingObserver>>);
impl SqpObserver for Shared {
    fn observe(&mut self, info: &solver::IterationInfo) {
        self.0.lock().unwrap().observe(info);
    }
}

#[test]
fn the_observer_sees_every_iteration() {
    let record = Arc::new(Mutex::new(RecordingObserver::default()));
    let mut solver = SqpSolver::new(PlanningProblem::light_dark().unwrap(), SqpSettings::default()).unwrap();
    solver.set_observer(Some(Box::new(Shared(record.clone()))));
    let plan = solver.plan(&paper_belief(500), 20, None).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved);
    let seen = record.lock().unwrap().iterations.clone();
    assert_eq!(seen.len(), plan.iterations);
    assert!(seen.iter().enumerate().all(|(i, s)| s.iteration == i + 1));
    let last = seen.last().unwrap();
    assert_eq!(last.kkt, plan.kkt_residual);
    // The cost it sees is the one the solution reports (the terminal stage included).
    assert!((last.cost - plan.cost).abs() <= 1e-12 * plan.cost.abs(), "observed {} reported {}", last.cost, plan.cost);
    // Light-dark's bounds are inactive at K = 20: every step is bound-free.
    assert!(seen.iter().all(|s| s.kind == StepKind::BoundFree), "{seen:?}");
    assert_eq!(plan.bound_free_solves, plan.iterations);
    // Linear dynamics: never damped.
    assert!(seen.iter().all(|s| s.damping == 0.0));
}

#[test]
fn steps_with_an_active_bound_go_to_clarabel_and_stay_in_the_set() {
    // A tight norm bound and a box: the plan must use both.
    let problem = PlanningProblem::light_dark()
        .unwrap()
        .with_control_bound(0.4)
        .unwrap()
        .with_control_box(DVector::from_vec(vec![-0.35, -0.2]), DVector::from_vec(vec![0.35, 0.2]))
        .unwrap();
    let set = problem.control_set().clone();
    let record = Arc::new(Mutex::new(RecordingObserver::default()));
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    solver.set_observer(Some(Box::new(Shared(record.clone()))));
    // A start outside the set: projected exactly onto it first.
    let start = vec![5.0; 40];
    let plan = solver.plan(&paper_belief(500), 20, Some(&start)).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    assert!(set.sequence_violation(&plan.controls) <= 1e-9, "violation {}", set.sequence_violation(&plan.controls));
    assert!(plan.ipm_solves + plan.clarabel_solves > 0);
    assert!(record.lock().unwrap().iterations.iter().any(|s| s.kind == StepKind::Qp));
    assert!(plan.state(20).iter().all(|v| v.abs() < 1e-8));
}

#[test]
fn an_unconverged_solve_names_the_tests_it_failed() {
    let settings = SqpSettings::builder().max_iterations(1).build().unwrap();
    let mut solver = SqpSolver::new(PlanningProblem::light_dark().unwrap(), settings).unwrap();
    let plan = solver.plan(&paper_belief(500), 20, None).unwrap();
    assert_eq!(plan.status, SqpStatus::MaxIterations);
    assert!(plan.message.contains("stationarity") && plan.message.contains(" > "), "{}", plan.message);
    assert!(plan.controls.iter().all(|v| v.is_finite()), "the best iterate is returned");
}

#[test]
fn beta_is_a_parameter_of_the_solve_not_state_of_the_problem() {
    let mut pen = ObstaclePenalty::new(2).unwrap();
    pen.add_from_geometry(DVector::from_vec(vec![1.0, 0.0]), &[0.2, 0.2], None, 0.1, 100.0, 1e-6).unwrap();
    let problem = PlanningProblem::light_dark().unwrap().with_penalty(Arc::new(pen)).unwrap().with_penalty_weight(1.0).unwrap();
    let mut solver = SqpSolver::new(problem, SqpSettings::default()).unwrap();
    let b = paper_belief(500);
    let moments = BeliefMoments::from_belief(&b, &MapEstimator::default());
    let convex = solver.solve_weighted(&moments, 20, None, 0.0).unwrap();
    assert_eq!(solver.problem().penalty_weight(), 1.0);
    let again = solver.solve_weighted(&moments, 20, None, 0.0).unwrap();
    assert_eq!(convex.controls, again.controls, "same input, same output");
    let full = solver.solve(&moments, 20, Some(&convex.controls)).unwrap();
    assert_ne!(full.controls, convex.controls);
    assert!(solver.solve_weighted(&moments, 20, None, -1.0).is_err());
}
