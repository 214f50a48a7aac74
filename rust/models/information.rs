//! Observation models and the information weight of the belief cost.
//!
//! z = h(x) + v, v ~ N(0, R_obs(x)). The planner does not simulate
//! observations; it weights the predicted spread of the belief by
//! W(x) = H(x)^T R(x) H(x), where H = dh/dx and R(x) is a *designed* weight
//! that grows where the sensor is poor (the paper's Section IV-B). The cost of
//! a spread Sigma at the MAP state x is `phi(x; Sigma) = trace(W(x) Sigma)`.

use nalgebra::{DMatrix, DVector};

/// An observation model together with the designed cost weight R(x).
///
/// Required: h, H, the observation noise covariance (for the particle
/// filter), the designed weight R, and dW/dx. Range and bearing landmarks,
/// and sensors on a (x, y, theta) state, fit these methods unchanged.
/// [`InformationModel::uncertainty_cost`] has a default (value and gradient
/// from W and dW/dx, Hessian by differencing the gradient, projected onto the
/// PSD cone); models with a closed form override it.
pub trait InformationModel: Send + Sync + std::fmt::Debug {
    /// n_x.
    fn state_dim(&self) -> usize;
    /// n_z.
    fn observation_dim(&self) -> usize;

    /// `z = h(x)` (noiseless).
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>);

    /// `h = dh/dx` at x (n_z x n_x).
    fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>);

    /// Covariance of the observation noise at x (n_z x n_z), used by the filter.
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>);

    /// The designed weight R(x) (n_z x n_z, positive semi-definite).
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>);

    /// `W(x) = H^T R H` (n_x x n_x).
    fn information_weight(&self, x: &DVector<f64>, w: &mut DMatrix<f64>) {
        let (nz, nx) = (self.observation_dim(), self.state_dim());
        let mut h = DMatrix::zeros(nz, nx);
        let mut r = DMatrix::zeros(nz, nz);
        self.observation_jacobian(x, &mut h);
        self.cost_weight(x, &mut r);
        w.copy_from(&(h.transpose() * r * h));
    }

    /// `dw[m] = dW/dx_m` for m in 0..n_x.
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]);

    /// log p(z | x) up to a constant: the Gaussian log-density of z - h(x)
    /// under `noise_covariance(x)`, `-1/2 r^T R^-1 r - 1/2 log det R`.
    /// -inf when R(x) is singular. Models with a closed form override it (the
    /// particle filter calls it once per particle and step).
    fn log_likelihood(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        let nz = self.observation_dim();
        let mut zp = DVector::zeros(nz);
        let mut r = DMatrix::zeros(nz, nz);
        self.observe(x, &mut zp);
        self.noise_covariance(x, &mut r);
        let mut res: Vec<f64> = (0..nz).map(|i| z[i] - zp[i]).collect();
        gaussian_log_density(&mut res, r.as_mut_slice(), nz)
    }

    /// log p(z | x) at every particle of a block: `particles` row-major (n_x
    /// per particle), `out` one value per particle (the caller gives
    /// `out.len() * n_x == particles.len()`). The particle filter's weighting
    /// calls this once per chunk of particles. The default calls
    /// [`InformationModel::log_likelihood`] per particle (statically, inside
    /// the model's own implementation); models with a closed form override it
    /// with a loop over the slice that gives the same values bit for bit.
    fn log_likelihoods(&self, particles: &[f64], z: &[f64], out: &mut [f64]) {
        let d = self.state_dim();
        let mut x = DVector::zeros(d);
        for (p, o) in particles.chunks_exact(d).zip(out.iter_mut()) {
            x.copy_from_slice(p);
            *o = self.log_likelihood(&x, z);
        }
    }

    /// An observation z = h(x) + L xi with L L^T = noise_covariance(x), for
    /// given standard normal draws `xi` (n_z): the simulator's sensor.
    fn sample_observation(&self, x: &DVector<f64>, xi: &[f64], z: &mut DVector<f64>) {
        let nz = self.observation_dim();
        let mut r = DMatrix::zeros(nz, nz);
        self.observe(x, z);
        self.noise_covariance(x, &mut r);
        let eig = r.symmetric_eigen();
        let l = &eig.eigenvectors * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()));
        *z += l * DVector::from_column_slice(xi);
    }

    /// True when the particle filter should evaluate the likelihoods on one
    /// thread: a model that calls out to another runtime (a Python callable),
    /// whose threads would only contend for its lock. Default: false.
    fn single_threaded(&self) -> bool {
        false
    }

    /// True when `trace(W(x) Sigma)` is convex in x for every PSD Sigma (then
    /// the Hessian returned is exact and PSD).
    fn is_convex(&self) -> bool {
        false
    }

    /// `phi(x; Sigma) = trace(W(x) Sigma)`, with its gradient and a positive
    /// semi-definite Hessian (exact where phi is convex, the PSD projection of
    /// the exact Hessian otherwise). Writes `grad` (n_x) and `hess` (n_x x n_x).
    fn uncertainty_cost(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        let n = self.state_dim();
        let mut w = DMatrix::zeros(n, n);
        self.information_weight(x, &mut w);
        let value = w.dot(sigma);
        let mut dw = vec![DMatrix::zeros(n, n); n];
        let grad_at = |p: &DVector<f64>, dw: &mut [DMatrix<f64>], g: &mut DVector<f64>| {
            self.information_weight_gradient(p, dw);
            for m in 0..n {
                g[m] = dw[m].dot(sigma);
            }
        };
        grad_at(x, &mut dw, grad);
        // Central differences of the analytic gradient.
        let mut gp = DVector::zeros(n);
        let mut gm = DVector::zeros(n);
        let mut p = x.clone();
        for k in 0..n {
            let step = 1e-5 * x[k].abs().max(1.0);
            p[k] = x[k] + step;
            grad_at(&p, &mut dw, &mut gp);
            p[k] = x[k] - step;
            grad_at(&p, &mut dw, &mut gm);
            p[k] = x[k];
            for m in 0..n {
                hess[(m, k)] = (gp[m] - gm[m]) / (2.0 * step);
            }
        }
        project_psd(hess);
        value
    }

    /// phi(x; Sigma) alone: the value [`Self::uncertainty_cost`] returns, bit
    /// for bit (the line search's trials need no derivatives). The default
    /// calls `uncertainty_cost` (`grad` and `hess` are scratch); a model whose
    /// derivatives cost many evaluations (a sensor written in Python)
    /// overrides it.
    fn uncertainty_value(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        self.uncertainty_cost(x, sigma, grad, hess)
    }
}

/// Gaussian log-density (without the 2 pi constant) of residual `r` under
/// covariance `cov` (n x n, column-major, overwritten by its Cholesky factor;
/// `r` is overwritten too). Allocation-free; -inf when `cov` is not positive definite.
pub fn gaussian_log_density(r: &mut [f64], cov: &mut [f64], n: usize) -> f64 {
    // In-place lower Cholesky, column-major: cov[i + j n] for row i, column j.
    let mut log_det = 0.0;
    for j in 0..n {
        let mut d = cov[j + j * n];
        for k in 0..j {
            d -= cov[j + k * n] * cov[j + k * n];
        }
        if !(d > 0.0) {
            return f64::NEG_INFINITY;
        }
        let d = d.sqrt();
        cov[j + j * n] = d;
        log_det += 2.0 * d.ln();
        for i in j + 1..n {
            let mut v = cov[i + j * n];
            for k in 0..j {
                v -= cov[i + k * n] * cov[j + k * n];
            }
            cov[i + j * n] = v / d;
        }
    }
    // Forward substitution L y = r; r^T R^-1 r = |y|^2.
    let mut quad = 0.0;
    for i in 0..n {
        let mut v = r[i];
        for k in 0..i {
            v -= cov[i + k * n] * r[k];
        }
        v /= cov[i + i * n];
        r[i] = v;
        quad += v * v;
    }
    -0.5 * (quad + log_det)
}

/// Symmetrises `m` and clips its negative eigenvalues to zero.
pub fn project_psd(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for i in 0..n {
        for j in 0..i {
            let s = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = s;
            m[(j, i)] = s;
        }
    }
    if n == 1 {
        m[(0, 0)] = m[(0, 0)].max(0.0);
        return;
    }
    // Cheap exit: diagonally dominant with non-negative diagonal is PSD.
    let dominant = (0..n).all(|i| {
        let off: f64 = (0..n).filter(|&j| j != i).map(|j| m[(i, j)].abs()).sum();
        m[(i, i)] >= off
    });
    if dominant {
        return;
    }
    let eig = m.clone().symmetric_eigen();
    if eig.eigenvalues.iter().all(|&l| l >= 0.0) {
        return;
    }
    let clipped = eig.eigenvalues.map(|l| l.max(0.0));
    let v = &eig.eigenvectors;
    m.copy_from(&(v * DMatrix::from_diagonal(&clipped) * v.transpose()));
}

/// The information field of the plots: -log10 trace W(x) (floored at 1e-300
/// inside the log) at each row of `points` (M rows of n_x, row-major). Larger
/// values mean more information (W is the cost's weight on the spread).
pub fn information_field(model: &dyn InformationModel, points: &[f64], dim: usize) -> crate::error::Result<Vec<f64>> {
    let n = model.state_dim();
    if dim != n || !points.len().is_multiple_of(n) {
        return Err(crate::error::BeliefPlanError::shape(
            "information field points",
            format!("(M, {n})"),
            format!("{} values in rows of {dim}", points.len()),
        ));
    }
    let mut x = DVector::zeros(n);
    let mut w = DMatrix::zeros(n, n);
    Ok(points
        .chunks_exact(n)
        .map(|p| {
            x.copy_from_slice(p);
            model.information_weight(&x, &mut w);
            -w.trace().max(1e-300).log10()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_log_density_matches_closed_form() {
        let cov = DMatrix::<f64>::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let r = DVector::<f64>::from_vec(vec![0.3, -0.7]);
        let expected: f64 = -0.5 * (r.dot(&(cov.clone().try_inverse().unwrap() * &r)) + cov.determinant().ln());
        let mut rr = r.as_slice().to_vec();
        let mut cc = cov.as_slice().to_vec();
        assert!((gaussian_log_density(&mut rr, &mut cc, 2) - expected).abs() < 1e-14);
        let mut sing = vec![1.0, 1.0, 1.0, 1.0];
        assert_eq!(gaussian_log_density(&mut [0.1, 0.2], &mut sing, 2), f64::NEG_INFINITY);
    }

    #[test]
    fn psd_projection_clips_negative_eigenvalues() {
        let mut m = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]); // eigenvalues 3, -1
        project_psd(&mut m);
        let e = m.clone().symmetric_eigenvalues();
        assert!(e.min() > -1e-12);
        assert!((e.max() - 3.0).abs() < 1e-12);
    }
}
