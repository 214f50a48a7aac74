//! A range-bearing sensor: to each landmark the range |p - L_k| and the
//! bearing atan2(L_k - p) - theta relative to the robot's heading, each with
//! noise that grows with the range (variance sigma0^2 + sigma1^2 r^2).
//!
//! z = [r_1 .. r_m, b_1 .. b_m]. The designed weight stacks the range part's
//! R_k = w r_k^2 (Lemma 1: trace(W Sigma) convex in the position) and the
//! bearing part's R_k = w r_k^power; the bearing on (x, y, theta) is not
//! convex for any power (NOTES.md decision 3; the sampled-Hessian test in
//! `landmarks.rs`), so the Hessian of its part is the PSD projection of the
//! exact one. The sum of the two parts' Hessians is then PSD, and exact
//! wherever the bearing part is convex.

use nalgebra::{DMatrix, DVector};

use super::angle::wrap_angle;
use super::information::InformationModel;
use super::landmarks::{BearingSensor, Landmark, RangeSensor};
use crate::error::Result;
use crate::filter::kernels::wide;

/// Range and bearing (relative to the heading) to each landmark.
#[derive(Debug, Clone)]
pub struct RangeBearingSensor {
    range: RangeSensor,
    bearing: BearingSensor,
    m: usize,
}

impl RangeBearingSensor {
    /// On a state of dimension `dim` with the position at `position` and the
    /// heading at `heading`; `range_weight` and `bearing_weight` scale the
    /// designed weights, `power` (2 or 4) is the bearing weight's power of r.
    pub fn new(
        dim: usize,
        position: [usize; 2],
        heading: usize,
        landmarks: Vec<Landmark>,
        range_weight: f64,
        bearing_weight: f64,
        power: i32,
    ) -> Result<Self> {
        let m = landmarks.len();
        let bearing = BearingSensor::new(dim, position, Some(heading), landmarks.clone(), bearing_weight, power)?;
        let range = RangeSensor::new(dim, position, landmarks, range_weight)?;
        Ok(Self { range, bearing, m })
    }

    pub fn landmarks(&self) -> &[Landmark] {
        self.range.landmarks()
    }
}

/// Writes the block diagonal [a 0; 0 b] of two m x m matrices into `r` (2m x 2m).
fn block_diagonal(r: &mut DMatrix<f64>, m: usize, fill: impl Fn(&mut DMatrix<f64>, bool)) {
    let mut part = DMatrix::zeros(m, m);
    r.fill(0.0);
    for (k, bearing) in [false, true].into_iter().enumerate() {
        fill(&mut part, bearing);
        r.view_mut((k * m, k * m), (m, m)).copy_from(&part);
    }
}

impl InformationModel for RangeBearingSensor {
    fn state_dim(&self) -> usize {
        self.range.state_dim()
    }
    fn observation_dim(&self) -> usize {
        2 * self.m
    }
    /// Ranges, then bearings wrapped to (-pi, pi].
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
        let mut part = DVector::zeros(self.m);
        self.range.observe(x, &mut part);
        z.rows_mut(0, self.m).copy_from(&part);
        self.bearing.observe(x, &mut part);
        for k in 0..self.m {
            z[self.m + k] = wrap_angle(part[k]);
        }
    }
    fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>) {
        let n = self.state_dim();
        let mut part = DMatrix::zeros(self.m, n);
        self.range.observation_jacobian(x, &mut part);
        h.rows_mut(0, self.m).copy_from(&part);
        self.bearing.observation_jacobian(x, &mut part);
        h.rows_mut(self.m, self.m).copy_from(&part);
    }
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        block_diagonal(
            r,
            self.m,
            |p, bearing| {
                if bearing {
                    self.bearing.noise_covariance(x, p)
                } else {
                    self.range.noise_covariance(x, p)
                }
            },
        );
    }
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        block_diagonal(r, self.m, |p, bearing| if bearing { self.bearing.cost_weight(x, p) } else { self.range.cost_weight(x, p) });
    }
    /// W = W_range + W_bearing (the stacked H^T R H).
    fn information_weight(&self, x: &DVector<f64>, w: &mut DMatrix<f64>) {
        let n = self.state_dim();
        let mut part = DMatrix::zeros(n, n);
        self.range.information_weight(x, w);
        self.bearing.information_weight(x, &mut part);
        *w += part;
    }
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
        let n = self.state_dim();
        let mut part = vec![DMatrix::zeros(n, n); n];
        self.range.information_weight_gradient(x, dw);
        self.bearing.information_weight_gradient(x, &mut part);
        for (d, p) in dw.iter_mut().zip(part) {
            *d += p;
        }
    }
    fn is_convex(&self) -> bool {
        false
    }
    /// The range part's closed form plus the bearing part's (PSD-projected Hessian).
    fn uncertainty_cost(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        let n = self.state_dim();
        let (mut g2, mut h2) = (DVector::zeros(n), DMatrix::zeros(n, n));
        let v = self.range.uncertainty_cost(x, sigma, grad, hess) + self.bearing.uncertainty_cost(x, sigma, &mut g2, &mut h2);
        *grad += g2;
        *hess += h2;
        v
    }
    /// Both parts at once (one offset and one log of the variance a landmark).
    fn log_likelihood(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        self.bearing.log_likelihood_with_ranges(x, z)
    }
    /// The same values over a block of particles, vectorised (AVX2 where the CPU has it).
    fn log_likelihoods(&self, particles: &[f64], z: &[f64], out: &mut [f64]) {
        wide(
            #[inline(always)]
            || self.bearing.log_likelihoods_with_ranges(particles, z, out),
        )
    }
    fn sample_observation(&self, x: &DVector<f64>, xi: &[f64], z: &mut DVector<f64>) {
        let mut r = DMatrix::zeros(2 * self.m, 2 * self.m);
        self.observe(x, z);
        self.noise_covariance(x, &mut r);
        for k in 0..2 * self.m {
            z[k] += r[(k, k)].sqrt() * xi[k];
        }
        for k in self.m..2 * self.m {
            z[k] = wrap_angle(z[k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::information::project_psd;

    fn sensor() -> RangeBearingSensor {
        let lms = vec![Landmark::new([2.0, 1.0], 0.05, 0.1).unwrap(), Landmark::new([-1.0, 3.0], 0.05, 0.05).unwrap()];
        RangeBearingSensor::new(3, [0, 1], 2, lms, 1.0, 0.5, 4).unwrap()
    }

    #[test]
    fn the_joint_likelihood_is_the_sum_of_the_range_and_bearing_ones() {
        let s = sensor();
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for _ in 0..200 {
            let x = DVector::from_fn(3, |_, _| rng.random_range(-4.0..4.0));
            let z: Vec<f64> = (0..4).map(|_| rng.random_range(-4.0..4.0)).collect();
            let parts = s.range.log_likelihood(&x, &z[..2]) + s.bearing.log_likelihood(&x, &z[2..]);
            let joint = s.log_likelihood(&x, &z);
            assert!((joint - parts).abs() <= 1e-12 * parts.abs().max(1.0), "{joint} vs {parts}");
        }
    }

    /// The block path (landmark by landmark over columns of particles,
    /// vectorised) gives the per-particle values bit for bit, over several
    /// blocks and a remainder, on the usual layout and on one with the
    /// position and heading elsewhere in a longer state.
    #[test]
    fn block_likelihoods_are_the_per_particle_ones_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let lms = vec![Landmark::new([2.0, 1.0], 0.05, 0.1).unwrap(), Landmark::new([-1.0, 3.0], 0.05, 0.05).unwrap()];
        let other = RangeBearingSensor::new(5, [3, 0], 1, lms, 1.0, 0.5, 4).unwrap();
        for s in [sensor(), other] {
            let d = s.state_dim();
            let n = 1000;
            let particles: Vec<f64> = (0..n * d).map(|_| rng.random_range(-6.0..6.0)).collect();
            let z: Vec<f64> = (0..4).map(|_| rng.random_range(-3.0..3.0)).collect();
            let mut block = vec![0.0; n];
            s.log_likelihoods(&particles, &z, &mut block);
            for (i, b) in block.iter().enumerate() {
                let x = DVector::from_column_slice(&particles[i * d..(i + 1) * d]);
                assert_eq!(b.to_bits(), s.log_likelihood(&x, &z).to_bits(), "particle {i}");
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences_and_w_is_h_r_h() {
        let s = sensor();
        let x = DVector::from_vec(vec![0.4, -0.3, 2.8]);
        let mut h = DMatrix::zeros(4, 3);
        s.observation_jacobian(&x, &mut h);
        let (mut zp, mut zm) = (DVector::zeros(4), DVector::zeros(4));
        for j in 0..3 {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] += 1e-6;
            xm[j] -= 1e-6;
            s.observe(&xp, &mut zp);
            s.observe(&xm, &mut zm);
            for i in 0..4 {
                let d = if i >= 2 { wrap_angle(zp[i] - zm[i]) } else { zp[i] - zm[i] };
                assert!((d / 2e-6 - h[(i, j)]).abs() < 1e-6, "H[{i},{j}]");
            }
        }
        let (mut r, mut w) = (DMatrix::zeros(4, 4), DMatrix::zeros(3, 3));
        s.cost_weight(&x, &mut r);
        s.information_weight(&x, &mut w);
        assert!((h.transpose() * r * h - w).amax() < 1e-10);
    }

    #[test]
    fn cost_gradient_matches_differences_and_hessian_is_psd() {
        let s = sensor();
        let sigma = DMatrix::from_row_slice(3, 3, &[0.3, 0.05, 0.02, 0.05, 0.2, 0.0, 0.02, 0.0, 0.4]);
        for x in [[0.4, -0.3, 2.8], [1.5, 2.0, -3.0], [-2.0, 0.5, 0.1]] {
            let x = DVector::from_row_slice(&x);
            let (mut g, mut hs) = (DVector::zeros(3), DMatrix::zeros(3, 3));
            let v = s.uncertainty_cost(&x, &sigma, &mut g, &mut hs);
            let mut w = DMatrix::zeros(3, 3);
            s.information_weight(&x, &mut w);
            assert!((v - w.dot(&sigma)).abs() < 1e-10 * v.abs().max(1.0));
            for k in 0..3 {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[k] += 1e-6;
                xm[k] -= 1e-6;
                let (mut g2, mut h2) = (DVector::zeros(3), DMatrix::zeros(3, 3));
                let fd = (s.uncertainty_cost(&xp, &sigma, &mut g2, &mut h2) - s.uncertainty_cost(&xm, &sigma, &mut g2, &mut h2)) / 2e-6;
                assert!((fd - g[k]).abs() < 1e-5 * g[k].abs().max(1.0), "gradient {k} at {x:?}: {fd} vs {}", g[k]);
            }
            let mut projected = hs.clone();
            project_psd(&mut projected);
            assert!((projected - &hs).amax() < 1e-9, "the Hessian is already PSD");
            assert!(hs.symmetric_eigenvalues().min() > -1e-10);
        }
    }

    #[test]
    fn likelihood_and_samples_wrap_the_bearings() {
        let s = sensor();
        let x = DVector::from_vec(vec![0.4, -0.3, 3.1]);
        let mut z = DVector::zeros(4);
        s.observe(&x, &mut z);
        assert!(z.rows(2, 2).iter().all(|b| *b > -std::f64::consts::PI && *b <= std::f64::consts::PI));
        let mut shifted = z.clone();
        shifted[3] += std::f64::consts::TAU;
        assert!((s.log_likelihood(&x, z.as_slice()) - s.log_likelihood(&x, shifted.as_slice())).abs() < 1e-9);
        let mut sample = DVector::zeros(4);
        s.sample_observation(&x, &[0.0, 0.0, 30.0, -30.0], &mut sample);
        assert!(sample.rows(2, 2).iter().all(|b| *b > -std::f64::consts::PI && *b <= std::f64::consts::PI));
        assert_eq!(sample[0], z[0]);
    }

    #[test]
    fn rejects_a_heading_on_the_position() {
        let lms = vec![Landmark::new([2.0, 1.0], 0.05, 0.1).unwrap()];
        assert!(RangeBearingSensor::new(3, [0, 1], 1, lms.clone(), 1.0, 1.0, 4).is_err());
        assert!(RangeBearingSensor::new(3, [0, 1], 2, lms.clone(), 0.0, 1.0, 4).is_err());
        assert!(RangeBearingSensor::new(3, [0, 1], 2, vec![], 1.0, 1.0, 4).is_err());
    }
}
