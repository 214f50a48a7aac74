//! The light-dark domain's sensor (Platt et al.; the paper's Section VI-A).
//!
//! z = x + v, v ~ N(0, s(x) I) with s(x) = 1 / (1 + gain * max(x_a - offset, 0)):
//! the sensor improves to the right of `offset` along axis a ("the light").
//! The clamp keeps s defined and bounded by 1 in the dark (1 / (1 + 2 x) has
//! a pole at x = -1/2) at the price of a concave kink at x_a = offset.
//!
//! The designed weight is the noise covariance, R(x) = s(x) I, and H = I,
//! so W(x) = s(x) I and phi(x; Sigma) = s(x) trace(Sigma): convex in the light
//! (s'' > 0) and flat in the dark ([`DarkExtension::Clamp`], the default).
//! A plan whose MAP path lies wholly in the dark then sees no gradient toward
//! the light; [`DarkExtension::Tangent`] continues the *cost weight* (not the
//! noise) linearly into the dark, s_w = 1 - gain (x_a - offset), which makes it
//! C^1 and convex everywhere, so the planner heads for the light from anywhere.

use nalgebra::{DMatrix, DVector};

use super::information::InformationModel;
use crate::error::{BeliefPlanError, Result};
use crate::filter::kernels::wide;

/// How the designed cost weight continues into the dark (x_a < offset).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DarkExtension {
    /// s_w = 1, the noise variance itself (flat; concave kink at the boundary).
    Clamp,
    /// s_w = 1 - gain (x_a - offset), the tangent at the boundary (convex, C^1).
    Tangent,
}

/// The light-dark sensor.
#[derive(Debug, Clone)]
pub struct LightDarkSensor {
    dim: usize,
    axis: usize,
    gain: f64,
    offset: f64,
    extension: DarkExtension,
}

impl LightDarkSensor {
    /// `dim`: state (= observation) dimension; `axis`: the coordinate along
    /// which the light grows; `gain`: the slope (2 in the paper); `offset`: where
    /// the light begins (0 in the paper).
    pub fn new(dim: usize, axis: usize, gain: f64, offset: f64) -> Result<Self> {
        if dim == 0 {
            return Err(BeliefPlanError::param("light-dark dim", dim, "must be >= 1"));
        }
        if axis >= dim {
            return Err(BeliefPlanError::param("light-dark axis", axis, format!("must be < dim = {dim}")));
        }
        if !(gain > 0.0 && gain.is_finite()) {
            return Err(BeliefPlanError::param("light-dark gain", gain, "must be finite and > 0"));
        }
        if !offset.is_finite() {
            return Err(BeliefPlanError::param("light-dark offset", offset, "must be finite"));
        }
        Ok(Self { dim, axis, gain, offset, extension: DarkExtension::Clamp })
    }

    /// Chooses how the cost weight continues into the dark (the observation
    /// noise stays clamped either way).
    pub fn with_dark_extension(mut self, extension: DarkExtension) -> Self {
        self.extension = extension;
        self
    }

    pub fn dark_extension(&self) -> DarkExtension {
        self.extension
    }

    /// The paper's light-dark sensor: 2-D, light along x1, gain 2, offset 0.
    pub fn paper() -> Self {
        Self { dim: 2, axis: 0, gain: 2.0, offset: 0.0, extension: DarkExtension::Clamp }
    }

    /// Noise variance s(x) (clamped to 1 in the dark).
    #[inline]
    fn noise_scale(&self, x: &DVector<f64>) -> f64 {
        let m = x[self.axis] - self.offset;
        if m > 0.0 {
            1.0 / (1.0 + self.gain * m)
        } else {
            1.0
        }
    }

    /// The cost weight s_w(x), s_w'(x), s_w''(x) along the light axis
    /// (one-sided from the dark at the boundary).
    #[inline]
    fn scale(&self, x: &DVector<f64>) -> (f64, f64, f64) {
        let m = x[self.axis] - self.offset;
        if m > 0.0 {
            let d = 1.0 + self.gain * m;
            let s = 1.0 / d;
            (s, -self.gain * s * s, 2.0 * self.gain * self.gain * s * s * s)
        } else {
            match self.extension {
                DarkExtension::Clamp => (1.0, 0.0, 0.0),
                DarkExtension::Tangent => (1.0 - self.gain * m, -self.gain, 0.0),
            }
        }
    }

    /// The noise variance s(x) (per axis).
    pub fn noise_variance(&self, x: &DVector<f64>) -> f64 {
        self.noise_scale(x)
    }

    /// [`InformationModel::log_likelihoods`] with the dimension D known at
    /// compile time (0: `self.dim` at run time); inlined into [`wide`]'s body.
    #[inline(always)]
    fn log_likelihoods_d<const D: usize>(&self, particles: &[f64], z: &[f64], out: &mut [f64]) {
        let d = if D == 0 { self.dim } else { D };
        let (axis, gain, offset) = (self.axis, self.gain, self.offset);
        let half_dim = 0.5 * d as f64;
        let z = &z[..d];
        for (p, o) in particles.chunks_exact(d).zip(out.iter_mut()) {
            let p = &p[..d];
            // As `noise_scale` and `log_likelihood`, operation for operation.
            let m = p[axis] - offset;
            let s = if m > 0.0 { 1.0 / (1.0 + gain * m) } else { 1.0 };
            let r2: f64 = p.iter().zip(z).map(|(a, b)| (b - a) * (b - a)).sum();
            *o = -0.5 * r2 / s - half_dim * s.ln();
        }
    }
}

impl InformationModel for LightDarkSensor {
    fn state_dim(&self) -> usize {
        self.dim
    }
    fn observation_dim(&self) -> usize {
        self.dim
    }
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
        z.copy_from(x);
    }
    fn observation_jacobian(&self, _x: &DVector<f64>, h: &mut DMatrix<f64>) {
        h.fill_with_identity();
    }
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        r.fill_with_identity();
        *r *= self.noise_scale(x);
    }
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        r.fill_with_identity();
        *r *= self.scale(x).0;
    }
    fn information_weight(&self, x: &DVector<f64>, w: &mut DMatrix<f64>) {
        self.cost_weight(x, w);
    }
    /// Isotropic Gaussian: -|z - x|^2 / (2 s) - (n / 2) log s.
    fn log_likelihood(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        let s = self.noise_scale(x);
        let r2: f64 = x.iter().zip(z).map(|(a, b)| (b - a) * (b - a)).sum();
        -0.5 * r2 / s - 0.5 * self.dim as f64 * s.ln()
    }
    /// The closed form over a block of particles (2-D unrolled), the same
    /// arithmetic in the same order as [`Self::log_likelihood`], so bit for bit
    /// its values.
    fn log_likelihoods(&self, particles: &[f64], z: &[f64], out: &mut [f64]) {
        wide(
            #[inline(always)]
            || match self.dim {
                1 => self.log_likelihoods_d::<1>(particles, z, out),
                2 => self.log_likelihoods_d::<2>(particles, z, out),
                3 => self.log_likelihoods_d::<3>(particles, z, out),
                _ => self.log_likelihoods_d::<0>(particles, z, out),
            },
        )
    }
    fn sample_observation(&self, x: &DVector<f64>, xi: &[f64], z: &mut DVector<f64>) {
        let sd = self.noise_scale(x).sqrt();
        for i in 0..self.dim {
            z[i] = x[i] + sd * xi[i];
        }
    }
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
        let (_, ds, _) = self.scale(x);
        for (m, d) in dw.iter_mut().enumerate() {
            d.fill(0.0);
            if m == self.axis {
                d.fill_diagonal(ds);
            }
        }
    }
    /// With the clamp: convex for x_a > offset, flat below, a concave kink
    /// between, so not globally convex. With the tangent: convex everywhere.
    fn is_convex(&self) -> bool {
        self.extension == DarkExtension::Tangent
    }
    fn uncertainty_cost(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        let (s, ds, dds) = self.scale(x);
        let tr = sigma.trace();
        grad.fill(0.0);
        hess.fill(0.0);
        grad[self.axis] = ds * tr;
        hess[(self.axis, self.axis)] = dds * tr;
        s * tr
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Wraps the light-dark sensor but keeps only the required methods, so
    /// the trait's default implementations are exercised.
    #[derive(Debug)]
    struct Plain(LightDarkSensor);
    impl InformationModel for Plain {
        fn state_dim(&self) -> usize {
            2
        }
        fn observation_dim(&self) -> usize {
            2
        }
        fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
            self.0.observe(x, z)
        }
        fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>) {
            self.0.observation_jacobian(x, h)
        }
        fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
            self.0.noise_covariance(x, r)
        }
        fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
            self.0.cost_weight(x, r)
        }
        fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
            self.0.information_weight_gradient(x, dw)
        }
    }

    fn fd_check(model: &dyn InformationModel, x: &DVector<f64>, sigma: &DMatrix<f64>) {
        let n = x.len();
        let mut g = DVector::zeros(n);
        let mut h = DMatrix::zeros(n, n);
        model.uncertainty_cost(x, sigma, &mut g, &mut h);
        let mut gd = DVector::zeros(n);
        let mut hd = DMatrix::zeros(n, n);
        for k in 0..n {
            let eps = 1e-6;
            let mut p = x.clone();
            p[k] += eps;
            let fp = model.uncertainty_cost(&p, sigma, &mut gd, &mut hd);
            p[k] -= 2.0 * eps;
            let fm = model.uncertainty_cost(&p, sigma, &mut gd, &mut hd);
            let fd = (fp - fm) / (2.0 * eps);
            assert!((fd - g[k]).abs() < 1e-7 * (1.0 + g[k].abs()), "grad[{k}]: analytic {} fd {}", g[k], fd);
        }
    }

    #[test]
    fn light_dark_gradient_and_hessian() {
        let m = LightDarkSensor::paper();
        let sigma = DMatrix::from_row_slice(2, 2, &[0.3, 0.05, 0.05, 0.2]);
        for &x1 in &[0.3, 1.0, 2.5, 7.0, -1.0] {
            let x = DVector::from_vec(vec![x1, 0.4]);
            fd_check(&m, &x, &sigma);
            // Hessian against differenced gradient.
            let mut g = DVector::zeros(2);
            let mut h = DMatrix::zeros(2, 2);
            m.uncertainty_cost(&x, &sigma, &mut g, &mut h);
            let mut gp = DVector::zeros(2);
            let mut gm = DVector::zeros(2);
            let mut tmp = DMatrix::zeros(2, 2);
            let mut p = x.clone();
            p[0] += 1e-6;
            m.uncertainty_cost(&p, &sigma, &mut gp, &mut tmp);
            p[0] -= 2e-6;
            m.uncertainty_cost(&p, &sigma, &mut gm, &mut tmp);
            let fd = (gp[0] - gm[0]) / 2e-6;
            assert!((fd - h[(0, 0)]).abs() < 1e-5 * (1.0 + fd.abs()));
            assert!(h[(0, 0)] >= 0.0);
        }
    }

    #[test]
    fn default_uncertainty_cost_matches_closed_form() {
        let plain = Plain(LightDarkSensor::paper());
        let exact = LightDarkSensor::paper();
        let sigma = DMatrix::from_row_slice(2, 2, &[0.3, 0.05, 0.05, 0.2]);
        let x = DVector::from_vec(vec![1.3, -0.2]);
        let (mut g1, mut g2) = (DVector::zeros(2), DVector::zeros(2));
        let (mut h1, mut h2) = (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2));
        let v1 = plain.uncertainty_cost(&x, &sigma, &mut g1, &mut h1);
        let v2 = exact.uncertainty_cost(&x, &sigma, &mut g2, &mut h2);
        assert!((v1 - v2).abs() < 1e-14);
        assert!((g1 - g2).amax() < 1e-14);
        assert!((h1 - h2).amax() < 1e-6);
    }

    #[test]
    fn tangent_extension_is_convex_and_c1() {
        let m = LightDarkSensor::paper().with_dark_extension(DarkExtension::Tangent);
        assert!(m.is_convex());
        let sigma = DMatrix::identity(2, 2);
        for &x1 in &[-2.0, -0.3, 0.4] {
            fd_check(&m, &DVector::from_vec(vec![x1, 0.0]), &sigma);
        }
        // Continuous value and slope at the boundary.
        let (mut g1, mut g2) = (DVector::zeros(2), DVector::zeros(2));
        let mut h = DMatrix::zeros(2, 2);
        let a = m.uncertainty_cost(&DVector::from_vec(vec![-1e-9, 0.0]), &sigma, &mut g1, &mut h);
        let b = m.uncertainty_cost(&DVector::from_vec(vec![1e-9, 0.0]), &sigma, &mut g2, &mut h);
        assert!((a - b).abs() < 1e-8 && (g1[0] - g2[0]).abs() < 1e-7);
        // The noise stays clamped.
        assert_eq!(m.noise_variance(&DVector::from_vec(vec![-3.0, 0.0])), 1.0);
        let mut w = DMatrix::zeros(2, 2);
        m.information_weight(&DVector::from_vec(vec![-1.0, 0.0]), &mut w);
        assert!((w[(0, 0)] - 3.0).abs() < 1e-15);
    }

    #[test]
    fn closed_form_likelihood_matches_the_default() {
        let m = LightDarkSensor::paper();
        let p = Plain(LightDarkSensor::paper());
        for &x1 in &[-1.0, 0.5, 3.0] {
            let x = DVector::from_vec(vec![x1, 0.2]);
            let z = [x1 + 0.3, -0.1];
            assert!((m.log_likelihood(&x, &z) - p.log_likelihood(&x, &z)).abs() < 1e-12);
            let (mut z1, mut z2) = (DVector::zeros(2), DVector::zeros(2));
            m.sample_observation(&x, &[0.7, -1.2], &mut z1);
            p.sample_observation(&x, &[0.7, -1.2], &mut z2);
            assert!((z1 - z2).amax() < 1e-12);
        }
    }

    #[test]
    fn the_batched_likelihoods_are_the_per_particle_ones_bit_for_bit() {
        use rand::{rngs::SmallRng, Rng, SeedableRng};
        let mut rng = SmallRng::seed_from_u64(9);
        for (dim, axis, gain, offset) in [(2, 0, 2.0, 0.0), (2, 1, 0.7, -0.3), (1, 0, 3.0, 0.5), (3, 2, 1.5, 0.1), (5, 3, 2.0, 0.0)] {
            let m = LightDarkSensor::new(dim, axis, gain, offset).unwrap();
            let n = 1000;
            let mut xs: Vec<f64> = (0..n * dim).map(|_| rng.random_range(-3.0..3.0)).collect();
            // Exactly on the boundary, and a NaN.
            xs[axis] = offset;
            xs[dim] = f64::NAN;
            let z: Vec<f64> = (0..dim).map(|_| rng.random_range(-2.0..2.0)).collect();
            let mut batched = vec![0.0; n];
            m.log_likelihoods(&xs, &z, &mut batched);
            // The trait's default (the per-particle method) through a plain wrapper for 2-D, directly otherwise.
            for (k, p) in xs.chunks_exact(dim).enumerate() {
                let one = m.log_likelihood(&DVector::from_column_slice(p), &z);
                assert_eq!(one.to_bits(), batched[k].to_bits(), "dim {dim} particle {k}: {one} vs {}", batched[k]);
            }
            if dim == 2 {
                let mut default = vec![0.0; n];
                Plain(m.clone()).log_likelihoods(&xs, &z, &mut default);
                assert!(default.iter().zip(&batched).all(|(a, b)| (a - b).abs() <= 1e-12 * a.abs().max(1.0) || (a.is_nan() && b.is_nan())));
            }
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(LightDarkSensor::new(2, 2, 2.0, 0.0).is_err());
        assert!(LightDarkSensor::new(2, 0, 0.0, 0.0).is_err());
        assert!(LightDarkSensor::new(2, 0, f64::NAN, 0.0).is_err());
        assert!(LightDarkSensor::new(0, 0, 1.0, 0.0).is_err());
    }
}
