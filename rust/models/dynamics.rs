//! Motion models: x_{t+1} = f(x_t, u_t, w_t).
//!
//! The planner needs the noiseless step f(x, u, 0) and its Jacobians
//! A = df/dx, B = df/du (the paper's linearised process model); the particle
//! filter needs the noise input G = df/dw and the process noise covariance Q.

use nalgebra::{DMatrix, DVector};

use crate::error::{check_finite, BeliefPlanError, Result};
use crate::filter::kernels::wide;

/// A discrete-time motion model with additive-through-G process noise.
///
/// Implementors write into caller-provided buffers so that the planner's
/// inner loop allocates nothing. A nonlinear model (for example a unicycle)
/// implements the same four methods; [`Dynamics::is_linear`] lets the solver
/// skip re-linearisation when the Jacobians do not depend on the point.
pub trait Dynamics: Send + Sync + std::fmt::Debug {
    /// n_x.
    fn state_dim(&self) -> usize;
    /// n_u.
    fn control_dim(&self) -> usize;
    /// Dimension of the process noise w.
    fn noise_dim(&self) -> usize;

    /// Noiseless step: `out = f(x, u, 0)`.
    fn step(&self, x: &DVector<f64>, u: &DVector<f64>, out: &mut DVector<f64>);

    /// Jacobians at (x, u, 0): `a = df/dx` (n_x x n_x), `b = df/du` (n_x x n_u).
    fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>);

    /// Noise input `g = df/dw` at (x, u, 0) (n_x x noise_dim).
    fn noise_input(&self, x: &DVector<f64>, u: &DVector<f64>, g: &mut DMatrix<f64>);

    /// Covariance of w (noise_dim x noise_dim).
    fn process_noise_covariance(&self) -> &DMatrix<f64>;

    /// Step with a given noise sample: `out = f(x, u, w)`. The default is
    /// `f(x, u, 0) + G w`, exact for models whose noise enters linearly.
    fn step_with_noise(&self, x: &DVector<f64>, u: &DVector<f64>, w: &DVector<f64>, out: &mut DVector<f64>) {
        self.step(x, u, out);
        let mut g = DMatrix::zeros(self.state_dim(), self.noise_dim());
        self.noise_input(x, u, &mut g);
        out.gemv(1.0, &g, w, 1.0);
    }

    /// Steps a block of particles in place (row-major, n_x per particle)
    /// with noise samples `w` (row-major, noise_dim per particle): the particle
    /// filter's prediction. The default calls [`Dynamics::step_with_noise`] per
    /// particle; models override it with a tighter loop.
    fn step_particles(&self, particles: &mut [f64], u: &DVector<f64>, w: &[f64]) {
        let (d, nw) = (self.state_dim(), self.noise_dim());
        let mut x = DVector::zeros(d);
        let mut out = DVector::zeros(d);
        let mut wi = DVector::zeros(nw);
        for (p, ws) in particles.chunks_exact_mut(d).zip(w.chunks_exact(nw)) {
            x.copy_from_slice(p);
            wi.copy_from_slice(ws);
            self.step_with_noise(&x, u, &wi, &mut out);
            p.copy_from_slice(out.as_slice());
        }
    }

    /// True when [`Dynamics::step_particles`] should get every particle of a
    /// prediction in one call (no chunks, no threads): a model whose step
    /// calls out to another runtime (a Python callable), where each call
    /// costs far more than its arithmetic. Default: false.
    fn steps_in_one_batch(&self) -> bool {
        false
    }

    /// True when A and B do not depend on (x, u).
    fn is_linear(&self) -> bool {
        false
    }

    /// The curvature of `mu^T f` at (x, u): `hxx = sum_i mu_i d^2 f_i / dx^2`
    /// (n_x x n_x) and `hxu = sum_i mu_i d^2 f_i / dx du` (n_x x n_u), the
    /// dynamics' part of the SQP's Lagrangian Hessian (mu: the costate of
    /// x_{t+1}). The default differences the Jacobians centrally; a linear
    /// model has none (it is not called then).
    fn curvature(&self, x: &DVector<f64>, u: &DVector<f64>, mu: &DVector<f64>, hxx: &mut DMatrix<f64>, hxu: &mut DMatrix<f64>) {
        let (nx, nu) = (self.state_dim(), self.control_dim());
        let (mut a, mut b) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
        let (mut gp, mut gm) = (DVector::zeros(nx), DVector::zeros(nx));
        let mut at = |xp: &DVector<f64>, up: &DVector<f64>, out: &mut DVector<f64>| {
            self.jacobians(xp, up, &mut a, &mut b);
            out.gemv_tr(1.0, &a, mu, 0.0);
        };
        let (mut xp, mut up) = (x.clone(), u.clone());
        for j in 0..nx {
            let h = 1e-6 * x[j].abs().max(1.0);
            xp[j] = x[j] + h;
            at(&xp, u, &mut gp);
            xp[j] = x[j] - h;
            at(&xp, u, &mut gm);
            xp[j] = x[j];
            hxx.set_column(j, &((&gp - &gm) / (2.0 * h)));
        }
        let sym = 0.5 * (&*hxx + hxx.transpose());
        hxx.copy_from(&sym);
        for j in 0..nu {
            let h = 1e-6 * u[j].abs().max(1.0);
            up[j] = u[j] + h;
            at(x, &up, &mut gp);
            up[j] = u[j] - h;
            at(x, &up, &mut gm);
            up[j] = u[j];
            hxu.set_column(j, &((&gp - &gm) / (2.0 * h)));
        }
    }

    /// The state components that are angles (a heading): the particle filter
    /// wraps them to (-pi, pi] after each prediction, and the belief's MAP,
    /// scatter and goal tests take differences on the circle. Default: none.
    fn angles(&self) -> &[usize] {
        &[]
    }

    /// An upper bound on |x_K - x_0|_2 over all control sequences with
    /// |u_t|_2 <= u_max, when the model can give one cheaply (used to reject
    /// an unreachable goal before solving). `None` when no such bound is known.
    fn reach_bound(&self, _horizon: usize, _u_max: f64) -> Option<f64> {
        None
    }

    /// The same bound over control sequences inside the box [lower, upper]
    /// (per component). Default: [`Self::reach_bound`] at the norm of the
    /// box's farthest corner from 0 (every control in the box is no longer),
    /// `None` for an unbounded side.
    fn reach_bound_box(&self, horizon: usize, lower: &[f64], upper: &[f64]) -> Option<f64> {
        let corner = lower.iter().zip(upper).map(|(l, h)| l.abs().max(h.abs()).powi(2)).sum::<f64>().sqrt();
        if corner.is_finite() {
            self.reach_bound(horizon, corner)
        } else {
            None
        }
    }
}

/// x' = A x + offset + G w for each particle (A, G row-major; D, NW the
/// dimensions at compile time, 0 for `d`, `nw` at run time): the terms summed
/// in the same order whatever the dimensions, so the unrolled kernels give the
/// general loop's values bit for bit.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn linear_steps<const D: usize, const NW: usize>(
    d: usize,
    nw: usize,
    a: &[f64],
    g: &[f64],
    offset: &[f64],
    particles: &mut [f64],
    w: &[f64],
) {
    let d = if D == 0 { d } else { D };
    let nw = if NW == 0 { nw } else { NW };
    let (a, g, offset) = (&a[..d * d], &g[..d * nw], &offset[..d]);
    let mut x = [0.0; 8];
    let mut xv = Vec::new();
    let x: &mut [f64] = if d <= 8 {
        &mut x[..d]
    } else {
        xv.resize(d, 0.0);
        &mut xv
    };
    for (p, ws) in particles.chunks_exact_mut(d).zip(w.chunks_exact(nw)) {
        let (p, ws) = (&mut p[..d], &ws[..nw]);
        x.copy_from_slice(p);
        for i in 0..d {
            let mut v = offset[i];
            for j in 0..d {
                v += a[i * d + j] * x[j];
            }
            for j in 0..nw {
                v += g[i * nw + j] * ws[j];
            }
            p[i] = v;
        }
    }
}

/// Linear time-invariant dynamics x_{t+1} = A x_t + B u_t + c + G w_t.
#[derive(Debug, Clone)]
pub struct LinearDynamics {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DVector<f64>,
    g: DMatrix<f64>,
    q: DMatrix<f64>,
    a_is_identity: bool,
    b_norm: f64,
}

impl LinearDynamics {
    /// Builds the model, checking shapes, finiteness and that Q is symmetric
    /// positive semi-definite.
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, g: DMatrix<f64>, q: DMatrix<f64>) -> Result<Self> {
        let n = a.nrows();
        if n == 0 || a.ncols() != n {
            return Err(BeliefPlanError::shape("A", "a square n_x x n_x matrix with n_x >= 1", format!("{}x{}", a.nrows(), a.ncols())));
        }
        if b.nrows() != n || b.ncols() == 0 {
            return Err(BeliefPlanError::shape("B", format!("{n} x n_u with n_u >= 1"), format!("{}x{}", b.nrows(), b.ncols())));
        }
        if g.nrows() != n || g.ncols() == 0 {
            return Err(BeliefPlanError::shape("G", format!("{n} x n_w with n_w >= 1"), format!("{}x{}", g.nrows(), g.ncols())));
        }
        if q.nrows() != g.ncols() || q.ncols() != g.ncols() {
            return Err(BeliefPlanError::shape(
                "process noise covariance Q",
                format!("{0}x{0}", g.ncols()),
                format!("{}x{}", q.nrows(), q.ncols()),
            ));
        }
        check_finite("A", a.as_slice())?;
        check_finite("B", b.as_slice())?;
        check_finite("G", g.as_slice())?;
        check_finite("process noise covariance Q", q.as_slice())?;
        check_psd("process noise covariance Q", &q)?;
        let a_is_identity = a == DMatrix::identity(n, n);
        let b_norm = b.clone().svd(false, false).singular_values.max();
        Ok(Self { c: DVector::zeros(n), a, b, g, q, a_is_identity, b_norm })
    }

    /// Adds a constant drift c (x_{t+1} = A x + B u + c).
    pub fn with_drift(mut self, c: DVector<f64>) -> Result<Self> {
        crate::error::check_len("drift c", self.a.nrows(), c.len())?;
        check_finite("drift c", c.as_slice())?;
        self.c = c;
        Ok(self)
    }

    /// Light-dark's motion model: A = B = G = I (2-D), Q = variance * I.
    pub fn light_dark(process_noise_variance: f64) -> Result<Self> {
        if !(process_noise_variance >= 0.0 && process_noise_variance.is_finite()) {
            return Err(BeliefPlanError::param("process_noise_variance", process_noise_variance, "must be finite and >= 0"));
        }
        let i = DMatrix::identity(2, 2);
        Self::new(i.clone(), i.clone(), i.clone(), i * process_noise_variance)
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }
    pub fn g(&self) -> &DMatrix<f64> {
        &self.g
    }
}

impl Dynamics for LinearDynamics {
    fn state_dim(&self) -> usize {
        self.a.nrows()
    }
    fn control_dim(&self) -> usize {
        self.b.ncols()
    }
    fn noise_dim(&self) -> usize {
        self.g.ncols()
    }
    fn step(&self, x: &DVector<f64>, u: &DVector<f64>, out: &mut DVector<f64>) {
        out.copy_from(&self.c);
        out.gemv(1.0, &self.a, x, 1.0);
        out.gemv(1.0, &self.b, u, 1.0);
    }
    fn jacobians(&self, _x: &DVector<f64>, _u: &DVector<f64>, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        a.copy_from(&self.a);
        b.copy_from(&self.b);
    }
    fn noise_input(&self, _x: &DVector<f64>, _u: &DVector<f64>, g: &mut DMatrix<f64>) {
        g.copy_from(&self.g);
    }
    fn process_noise_covariance(&self) -> &DMatrix<f64> {
        &self.q
    }
    fn step_with_noise(&self, x: &DVector<f64>, u: &DVector<f64>, w: &DVector<f64>, out: &mut DVector<f64>) {
        self.step(x, u, out);
        out.gemv(1.0, &self.g, w, 1.0);
    }
    /// x' = A x + (B u + c) + G w with plain loops (A and G row-major copies).
    fn step_particles(&self, particles: &mut [f64], u: &DVector<f64>, w: &[f64]) {
        let (d, nw) = (self.state_dim(), self.noise_dim());
        let mut offset = self.c.clone();
        offset.gemv(1.0, &self.b, u, 1.0);
        let a: Vec<f64> = (0..d).flat_map(|i| (0..d).map(move |j| (i, j))).map(|(i, j)| self.a[(i, j)]).collect();
        let g: Vec<f64> = (0..d).flat_map(|i| (0..nw).map(move |j| (i, j))).map(|(i, j)| self.g[(i, j)]).collect();
        wide(
            #[inline(always)]
            || match (d, nw) {
                (1, 1) => linear_steps::<1, 1>(d, nw, &a, &g, offset.as_slice(), particles, w),
                (2, 2) => linear_steps::<2, 2>(d, nw, &a, &g, offset.as_slice(), particles, w),
                (3, 3) => linear_steps::<3, 3>(d, nw, &a, &g, offset.as_slice(), particles, w),
                (4, 4) => linear_steps::<4, 4>(d, nw, &a, &g, offset.as_slice(), particles, w),
                _ => linear_steps::<0, 0>(d, nw, &a, &g, offset.as_slice(), particles, w),
            },
        )
    }
    fn is_linear(&self) -> bool {
        true
    }
    /// With A = I and no drift, x_K - x_0 = B sum u_t, so |x_K - x_0| <= |B|_2 K u_max.
    fn reach_bound(&self, horizon: usize, u_max: f64) -> Option<f64> {
        if self.a_is_identity && self.c.iter().all(|&v| v == 0.0) {
            Some(self.b_norm * horizon as f64 * u_max)
        } else {
            None
        }
    }
}

/// Checks a symmetric positive semi-definite matrix (tolerance relative to its size).
pub(crate) fn check_psd(what: &str, m: &DMatrix<f64>) -> Result<()> {
    let n = m.nrows();
    let scale = m.amax().max(1e-300);
    for i in 0..n {
        for j in 0..i {
            if (m[(i, j)] - m[(j, i)]).abs() > 1e-10 * scale {
                return Err(BeliefPlanError::param(what, format!("entry ({i},{j})"), "matrix must be symmetric"));
            }
        }
    }
    let min_eig = m.clone().symmetric_eigenvalues().min();
    if min_eig < -1e-12 * scale {
        return Err(BeliefPlanError::param(what, format!("smallest eigenvalue {min_eig:e}"), "matrix must be positive semi-definite"));
    }
    Ok(())
}

/// Checks a symmetric positive definite matrix.
pub(crate) fn check_pd(what: &str, m: &DMatrix<f64>) -> Result<()> {
    check_psd(what, m)?;
    let min_eig = m.clone().symmetric_eigenvalues().min();
    if min_eig <= 0.0 {
        return Err(BeliefPlanError::param(what, format!("smallest eigenvalue {min_eig:e}"), "matrix must be positive definite"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_step_and_jacobians() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 0.1]);
        let g = DMatrix::identity(2, 2);
        let q = DMatrix::identity(2, 2) * 0.01;
        let m = LinearDynamics::new(a.clone(), b.clone(), g, q).unwrap();
        let x = DVector::from_vec(vec![1.0, 2.0]);
        let u = DVector::from_vec(vec![3.0]);
        let mut out = DVector::zeros(2);
        m.step(&x, &u, &mut out);
        assert!((out[0] - 1.2).abs() < 1e-15 && (out[1] - 2.3).abs() < 1e-15);
        assert_eq!(m.reach_bound(10, 1.0), None, "A != I has no cheap reach bound");
        let w = DVector::from_vec(vec![0.5, -0.5]);
        m.step_with_noise(&x, &u, &w, &mut out);
        assert!((out[0] - 1.7).abs() < 1e-15 && (out[1] - 1.8).abs() < 1e-15);
    }

    #[test]
    fn batched_step_matches_the_per_particle_step() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, -0.2, 0.9]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 0.1]);
        let g = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.5, 0.0, 1.0, -0.5]);
        let m = LinearDynamics::new(a, b, g, DMatrix::identity(3, 3)).unwrap().with_drift(DVector::from_vec(vec![0.3, -0.1])).unwrap();
        let mut ps = vec![1.0, 2.0, -1.0, 0.5, 0.0, 3.0];
        let w = vec![0.1, 0.2, 0.3, -0.1, 0.0, 0.4, 1.0, 1.0, 1.0];
        let u = DVector::from_vec(vec![2.0]);
        let mut expected = Vec::new();
        for i in 0..3 {
            let mut out = DVector::zeros(2);
            m.step_with_noise(
                &DVector::from_column_slice(&ps[2 * i..2 * i + 2]),
                &u,
                &DVector::from_column_slice(&w[3 * i..3 * i + 3]),
                &mut out,
            );
            expected.extend(out.iter().copied());
        }
        m.step_particles(&mut ps, &u, &w);
        for (a, b) in ps.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-14);
        }
    }

    #[test]
    fn the_unrolled_linear_kernels_are_the_general_loop_bit_for_bit() {
        use rand::{rngs::SmallRng, Rng, SeedableRng};
        let mut rng = SmallRng::seed_from_u64(4);
        for (d, nw) in [(1, 1), (2, 2), (3, 3), (4, 4), (2, 3), (9, 9)] {
            let mut r = |k: usize| (0..k).map(|_| rng.random_range(-1.5..1.5)).collect::<Vec<f64>>();
            let (a, g, offset) = (r(d * d), r(d * nw), r(d));
            let n = 257;
            let mut ps = r(n * d);
            ps[0] = f64::INFINITY;
            let w = r(n * nw);
            let mut general = ps.clone();
            linear_steps::<0, 0>(d, nw, &a, &g, &offset, &mut general, &w);
            let mut model = ps.clone();
            let m = LinearDynamics::new(
                DMatrix::from_row_slice(d, d, &a),
                DMatrix::identity(d, 1),
                DMatrix::from_row_slice(d, nw, &g),
                DMatrix::identity(nw, nw),
            )
            .unwrap()
            .with_drift(DVector::from_column_slice(&offset))
            .unwrap();
            // u = 0: the offset is c + B 0 = c.
            m.step_particles(&mut model, &DVector::zeros(1), &w);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&model), bits(&general), "d {d} nw {nw}");
            // And the per-particle step, to round-off.
            for (i, p) in ps.chunks_exact(d).enumerate().skip(1) {
                let mut out = DVector::zeros(d);
                m.step_with_noise(
                    &DVector::from_column_slice(p),
                    &DVector::zeros(1),
                    &DVector::from_column_slice(&w[i * nw..(i + 1) * nw]),
                    &mut out,
                );
                assert!(out.iter().zip(&model[i * d..(i + 1) * d]).all(|(a, b)| (a - b).abs() < 1e-12), "d {d} particle {i}");
            }
        }
    }

    #[test]
    fn light_dark_reach_bound() {
        let m = LinearDynamics::light_dark(1e-4).unwrap();
        let r = m.reach_bound(20, 3.16).unwrap();
        assert!((r - 63.2).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_shapes_and_values() {
        let i = DMatrix::<f64>::identity(2, 2);
        assert!(matches!(LinearDynamics::new(DMatrix::zeros(2, 3), i.clone(), i.clone(), i.clone()), Err(BeliefPlanError::Shape { .. })));
        let mut bad = i.clone();
        bad[(0, 1)] = f64::NAN;
        assert!(matches!(LinearDynamics::new(bad, i.clone(), i.clone(), i.clone()), Err(BeliefPlanError::NonFinite { .. })));
        assert!(LinearDynamics::new(i.clone(), i.clone(), i.clone(), -i.clone()).is_err());
        assert!(LinearDynamics::light_dark(-1.0).is_err());
    }
}
