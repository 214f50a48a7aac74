//! A unicycle (differential-drive robot): state (x, y, theta), control
//! (v, omega), forward-Euler step of length dt,
//! x' = x + dt v cos(theta), y' = y + dt v sin(theta), theta' = theta + dt omega,
//! with additive Gaussian process noise on the state (G = I_3).
//!
//! The heading is an angle ([`Dynamics::angles`]): the particle filter keeps
//! it wrapped to (-pi, pi], the belief's MAP and scatter treat it on the
//! circle. The planner's rollout leaves it unwrapped (it enters only through
//! cos and sin, and a wrapped rollout would jump).

use nalgebra::{DMatrix, DVector};

use super::dynamics::{check_psd, Dynamics};
use crate::error::{check_finite, BeliefPlanError, Result};
use crate::filter::kernels::{sin_cos, wide, SIN_COS_LIMIT};

/// The heading's index in the unicycle's state.
pub const HEADING: usize = 2;

/// The unicycle's motion model.
#[derive(Debug, Clone)]
pub struct UnicycleDynamics {
    dt: f64,
    q: DMatrix<f64>,
}

impl UnicycleDynamics {
    /// Step `dt` (> 0, finite) and the 3 x 3 process noise covariance `q`
    /// (symmetric positive semi-definite) of the additive noise on (x, y, theta).
    pub fn new(dt: f64, q: DMatrix<f64>) -> Result<Self> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(BeliefPlanError::param("unicycle dt", dt, "must be finite and > 0"));
        }
        if q.nrows() != 3 || q.ncols() != 3 {
            return Err(BeliefPlanError::shape("unicycle process noise covariance", "3x3", format!("{}x{}", q.nrows(), q.ncols())));
        }
        check_finite("unicycle process noise covariance", q.as_slice())?;
        check_psd("unicycle process noise covariance", &q)?;
        Ok(Self { dt, q })
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }
}

impl Dynamics for UnicycleDynamics {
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
        let (s, c) = x[HEADING].sin_cos();
        out[0] = x[0] + self.dt * u[0] * c;
        out[1] = x[1] + self.dt * u[0] * s;
        out[2] = x[2] + self.dt * u[1];
    }
    fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        let (s, c) = x[HEADING].sin_cos();
        a.fill_with_identity();
        a[(0, 2)] = -self.dt * u[0] * s;
        a[(1, 2)] = self.dt * u[0] * c;
        b.fill(0.0);
        b[(0, 0)] = self.dt * c;
        b[(1, 0)] = self.dt * s;
        b[(2, 1)] = self.dt;
    }
    fn noise_input(&self, _x: &DVector<f64>, _u: &DVector<f64>, g: &mut DMatrix<f64>) {
        g.fill_with_identity();
    }
    fn process_noise_covariance(&self) -> &DMatrix<f64> {
        &self.q
    }
    fn step_with_noise(&self, x: &DVector<f64>, u: &DVector<f64>, w: &DVector<f64>, out: &mut DVector<f64>) {
        self.step(x, u, out);
        *out += w;
    }
    /// Over blocks of particles: the headings' sines and cosines by a
    /// branch-free `sin_cos` (vectorised; the library's beyond |theta| =
    /// 1e5), then the steps. Within 2 ulp of the sines and
    /// cosines of [`Dynamics::step`], so within a few ulp of its states.
    fn step_particles(&self, particles: &mut [f64], u: &DVector<f64>, w: &[f64]) {
        const BLOCK: usize = 128;
        let (dv, dw) = (self.dt * u[0], self.dt * u[1]);
        wide(
            #[inline(always)]
            || {
                let (mut th, mut sn, mut cs) = ([0.0; BLOCK], [0.0; BLOCK], [0.0; BLOCK]);
                for (block, wb) in particles.chunks_mut(3 * BLOCK).zip(w.chunks(3 * BLOCK)) {
                    let b = block.len() / 3;
                    for (t, p) in th.iter_mut().zip(block.chunks_exact(3)) {
                        *t = p[2];
                    }
                    for ((t, s), c) in th[..b].iter().zip(&mut sn[..b]).zip(&mut cs[..b]) {
                        (*s, *c) = sin_cos(*t);
                    }
                    for (i, t) in th[..b].iter().enumerate() {
                        if !(t.abs() <= SIN_COS_LIMIT) {
                            (sn[i], cs[i]) = t.sin_cos();
                        }
                    }
                    for ((p, ws), (s, c)) in block.chunks_exact_mut(3).zip(wb.chunks_exact(3)).zip(sn.iter().zip(&cs)) {
                        p[0] += dv * c + ws[0];
                        p[1] += dv * s + ws[1];
                        p[2] += dw + ws[2];
                    }
                }
            },
        )
    }
    fn angles(&self) -> &[usize] {
        &[HEADING]
    }
    /// Only theta enters nonlinearly: d^2/dtheta^2 and d^2/dtheta dv.
    fn curvature(&self, x: &DVector<f64>, u: &DVector<f64>, mu: &DVector<f64>, hxx: &mut DMatrix<f64>, hxu: &mut DMatrix<f64>) {
        let (s, c) = x[HEADING].sin_cos();
        hxx.fill(0.0);
        hxu.fill(0.0);
        hxx[(2, 2)] = -self.dt * u[0] * (mu[0] * c + mu[1] * s);
        hxu[(2, 0)] = self.dt * (mu[1] * c - mu[0] * s);
    }
    /// Each step moves the state by (dt v cos, dt v sin, dt omega), of norm dt |u|_2.
    fn reach_bound(&self, horizon: usize, u_max: f64) -> Option<f64> {
        Some(self.dt * horizon as f64 * u_max)
    }
    /// The position moves dt |v| a step whatever omega does.
    fn reach_bound_box(&self, horizon: usize, lower: &[f64], upper: &[f64]) -> Option<f64> {
        let v = lower[0].abs().max(upper[0].abs());
        v.is_finite().then_some(self.dt * horizon as f64 * v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> UnicycleDynamics {
        UnicycleDynamics::new(0.5, DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4, 1e-3]))).unwrap()
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let m = model();
        for (x, u) in [([0.3, -1.0, 2.9], [0.7, -0.4]), ([1.0, 2.0, -3.1], [-0.2, 1.3]), ([0.0, 0.0, 0.0], [0.0, 0.0])] {
            let (x, u) = (DVector::from_row_slice(&x), DVector::from_row_slice(&u));
            let (mut a, mut b) = (DMatrix::zeros(3, 3), DMatrix::zeros(3, 2));
            m.jacobians(&x, &u, &mut a, &mut b);
            let h = 1e-6;
            let (mut fp, mut fm) = (DVector::zeros(3), DVector::zeros(3));
            for j in 0..3 {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[j] += h;
                xm[j] -= h;
                m.step(&xp, &u, &mut fp);
                m.step(&xm, &u, &mut fm);
                for i in 0..3 {
                    assert!(((fp[i] - fm[i]) / (2.0 * h) - a[(i, j)]).abs() < 1e-8, "A[{i},{j}] at {x:?}");
                }
            }
            for j in 0..2 {
                let (mut up, mut um) = (u.clone(), u.clone());
                up[j] += h;
                um[j] -= h;
                m.step(&x, &up, &mut fp);
                m.step(&x, &um, &mut fm);
                for i in 0..3 {
                    assert!(((fp[i] - fm[i]) / (2.0 * h) - b[(i, j)]).abs() < 1e-8, "B[{i},{j}] at {x:?}");
                }
            }
        }
    }

    #[test]
    fn curvature_matches_the_default_differences() {
        #[derive(Debug)]
        struct Plain(UnicycleDynamics);
        impl Dynamics for Plain {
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
                self.0.step(x, u, out)
            }
            fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
                self.0.jacobians(x, u, a, b)
            }
            fn noise_input(&self, x: &DVector<f64>, u: &DVector<f64>, g: &mut DMatrix<f64>) {
                self.0.noise_input(x, u, g)
            }
            fn process_noise_covariance(&self) -> &DMatrix<f64> {
                self.0.process_noise_covariance()
            }
        }
        let m = model();
        let plain = Plain(m.clone());
        let x = DVector::from_vec(vec![0.3, -1.0, 2.2]);
        let u = DVector::from_vec(vec![0.7, -0.4]);
        let mu = DVector::from_vec(vec![1.5, -0.8, 0.3]);
        let (mut h1, mut c1, mut h2, mut c2) = (DMatrix::zeros(3, 3), DMatrix::zeros(3, 2), DMatrix::zeros(3, 3), DMatrix::zeros(3, 2));
        m.curvature(&x, &u, &mu, &mut h1, &mut c1);
        plain.curvature(&x, &u, &mu, &mut h2, &mut c2);
        assert!((h1 - h2).amax() < 1e-7 && (c1 - c2).amax() < 1e-7);
    }

    #[test]
    fn batched_step_matches_the_per_particle_step() {
        let m = model();
        let mut ps = vec![0.0, 0.0, 0.5, 1.0, -1.0, 3.0];
        let w = vec![0.01, -0.02, 0.03, 0.0, 0.1, -0.2];
        let u = DVector::from_vec(vec![0.8, -0.3]);
        let mut expected = Vec::new();
        for i in 0..2 {
            let mut out = DVector::zeros(3);
            let x = DVector::from_column_slice(&ps[3 * i..3 * i + 3]);
            m.step_with_noise(&x, &u, &DVector::from_column_slice(&w[3 * i..3 * i + 3]), &mut out);
            expected.extend(out.iter().copied());
        }
        m.step_particles(&mut ps, &u, &w);
        for (a, b) in ps.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    /// Over many blocks (and their remainder), headings of every size (the
    /// library's sine and cosine beyond the fast reduction's limit): within
    /// a few ulp of the per-particle step, NaN where the heading is NaN.
    #[test]
    fn blocked_steps_match_the_per_particle_step_for_any_heading() {
        use rand::{Rng, SeedableRng};
        let m = model();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(4);
        let n = 1000;
        let mut ps: Vec<f64> = (0..3 * n)
            .map(|i| match (i % 3, i % 7) {
                (2, 0) => rng.random_range(-1e9..1e9),
                (2, 1) => rng.random_range(-1e5..1e5),
                _ => rng.random_range(-4.0..4.0),
            })
            .collect();
        ps[3 * 17 + 2] = f64::NAN;
        let w: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-0.01..0.01)).collect();
        let u = DVector::from_vec(vec![0.8, -0.3]);
        let mut expected = Vec::new();
        for i in 0..n {
            let mut out = DVector::zeros(3);
            let x = DVector::from_column_slice(&ps[3 * i..3 * i + 3]);
            m.step_with_noise(&x, &u, &DVector::from_column_slice(&w[3 * i..3 * i + 3]), &mut out);
            expected.extend(out.iter().copied());
        }
        m.step_particles(&mut ps, &u, &w);
        for (i, (a, b)) in ps.iter().zip(&expected).enumerate() {
            if i / 3 == 17 {
                assert!(a.is_nan() == b.is_nan(), "particle 17: {a} vs {b}");
                continue;
            }
            assert!((a - b).abs() <= 4.0 * f64::EPSILON * b.abs().max(1.0), "{i}: {a} vs {b}");
        }
    }

    #[test]
    fn reach_bound_holds_for_a_full_speed_rollout() {
        let m = model();
        let bound = m.reach_bound(20, 1.0).unwrap();
        let mut x = DVector::from_vec(vec![0.0, 0.0, 0.0]);
        let mut out = DVector::zeros(3);
        let u = DVector::from_vec(vec![1.0, 0.0]);
        for _ in 0..20 {
            m.step(&x, &u, &mut out);
            x.copy_from(&out);
        }
        assert!((x.norm() - bound).abs() < 1e-12, "a straight run reaches the bound exactly");
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(UnicycleDynamics::new(0.0, DMatrix::zeros(3, 3)).is_err());
        assert!(UnicycleDynamics::new(f64::NAN, DMatrix::zeros(3, 3)).is_err());
        assert!(UnicycleDynamics::new(0.1, DMatrix::zeros(2, 2)).is_err());
        assert!(UnicycleDynamics::new(0.1, -DMatrix::identity(3, 3)).is_err());
    }
}
