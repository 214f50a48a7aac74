//! The model traits carry a nonlinear motion model and a landmark sensor
//! unchanged: a unicycle with a range sensor, defined here from the public
//! traits only, planned by the same SQP (relinearised every iteration).

use std::sync::Arc;

use beliefplan::*;
use nalgebra::{DMatrix, DVector};

/// x = (px, py, theta), u = (v, omega), unit time step.
#[derive(Debug)]
struct Unicycle {
    q: DMatrix<f64>,
}

impl Dynamics for Unicycle {
    fn state_dim(&self) -> usize {
        3
    }
    fn control_dim(&self) -> usize {
        2
    }
    fn noise_dim(&self) -> usize {
        3
    }
    fn step(&self, x: &DVector<f64>, u: &DVector<f64>, out: &mut DVector<f64>) {
        out[0] = x[0] + u[0] * x[2].cos();
        out[1] = x[1] + u[0] * x[2].sin();
        out[2] = x[2] + u[1];
    }
    fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        a.fill_with_identity();
        a[(0, 2)] = -u[0] * x[2].sin();
        a[(1, 2)] = u[0] * x[2].cos();
        b.fill(0.0);
        b[(0, 0)] = x[2].cos();
        b[(1, 0)] = x[2].sin();
        b[(2, 1)] = 1.0;
    }
    fn noise_input(&self, _x: &DVector<f64>, _u: &DVector<f64>, g: &mut DMatrix<f64>) {
        g.fill_with_identity();
    }
    fn process_noise_covariance(&self) -> &DMatrix<f64> {
        &self.q
    }
}

/// Range to a landmark L: h = |p - L|, designed weight R = |p - L|^2 (the
/// paper's Example 1), so W = [(p - L)(p - L)^T, 0; 0, 0].
#[derive(Debug)]
struct Range {
    l: [f64; 2],
}

impl InformationModel for Range {
    fn state_dim(&self) -> usize {
        3
    }
    fn observation_dim(&self) -> usize {
        1
    }
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
        z[0] = ((x[0] - self.l[0]).powi(2) + (x[1] - self.l[1]).powi(2)).sqrt();
    }
    fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>) {
        let (dx, dy) = (x[0] - self.l[0], x[1] - self.l[1]);
        let r = (dx * dx + dy * dy).sqrt().max(1e-12);
        h[(0, 0)] = dx / r;
        h[(0, 1)] = dy / r;
        h[(0, 2)] = 0.0;
    }
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        r[(0, 0)] = 0.01 * (1.0 + (x[0] - self.l[0]).powi(2) + (x[1] - self.l[1]).powi(2));
    }
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        r[(0, 0)] = (x[0] - self.l[0]).powi(2) + (x[1] - self.l[1]).powi(2);
    }
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
        let d = [x[0] - self.l[0], x[1] - self.l[1]];
        for (m, g) in dw.iter_mut().enumerate() {
            g.fill(0.0);
            if m < 2 {
                // d/dx_m of d d^T = e_m d^T + d e_m^T on the position block.
                for j in 0..2 {
                    g[(m, j)] += d[j];
                    g[(j, m)] += d[j];
                }
            }
        }
    }
    fn is_convex(&self) -> bool {
        true
    }
}

fn problem(information_scale: f64) -> PlanningProblem {
    PlanningProblem::new(
        Arc::new(Unicycle { q: DMatrix::identity(3, 3) * 1e-4 }),
        Arc::new(Range { l: [1.0, 2.5] }),
        DVector::from_vec(vec![3.0, 1.0, 0.0]),
        DMatrix::identity(2, 2) * 0.5,
    )
    .unwrap()
    .with_control_bound(2.0)
    .unwrap()
    .with_information_scale(information_scale)
    .unwrap()
}

fn belief() -> ParticleBelief {
    GaussianMixture::new(vec![(1.0, DVector::zeros(3), DMatrix::from_diagonal(&DVector::from_vec(vec![0.05, 0.05, 0.01])))])
        .unwrap()
        .sample(500, 3)
        .unwrap()
}

fn forward_guess(k: usize) -> Vec<f64> {
    (0..k).flat_map(|_| [0.15, 0.0]).collect()
}

#[test]
fn default_hessian_matches_closed_form_for_the_range_sensor() {
    // The trait's default uncertainty_cost (value, gradient from dW, Hessian by
    // differencing) against the closed form trace(W Sigma) = d^T Sigma_pp d.
    let s = Range { l: [1.0, 2.5] };
    let sigma = DMatrix::from_row_slice(3, 3, &[0.3, 0.1, 0.0, 0.1, 0.2, 0.05, 0.0, 0.05, 0.1]);
    let x = DVector::from_vec(vec![0.4, -0.7, 0.3]);
    let mut g = DVector::zeros(3);
    let mut h = DMatrix::zeros(3, 3);
    let v = s.uncertainty_cost(&x, &sigma, &mut g, &mut h);
    let d = nalgebra::Vector2::new(x[0] - 1.0, x[1] - 2.5);
    let spp = sigma.fixed_view::<2, 2>(0, 0).into_owned();
    assert!((v - d.dot(&(spp * d))).abs() < 1e-12);
    let g_exact = 2.0 * spp * d;
    assert!((g[0] - g_exact[0]).abs() < 1e-12 && (g[1] - g_exact[1]).abs() < 1e-12 && g[2].abs() < 1e-15);
    for i in 0..2 {
        for j in 0..2 {
            assert!((h[(i, j)] - 2.0 * spp[(i, j)]).abs() < 1e-6);
        }
    }
}

#[test]
fn unicycle_gradient_matches_finite_differences() {
    let p = problem(1.0);
    let b = belief();
    let k = 12;
    let u: Vec<f64> = (0..2 * k).map(|i| 0.2 + 0.05 * (i as f64 * 0.9).sin()).collect();
    let m = BeliefMoments::from_belief(&b, &MapEstimator::default());
    let cost = BeliefCost::new(&p, &m, k, &u).unwrap();
    let (_, g) = cost.evaluate_with_gradient(&u).unwrap();
    let (lit, gl) = cost.evaluate_reference(&b, &u).unwrap();
    assert!((cost.evaluate(&u).unwrap() - lit).abs() <= 1e-10 * lit.abs());
    for i in 0..u.len() {
        let h = 1e-6;
        let (mut up, mut um) = (u.clone(), u.clone());
        up[i] += h;
        um[i] -= h;
        let fd = (cost.evaluate(&up).unwrap() - cost.evaluate(&um).unwrap()) / (2.0 * h);
        assert!((fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()), "d/du[{i}]: {} vs {fd}", g[i]);
        assert!((gl[i] - g[i]).abs() < 1e-9 * (1.0 + g[i].abs()));
    }
}

#[test]
fn unicycle_plans_to_the_goal_pose_and_toward_the_landmark() {
    let b = belief();
    let k = 20;
    let mut with_info = SqpSolver::new(problem(1.0), SqpSettings::default()).unwrap();
    let plan = with_info.plan(&b, k, Some(&forward_guess(k))).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    let xk = plan.state(k);
    assert!((xk[0] - 3.0).abs() <= 1e-8 && (xk[1] - 1.0).abs() <= 1e-8 && xk[2].abs() <= 1e-8, "terminal {xk:?}");
    assert!(plan.kkt_residual <= 1e-6, "kkt {}", plan.kkt_residual);
    for t in 0..k {
        let n = plan.control(t).iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(n <= 2.0 + 1e-9);
    }
    // Ignoring information, the plan keeps farther from the landmark.
    let mut blind = SqpSolver::new(problem(0.0), SqpSettings::default()).unwrap();
    let plain = blind.plan(&b, k, Some(&forward_guess(k))).unwrap();
    assert_eq!(plain.status, SqpStatus::Solved, "{}", plain.message);
    let closest = |s: &SqpSolution| {
        (0..=k).map(|t| ((s.state(t)[0] - 1.0).powi(2) + (s.state(t)[1] - 2.5).powi(2)).sqrt()).fold(f64::INFINITY, f64::min)
    };
    assert!(closest(&plan) < closest(&plain) - 0.2, "{} vs {}", closest(&plan), closest(&plain));
}

#[test]
fn uncontrollable_linearisation_is_a_status_not_a_panic() {
    // At v = 0 the unicycle's linearisation cannot move sideways: the first QP
    // from zero controls has no feasible point for a goal off the heading line.
    let moments = BeliefMoments::new(DVector::zeros(3), DMatrix::identity(3, 3) * 0.05).unwrap();
    let mut solver = SqpSolver::new(problem(1.0), SqpSettings::default()).unwrap();
    let plan = solver.solve(&moments, 20, Some(&[0.0; 40])).unwrap();
    assert_eq!(plan.status, SqpStatus::Infeasible);
    assert!(plan.message.contains("linearised"), "{}", plan.message);
    assert_eq!(plan.controls.len(), 40);
    // Without a start, the planner fits the straight line first (off zero controls) and solves.
    let plan = solver.solve(&moments, 20, None).unwrap();
    assert_eq!(plan.status, SqpStatus::Solved, "{}", plan.message);
    let xk = plan.state(20);
    assert!((xk[0] - 3.0).abs() <= 1e-8 && (xk[1] - 1.0).abs() <= 1e-8 && xk[2].abs() <= 1e-8, "{xk:?}");
}

#[test]
fn time_limit_is_a_status() {
    let b = belief();
    let settings = SqpSettings::builder().time_limit(Some(1e-9)).build().unwrap();
    let mut solver = SqpSolver::new(problem(1.0), settings).unwrap();
    let plan = solver.plan(&b, 20, Some(&forward_guess(20))).unwrap();
    assert_eq!(plan.status, SqpStatus::TimeLimit);
    assert!(plan.cost.is_finite());
}
