//! Landmark sensors: range and bearing to several landmarks (the paper's
//! Examples 1 and 2), each landmark with its own noise that grows with distance.
//!
//! The state's position is (x_px, x_py) (indices configurable); a bearing
//! sensor may also subtract a heading x_theta. The designed weights follow
//! Lemma 1 where it holds (shared/paper/NOTES.md, decision 3):
//! - range, R_k = w r_k^2: l = w^(1/2) (p - L)^T d is affine, so trace(W Sigma)
//!   is a convex quadratic of the position;
//! - bearing on the position, R_k = w r_k^4: l = w^(1/2) (-dy, dx) d affine,
//!   convex too (the printed R = r^2 is not: see the Lemma 1 test);
//! - bearing with a heading: no power of r makes it convex; the trait's default
//!   Hessian (PSD projection) keeps the QP convex.

use nalgebra::{DMatrix, DVector};

use super::angle::wrap_angle;
use super::information::{project_psd, InformationModel};
use crate::error::{check_finite, BeliefPlanError, Result};
use crate::filter::kernels::{atan2, ln_positive, wrap_residual};

/// One landmark: position and the noise of its measurement,
/// variance = sigma0^2 + sigma1^2 r^2 at distance r.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    pub position: [f64; 2],
    pub sigma0: f64,
    pub sigma1: f64,
}

impl Landmark {
    pub fn new(position: [f64; 2], sigma0: f64, sigma1: f64) -> Result<Self> {
        check_finite("landmark position", &position)?;
        if !(sigma0 > 0.0 && sigma0.is_finite()) {
            return Err(BeliefPlanError::param("landmark sigma0", sigma0, "must be finite and > 0"));
        }
        if !(sigma1 >= 0.0 && sigma1.is_finite()) {
            return Err(BeliefPlanError::param("landmark sigma1", sigma1, "must be finite and >= 0"));
        }
        Ok(Self { position, sigma0, sigma1 })
    }
    fn variance(&self, r2: f64) -> f64 {
        self.sigma0 * self.sigma0 + self.sigma1 * self.sigma1 * r2
    }
}

/// Particles a block of [`BearingSensor::log_likelihoods_with_ranges`].
const LIKELIHOOD_BLOCK: usize = 128;

/// One landmark's range and bearing log-likelihood at position (px, py) and
/// heading `heading`, for measured range `zr` and bearing `zb`: both parts
/// share the variance v = sigma0^2 + sigma1^2 r^2, so
/// -(e_r^2 + e_b^2) / (2 v) - ln v (the constant -ln 2 pi left out). The
/// branch-free atan2, ln and wrap of [`crate::filter::kernels`] (within 3
/// ulp of the library's), so that a loop over particles vectorises.
#[inline(always)]
fn range_bearing_term(l: &Landmark, px: f64, py: f64, heading: f64, zr: f64, zb: f64) -> f64 {
    let (dx, dy) = (px - l.position[0], py - l.position[1]);
    let r2 = dx * dx + dy * dy;
    let v = l.variance(r2);
    let er = zr - r2.sqrt();
    let eb = wrap_residual(zb - (atan2(-dy, -dx) - heading));
    -0.5 * (er * er + eb * eb) / v - ln_positive(v)
}

fn check_layout(dim: usize, position: [usize; 2], heading: Option<usize>, landmarks: &[Landmark], weight: f64) -> Result<()> {
    if landmarks.is_empty() {
        return Err(BeliefPlanError::param("landmarks", 0, "need at least one landmark"));
    }
    if position[0] == position[1] || position.iter().any(|&i| i >= dim) {
        return Err(BeliefPlanError::param(
            "position indices",
            format!("{position:?}"),
            format!("need two distinct indices < state dimension {dim}"),
        ));
    }
    if let Some(h) = heading {
        if h >= dim || position.contains(&h) {
            return Err(BeliefPlanError::param("heading index", h, "must be < the state dimension and not a position index"));
        }
    }
    if !(weight > 0.0 && weight.is_finite()) {
        return Err(BeliefPlanError::param("landmark weight", weight, "must be finite and > 0"));
    }
    Ok(())
}

/// Writes a diagonal n_z x n_z matrix with entry k = `entry(landmark k, r_k^2)`,
/// r_k the distance of the position (indices `position`) to landmark k.
fn fill_diagonal(
    x: &DVector<f64>,
    position: [usize; 2],
    landmarks: &[Landmark],
    r: &mut DMatrix<f64>,
    entry: impl Fn(&Landmark, f64) -> f64,
) {
    r.fill(0.0);
    for (k, l) in landmarks.iter().enumerate() {
        let (dx, dy) = (x[position[0]] - l.position[0], x[position[1]] - l.position[1]);
        r[(k, k)] = entry(l, dx * dx + dy * dy);
    }
}

/// Ranges to landmarks: z_k = |p - L_k| + v_k.
#[derive(Debug, Clone)]
pub struct RangeSensor {
    dim: usize,
    position: [usize; 2],
    landmarks: Vec<Landmark>,
    weight: f64,
}

impl RangeSensor {
    /// `weight` w scales the designed R_k = w r_k^2.
    pub fn new(dim: usize, position: [usize; 2], landmarks: Vec<Landmark>, weight: f64) -> Result<Self> {
        check_layout(dim, position, None, &landmarks, weight)?;
        Ok(Self { dim, position, landmarks, weight })
    }
    fn offset(&self, x: &DVector<f64>, l: &Landmark) -> [f64; 2] {
        [x[self.position[0]] - l.position[0], x[self.position[1]] - l.position[1]]
    }
    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }
}

impl InformationModel for RangeSensor {
    fn state_dim(&self) -> usize {
        self.dim
    }
    fn observation_dim(&self) -> usize {
        self.landmarks.len()
    }
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
        for (k, l) in self.landmarks.iter().enumerate() {
            let d = self.offset(x, l);
            z[k] = (d[0] * d[0] + d[1] * d[1]).sqrt();
        }
    }
    fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>) {
        h.fill(0.0);
        for (k, l) in self.landmarks.iter().enumerate() {
            let d = self.offset(x, l);
            let r = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-12);
            h[(k, self.position[0])] = d[0] / r;
            h[(k, self.position[1])] = d[1] / r;
        }
    }
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        fill_diagonal(x, self.position, &self.landmarks, r, |l, r2| l.variance(r2));
    }
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        fill_diagonal(x, self.position, &self.landmarks, r, |_, r2| self.weight * r2);
    }
    /// W = w sum_k d_k d_k^T on the position block.
    fn information_weight(&self, x: &DVector<f64>, w: &mut DMatrix<f64>) {
        w.fill(0.0);
        let [a, b] = self.position;
        for l in &self.landmarks {
            let d = self.offset(x, l);
            w[(a, a)] += self.weight * d[0] * d[0];
            w[(a, b)] += self.weight * d[0] * d[1];
            w[(b, a)] += self.weight * d[0] * d[1];
            w[(b, b)] += self.weight * d[1] * d[1];
        }
    }
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
        dw.iter_mut().for_each(|m| m.fill(0.0));
        let p = self.position;
        for l in &self.landmarks {
            let d = self.offset(x, l);
            for (mi, &m) in p.iter().enumerate() {
                // d/dp_m (d d^T) = e_m d^T + d e_m^T (position block).
                for (ji, &j) in p.iter().enumerate() {
                    dw[m][(p[mi], j)] += self.weight * d[ji];
                    dw[m][(j, p[mi])] += self.weight * d[ji];
                }
            }
        }
    }
    fn is_convex(&self) -> bool {
        true
    }
    /// Closed form: w sum_k d_k^T S_pp d_k, gradient 2 w S_pp sum_k d_k, Hessian 2 w K S_pp.
    fn uncertainty_cost(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        let [a, b] = self.position;
        let s = [[sigma[(a, a)], sigma[(a, b)]], [sigma[(b, a)], sigma[(b, b)]]];
        grad.fill(0.0);
        hess.fill(0.0);
        let mut value = 0.0;
        for l in &self.landmarks {
            let d = self.offset(x, l);
            let sd = [s[0][0] * d[0] + s[0][1] * d[1], s[1][0] * d[0] + s[1][1] * d[1]];
            value += self.weight * (d[0] * sd[0] + d[1] * sd[1]);
            grad[a] += 2.0 * self.weight * sd[0];
            grad[b] += 2.0 * self.weight * sd[1];
        }
        let k = self.landmarks.len() as f64;
        for (i, &pi) in [a, b].iter().enumerate() {
            for (j, &pj) in [a, b].iter().enumerate() {
                hess[(pi, pj)] = k * self.weight * (s[i][j] + s[j][i]);
            }
        }
        value
    }
    fn log_likelihood(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        let mut total = 0.0;
        for (k, l) in self.landmarks.iter().enumerate() {
            let d = self.offset(x, l);
            let r2 = d[0] * d[0] + d[1] * d[1];
            let v = l.variance(r2);
            let e = z[k] - r2.sqrt();
            total += -0.5 * e * e / v - 0.5 * v.ln();
        }
        total
    }
}

/// Bearings to landmarks: z_k = atan2(l_y - y, l_x - x) (- theta with a
/// heading) + v_k, the direction from the robot to landmark k (0 straight
/// ahead of a robot with a heading).
#[derive(Debug, Clone)]
pub struct BearingSensor {
    dim: usize,
    position: [usize; 2],
    heading: Option<usize>,
    landmarks: Vec<Landmark>,
    weight: f64,
    power: i32,
}

impl BearingSensor {
    /// `weight` w and `power` (4: the convex R_k = w r_k^4; 2: the paper's
    /// printed R_k = w r_k^2, not convex) set the designed weight.
    pub fn new(
        dim: usize,
        position: [usize; 2],
        heading: Option<usize>,
        landmarks: Vec<Landmark>,
        weight: f64,
        power: i32,
    ) -> Result<Self> {
        check_layout(dim, position, heading, &landmarks, weight)?;
        if power != 2 && power != 4 {
            return Err(BeliefPlanError::param("bearing weight power", power, "must be 2 or 4"));
        }
        Ok(Self { dim, position, heading, landmarks, weight, power })
    }
    fn offset(&self, x: &DVector<f64>, l: &Landmark) -> [f64; 2] {
        [x[self.position[0]] - l.position[0], x[self.position[1]] - l.position[1]]
    }
    /// The log-likelihood of ranges and bearings to these landmarks together
    /// (z = [ranges, bearings]; the range sensor of the same landmarks and
    /// position): one offset and one log of the variance a landmark, where
    /// the two sensors apart take two of each.
    pub(crate) fn log_likelihood_with_ranges(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        let m = self.landmarks.len();
        let (px, py) = (x[self.position[0]], x[self.position[1]]);
        let heading = self.heading.map_or(0.0, |h| x[h]);
        let mut total = 0.0;
        for (k, l) in self.landmarks.iter().enumerate() {
            total += range_bearing_term(l, px, py, heading, z[k], z[m + k]);
        }
        total
    }

    /// [`Self::log_likelihood_with_ranges`] over a block of particles (`out`
    /// one value a particle), bit for bit its values: the same terms summed
    /// in the same order, landmark by landmark over blocks of
    /// [`LIKELIHOOD_BLOCK`] particles gathered into columns, so that the loop
    /// over a block vectorises (inlined into [`wide`]'s body).
    #[inline(always)]
    pub(crate) fn log_likelihoods_with_ranges(&self, particles: &[f64], z: &[f64], out: &mut [f64]) {
        let (d, m) = (self.dim, self.landmarks.len());
        let [ix, iy] = self.position;
        let n = particles.len() / d;
        let (mut px, mut py, mut th) = ([0.0; LIKELIHOOD_BLOCK], [0.0; LIKELIHOOD_BLOCK], [0.0; LIKELIHOOD_BLOCK]);
        for (block, o) in particles[..n * d].chunks(LIKELIHOOD_BLOCK * d).zip(out[..n].chunks_mut(LIKELIHOOD_BLOCK)) {
            let b = o.len();
            for (i, p) in block.chunks_exact(d).enumerate() {
                px[i] = p[ix];
                py[i] = p[iy];
                th[i] = self.heading.map_or(0.0, |h| p[h]);
            }
            o.fill(0.0);
            for (k, l) in self.landmarks.iter().enumerate() {
                let (zr, zb) = (z[k], z[m + k]);
                for (((o, &x), &y), &h) in o.iter_mut().zip(&px[..b]).zip(&py[..b]).zip(&th[..b]) {
                    *o += range_bearing_term(l, x, y, h, zr, zb);
                }
            }
        }
    }
    /// The Jacobian row of landmark k scaled by R_k^(1/2): l_k(x) = sqrt(R_k) H_k.
    fn scaled_row(&self, x: &DVector<f64>, l: &Landmark) -> DVector<f64> {
        let d = self.offset(x, l);
        let r2 = (d[0] * d[0] + d[1] * d[1]).max(1e-24);
        let sqrt_r = self.weight.sqrt() * r2.powf(self.power as f64 / 4.0);
        let mut row = DVector::zeros(self.dim);
        row[self.position[0]] = -d[1] / r2 * sqrt_r;
        row[self.position[1]] = d[0] / r2 * sqrt_r;
        if let Some(h) = self.heading {
            row[h] = -sqrt_r;
        }
        row
    }
}

impl InformationModel for BearingSensor {
    fn state_dim(&self) -> usize {
        self.dim
    }
    fn observation_dim(&self) -> usize {
        self.landmarks.len()
    }
    fn observe(&self, x: &DVector<f64>, z: &mut DVector<f64>) {
        for (k, l) in self.landmarks.iter().enumerate() {
            let d = self.offset(x, l);
            // d = x - l: the direction to the landmark is that of -d.
            z[k] = (-d[1]).atan2(-d[0]) - self.heading.map_or(0.0, |h| x[h]);
        }
    }
    fn observation_jacobian(&self, x: &DVector<f64>, h: &mut DMatrix<f64>) {
        h.fill(0.0);
        for (k, l) in self.landmarks.iter().enumerate() {
            let d = self.offset(x, l);
            let r2 = (d[0] * d[0] + d[1] * d[1]).max(1e-24);
            h[(k, self.position[0])] = -d[1] / r2;
            h[(k, self.position[1])] = d[0] / r2;
            if let Some(hd) = self.heading {
                h[(k, hd)] = -1.0;
            }
        }
    }
    fn noise_covariance(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        fill_diagonal(x, self.position, &self.landmarks, r, |l, r2| l.variance(r2));
    }
    fn cost_weight(&self, x: &DVector<f64>, r: &mut DMatrix<f64>) {
        fill_diagonal(x, self.position, &self.landmarks, r, |_, r2| self.weight * r2.powi(self.power / 2));
    }
    /// W = sum_k l_k l_k^T.
    fn information_weight(&self, x: &DVector<f64>, w: &mut DMatrix<f64>) {
        w.fill(0.0);
        for l in &self.landmarks {
            let row = self.scaled_row(x, l);
            w.ger(1.0, &row, &row, 1.0);
        }
    }
    /// dW/dx_m = sum_k (dl_k/dx_m l_k^T + l_k dl_k/dx_m^T), with dl_k/dx_m in
    /// closed form: l = s(r) g, s = w^(1/2) r^(p/2), g = (-dy / r^2, dx / r^2, -1 on the
    /// heading), so dl = ds g + s dg on the two position components (l does not
    /// depend on the heading).
    fn information_weight_gradient(&self, x: &DVector<f64>, dw: &mut [DMatrix<f64>]) {
        dw.iter_mut().for_each(|m| m.fill(0.0));
        let [pa, pb] = self.position;
        let half_p = self.power as f64 / 2.0;
        let mut row = DVector::zeros(self.dim);
        let mut dl = DVector::zeros(self.dim);
        for l in &self.landmarks {
            let d = self.offset(x, l);
            let r2 = (d[0] * d[0] + d[1] * d[1]).max(1e-24);
            let r4 = r2 * r2;
            let s = self.weight.sqrt() * r2.powf(half_p / 2.0);
            // ds/dd_j = w^(1/2) (p/2) r^(p/2 - 2) d_j.
            let ds_common = self.weight.sqrt() * half_p * r2.powf(half_p / 2.0 - 1.0);
            let g = [-d[1] / r2, d[0] / r2];
            row.fill(0.0);
            row[pa] = s * g[0];
            row[pb] = s * g[1];
            if let Some(h) = self.heading {
                row[h] = -s;
            }
            // dg/dd_0 and dg/dd_1 (the heading entry of g is constant).
            let dg = [
                [2.0 * d[0] * d[1] / r4, 1.0 / r2 - 2.0 * d[0] * d[0] / r4],
                [-1.0 / r2 + 2.0 * d[1] * d[1] / r4, -2.0 * d[0] * d[1] / r4],
            ];
            for (j, &m) in [pa, pb].iter().enumerate() {
                let ds = ds_common * d[j];
                dl.fill(0.0);
                dl[pa] = ds * g[0] + s * dg[j][0];
                dl[pb] = ds * g[1] + s * dg[j][1];
                if let Some(h) = self.heading {
                    dl[h] = -ds;
                }
                dw[m].ger(1.0, &dl, &row, 1.0);
                dw[m].ger(1.0, &row, &dl, 1.0);
            }
        }
    }
    fn is_convex(&self) -> bool {
        self.heading.is_none() && self.power == 4
    }
    /// Closed form, with no differences. With l_k = s_k g_k, s_k^2 = w rho_k^(p/2)
    /// (rho = r^2) and g_k = (J d_k / rho, -1 on the heading), J the quarter
    /// turn, tr(W Sigma) = w sum_k rho^(p/2) (d^T T d / rho^2 - 2 d^T b / rho + e)
    /// with T = J^T S J (S: Sigma's position block), b = J^T c (c: its
    /// position-heading column) and e its heading variance: a polynomial in d
    /// for p = 4, a rational function for p = 2, both differentiated
    /// exactly. The Hessian (on the position block) is then PSD-projected.
    fn uncertainty_cost(&self, x: &DVector<f64>, sigma: &DMatrix<f64>, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) -> f64 {
        let [pa, pb] = self.position;
        let sym = |i: usize, j: usize| 0.5 * (sigma[(i, j)] + sigma[(j, i)]);
        let (s00, s01, s11) = (sigma[(pa, pa)], sym(pa, pb), sigma[(pb, pb)]);
        let t = [[s11, -s01], [-s01, s00]];
        let (b, e) = match self.heading {
            Some(h) => ([sym(pb, h), -sym(pa, h)], sigma[(h, h)]),
            None => ([0.0, 0.0], 0.0),
        };
        let w = self.weight;
        let (mut value, mut g, mut hm) = (0.0, [0.0; 2], [[0.0; 2]; 2]);
        for l in &self.landmarks {
            let d = self.offset(x, l);
            let rho = (d[0] * d[0] + d[1] * d[1]).max(1e-24);
            let td = [t[0][0] * d[0] + t[0][1] * d[1], t[1][0] * d[0] + t[1][1] * d[1]];
            let u = d[0] * td[0] + d[1] * td[1];
            let db = d[0] * b[0] + d[1] * b[1];
            if self.power == 4 {
                // w (u - 2 rho d^T b + e rho^2).
                value += w * (u - 2.0 * rho * db + e * rho * rho);
                for i in 0..2 {
                    g[i] += w * (2.0 * td[i] - 4.0 * d[i] * db - 2.0 * rho * b[i] + 4.0 * e * rho * d[i]);
                    for j in 0..2 {
                        let delta = if i == j { 1.0 } else { 0.0 };
                        hm[i][j] += w
                            * (2.0 * t[i][j] - 4.0 * (d[i] * b[j] + b[i] * d[j])
                                + (4.0 * e * rho - 4.0 * db) * delta
                                + 8.0 * e * d[i] * d[j]);
                    }
                }
            } else {
                // w (u / rho - 2 d^T b + e rho).
                let (r2, r3) = (rho * rho, rho * rho * rho);
                value += w * (u / rho - 2.0 * db + e * rho);
                for i in 0..2 {
                    g[i] += w * (2.0 * td[i] / rho - 2.0 * u * d[i] / r2 - 2.0 * b[i] + 2.0 * e * d[i]);
                    for j in 0..2 {
                        let delta = if i == j { 1.0 } else { 0.0 };
                        hm[i][j] += w
                            * (2.0 * t[i][j] / rho - 4.0 * (td[i] * d[j] + d[i] * td[j]) / r2 - 2.0 * u * delta / r2
                                + 8.0 * u * d[i] * d[j] / r3
                                + 2.0 * e * delta);
                    }
                }
            }
        }
        grad.fill(0.0);
        hess.fill(0.0);
        for (i, &pi) in [pa, pb].iter().enumerate() {
            grad[pi] = g[i];
            for (j, &pj) in [pa, pb].iter().enumerate() {
                hess[(pi, pj)] = hm[i][j];
            }
        }
        project_psd(hess);
        value
    }
    /// Angle residuals wrapped to (-pi, pi].
    /// The bearing predicted as [`Self::observe`] computes it, landmark by
    /// landmark (no buffer per particle).
    fn log_likelihood(&self, x: &DVector<f64>, z: &[f64]) -> f64 {
        let heading = self.heading.map_or(0.0, |h| x[h]);
        let mut total = 0.0;
        for (k, l) in self.landmarks.iter().enumerate() {
            let d = self.offset(x, l);
            let zp = (-d[1]).atan2(-d[0]) - heading;
            let v = l.variance(d[0] * d[0] + d[1] * d[1]);
            let e = wrap_angle(z[k] - zp);
            total += -0.5 * e * e / v - 0.5 * v.ln();
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    fn lm(x: f64, y: f64) -> Landmark {
        Landmark::new([x, y], 0.05, 0.1).unwrap()
    }

    /// Smallest eigenvalue of the Hessian of g(x) = d^T W(x) d, by central
    /// differences of the analytic gradient dg/dx_m = d^T dW_m d.
    fn min_hessian_eigenvalue(s: &dyn InformationModel, x: &DVector<f64>, d: &DVector<f64>) -> f64 {
        let n = x.len();
        let grad = |p: &DVector<f64>| {
            let mut dw = vec![DMatrix::zeros(n, n); n];
            s.information_weight_gradient(p, &mut dw);
            DVector::from_iterator(n, dw.iter().map(|m| d.dot(&(m * d))))
        };
        let mut h = DMatrix::zeros(n, n);
        for k in 0..n {
            let e = 1e-4;
            let mut xp = x.clone();
            xp[k] += e;
            let gp = grad(&xp);
            xp[k] -= 2.0 * e;
            let gm = grad(&xp);
            h.set_column(k, &((gp - gm) / (2.0 * e)));
        }
        let h = 0.5 * (&h + h.transpose());
        let scale = h.amax().max(1e-12);
        h.symmetric_eigenvalues().min() / scale
    }

    /// Fraction of random (x, d) away from the landmark where g is not convex.
    fn nonconvex_fraction(s: &dyn InformationModel, dim: usize, seed: u64) -> f64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let trials = 400;
        let mut bad = 0;
        for _ in 0..trials {
            let x = loop {
                let x: DVector<f64> = DVector::from_iterator(dim, (0..dim).map(|_| rng.random_range(-3.0..3.0)));
                if (x[0] * x[0] + x[1] * x[1]).sqrt() > 0.5 {
                    break x;
                }
            };
            let d = DVector::from_iterator(dim, (0..dim).map(|_| rng.random_range(-1.0..1.0)));
            // Relative to the Hessian's largest entry; finite differences put
            // noise of about 1e-6 on the exact zero eigenvalue of a rank-one Hessian.
            if min_hessian_eigenvalue(s, &x, &d) < -1e-3 {
                bad += 1;
            }
        }
        bad as f64 / trials as f64
    }

    #[test]
    fn lemma_1_sampled_hessian_check() {
        // NOTES.md decision 3, reproduced.
        let range = RangeSensor::new(2, [0, 1], vec![lm(0.0, 0.0)], 1.0).unwrap();
        assert_eq!(nonconvex_fraction(&range, 2, 1), 0.0, "range with R = r^2 is convex");
        let bearing4 = BearingSensor::new(2, [0, 1], None, vec![lm(0.0, 0.0)], 1.0, 4).unwrap();
        assert_eq!(nonconvex_fraction(&bearing4, 2, 2), 0.0, "bearing on the position with R = r^4 is convex");
        let bearing2 = BearingSensor::new(2, [0, 1], None, vec![lm(0.0, 0.0)], 1.0, 2).unwrap();
        assert!(nonconvex_fraction(&bearing2, 2, 3) > 0.5, "bearing with the printed R = r^2 is non-convex almost everywhere");
        for power in [2, 4] {
            let heading = BearingSensor::new(3, [0, 1], Some(2), vec![lm(0.0, 0.0)], 1.0, power).unwrap();
            let f = nonconvex_fraction(&heading, 3, 4);
            assert!(f > 0.02, "bearing on (x, y, theta) with R = r^{power} is non-convex somewhere ({f})");
            assert!(!heading.is_convex());
        }
    }

    #[test]
    fn lemma_1_sampled_hessian_check_extends_to_range_bearing() {
        // The range-bearing sensor on (x, y, theta): its bearing part is not convex
        // for either power, so the stacked weight is not either; the Hessian the
        // planner gets is the PSD projection (checked at the same samples).
        for power in [2, 4] {
            let s = crate::models::RangeBearingSensor::new(3, [0, 1], 2, vec![lm(0.0, 0.0)], 1.0, 1.0, power).unwrap();
            let f = nonconvex_fraction(&s, 3, 5);
            assert!(f > 0.02, "range-bearing with R = r^{power} is non-convex somewhere ({f})");
            assert!(!s.is_convex());
            let mut rng = StdRng::seed_from_u64(6);
            for _ in 0..100 {
                let x = DVector::from_iterator(3, (0..3).map(|_| rng.random_range(-3.0..3.0)));
                let a = DMatrix::from_iterator(3, 3, (0..9).map(|_| rng.random_range(-1.0..1.0)));
                let sigma = &a * a.transpose();
                let (mut g, mut h) = (DVector::zeros(3), DMatrix::zeros(3, 3));
                s.uncertainty_cost(&x, &sigma, &mut g, &mut h);
                assert!(h.symmetric_eigenvalues().min() > -1e-9 * h.amax().max(1.0));
            }
        }
    }

    /// The bearing is the direction from the robot to the landmark, relative
    /// to the heading: 0 straight ahead, +pi/2 on the left.
    #[test]
    fn a_landmark_straight_ahead_has_bearing_zero() {
        let lms = vec![lm(1.0, 0.0), lm(0.0, 1.0), lm(-1.0, 0.0)];
        let s = BearingSensor::new(3, [0, 1], Some(2), lms, 0.1, 4).unwrap();
        let mut z = DVector::zeros(3);
        s.observe(&DVector::from_column_slice(&[0.0, 0.0, 0.0]), &mut z);
        assert!(z[0].abs() < 1e-15 && (z[1] - std::f64::consts::FRAC_PI_2).abs() < 1e-15, "{z}");
        assert!((crate::models::angle::wrap_angle(z[2]).abs() - std::f64::consts::PI).abs() < 1e-15, "behind: {z}");
        // Facing +y, the landmark at (0, 1) is ahead and (1, 0) on the right.
        s.observe(&DVector::from_column_slice(&[0.0, 0.0, std::f64::consts::FRAC_PI_2]), &mut z);
        assert!(z[1].abs() < 1e-15 && (z[0] + std::f64::consts::FRAC_PI_2).abs() < 1e-15, "{z}");
    }

    #[test]
    fn the_bearing_likelihood_is_the_one_through_observe_bit_for_bit() {
        let mut rng = StdRng::seed_from_u64(8);
        let lms = vec![lm(1.0, 2.0), lm(-3.0, 0.5), lm(0.2, -1.0)];
        for heading in [None, Some(2)] {
            let s = BearingSensor::new(3, [0, 1], heading, lms.clone(), 0.1, 4).unwrap();
            for _ in 0..500 {
                let x = DVector::from_fn(3, |_, _| rng.random_range(-4.0..4.0));
                let z: Vec<f64> = (0..3).map(|_| rng.random_range(-4.0..4.0)).collect();
                // As it was: the predicted bearings through `observe`, then the residuals.
                let mut zp = DVector::zeros(3);
                s.observe(&x, &mut zp);
                let mut expected = 0.0;
                for (k, l) in lms.iter().enumerate() {
                    let d = s.offset(&x, l);
                    let v = l.variance(d[0] * d[0] + d[1] * d[1]);
                    let mut e = (z[k] - zp[k]) % std::f64::consts::TAU;
                    if e > std::f64::consts::PI {
                        e -= std::f64::consts::TAU;
                    } else if e <= -std::f64::consts::PI {
                        e += std::f64::consts::TAU;
                    }
                    expected += -0.5 * e * e / v - 0.5 * v.ln();
                }
                assert_eq!(s.log_likelihood(&x, &z).to_bits(), expected.to_bits());
                // The trait's batched default: the same values.
                let mut out = [0.0];
                s.log_likelihoods(x.as_slice(), &z, &mut out);
                assert_eq!(out[0].to_bits(), expected.to_bits());
            }
        }
    }

    #[test]
    fn closed_forms_match_the_trait_defaults() {
        let s = RangeSensor::new(3, [0, 1], vec![lm(1.0, 2.0), lm(-1.0, 0.5)], 0.7).unwrap();
        let x = DVector::from_vec(vec![0.3, -0.4, 0.2]);
        let sigma = DMatrix::from_row_slice(3, 3, &[0.3, 0.1, 0.0, 0.1, 0.2, 0.05, 0.0, 0.05, 0.1]);
        // W from the definition H^T R H.
        let (mut h, mut r, mut w) = (DMatrix::zeros(2, 3), DMatrix::zeros(2, 2), DMatrix::zeros(3, 3));
        s.observation_jacobian(&x, &mut h);
        s.cost_weight(&x, &mut r);
        s.information_weight(&x, &mut w);
        assert!((h.transpose() * r * h - &w).amax() < 1e-12);
        // Closed-form cost against trace(W Sigma) and the gradient against differences.
        let (mut g, mut hs) = (DVector::zeros(3), DMatrix::zeros(3, 3));
        let v = s.uncertainty_cost(&x, &sigma, &mut g, &mut hs);
        assert!((v - w.dot(&sigma)).abs() < 1e-12);
        for k in 0..3 {
            let mut xp = x.clone();
            xp[k] += 1e-6;
            let (mut g2, mut h2) = (DVector::zeros(3), DMatrix::zeros(3, 3));
            let fp = s.uncertainty_cost(&xp, &sigma, &mut g2, &mut h2);
            xp[k] -= 2e-6;
            let fm = s.uncertainty_cost(&xp, &sigma, &mut g2, &mut h2);
            assert!(((fp - fm) / 2e-6 - g[k]).abs() < 1e-6);
        }
        // Bearing: W = H^T R H, and the likelihood wraps angles.
        let b = BearingSensor::new(3, [0, 1], Some(2), vec![lm(1.0, 2.0)], 0.5, 4).unwrap();
        let (mut hb, mut rb, mut wb) = (DMatrix::zeros(1, 3), DMatrix::zeros(1, 1), DMatrix::zeros(3, 3));
        b.observation_jacobian(&x, &mut hb);
        b.cost_weight(&x, &mut rb);
        b.information_weight(&x, &mut wb);
        assert!((hb.transpose() * rb * hb - &wb).amax() < 1e-10);
        let mut z = DVector::zeros(1);
        b.observe(&x, &mut z);
        let near = b.log_likelihood(&x, &[z[0] + 0.01]);
        let wrapped = b.log_likelihood(&x, &[z[0] + 0.01 + std::f64::consts::TAU]);
        assert!((near - wrapped).abs() < 1e-9);
    }

    /// The bearing cost's closed form against its definition: tr(W Sigma),
    /// the gradient sum_m tr(dW/dx_m Sigma), and the Hessian as the PSD
    /// projection of central differences of that gradient (the trait's
    /// default), for both powers, with and without a heading, at states far
    /// from and near a landmark.
    #[test]
    fn bearing_cost_closed_form_matches_its_definition() {
        let mut rng = <rand::rngs::SmallRng as rand::SeedableRng>::seed_from_u64(7);
        use rand::Rng;
        for (heading, power) in [(None, 4), (None, 2), (Some(2), 4), (Some(2), 2)] {
            let dim = if heading.is_some() { 3 } else { 2 };
            let s = BearingSensor::new(dim, [0, 1], heading, vec![lm(1.0, 2.0), lm(-0.5, 0.3)], 0.7, power).unwrap();
            for trial in 0..20 {
                let x = DVector::from_fn(dim, |_, _| rng.random_range(-3.0..3.0));
                let l = DMatrix::from_fn(dim, dim, |_, _| rng.random_range(-1.0..1.0));
                let sigma = &l * l.transpose() * 0.3 + DMatrix::identity(dim, dim) * 0.01;
                let (mut g, mut h) = (DVector::zeros(dim), DMatrix::zeros(dim, dim));
                let v = s.uncertainty_cost(&x, &sigma, &mut g, &mut h);
                let mut w = DMatrix::zeros(dim, dim);
                s.information_weight(&x, &mut w);
                assert!((v - w.dot(&sigma)).abs() < 1e-12 * v.abs().max(1.0), "{heading:?} {power} #{trial}: value");
                let mut dw = vec![DMatrix::zeros(dim, dim); dim];
                let gradient = |p: &DVector<f64>, dw: &mut [DMatrix<f64>]| {
                    s.information_weight_gradient(p, dw);
                    DVector::from_fn(dim, |m, _| dw[m].dot(&sigma))
                };
                let exact = gradient(&x, &mut dw);
                assert!((&g - &exact).amax() < 1e-11 * exact.amax().max(1.0), "{heading:?} {power} #{trial}: gradient {g} vs {exact}");
                let mut fd = DMatrix::zeros(dim, dim);
                for k in 0..dim {
                    let step = 1e-5 * x[k].abs().max(1.0);
                    let (mut xp, mut xm) = (x.clone(), x.clone());
                    xp[k] += step;
                    xm[k] -= step;
                    let col = (gradient(&xp, &mut dw) - gradient(&xm, &mut dw)) / (2.0 * step);
                    fd.set_column(k, &col);
                }
                project_psd(&mut fd);
                assert!((&h - &fd).amax() < 1e-6 * fd.amax().max(1.0), "{heading:?} {power} #{trial}: Hessian {h} vs {fd}");
            }
        }
    }

    #[test]
    fn bearing_weight_gradient_matches_differences() {
        for (heading, power) in [(None, 4), (None, 2), (Some(2), 4), (Some(2), 2)] {
            let dim = if heading.is_some() { 3 } else { 2 };
            let s = BearingSensor::new(dim, [0, 1], heading, vec![lm(1.0, 2.0), lm(-0.5, 0.3)], 0.7, power).unwrap();
            let x = DVector::from_iterator(dim, [0.4, -0.3, 2.0].into_iter().take(dim));
            let mut dw = vec![DMatrix::zeros(dim, dim); dim];
            s.information_weight_gradient(&x, &mut dw);
            for m in 0..dim {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[m] += 1e-6;
                xm[m] -= 1e-6;
                let (mut wp, mut wm) = (DMatrix::zeros(dim, dim), DMatrix::zeros(dim, dim));
                s.information_weight(&xp, &mut wp);
                s.information_weight(&xm, &mut wm);
                let fd = (wp - wm) / 2e-6;
                assert!((&fd - &dw[m]).amax() < 1e-6 * fd.amax().max(1.0), "{heading:?} {power} dW/dx_{m}");
            }
        }
    }

    #[test]
    fn bad_layouts_are_rejected() {
        assert!(RangeSensor::new(2, [0, 1], vec![], 1.0).is_err());
        assert!(RangeSensor::new(2, [0, 0], vec![lm(0.0, 0.0)], 1.0).is_err());
        assert!(RangeSensor::new(2, [0, 2], vec![lm(0.0, 0.0)], 1.0).is_err());
        assert!(RangeSensor::new(2, [0, 1], vec![lm(0.0, 0.0)], 0.0).is_err());
        assert!(BearingSensor::new(3, [0, 1], Some(1), vec![lm(0.0, 0.0)], 1.0, 4).is_err());
        assert!(BearingSensor::new(2, [0, 1], None, vec![lm(0.0, 0.0)], 1.0, 3).is_err());
        assert!(Landmark::new([0.0, f64::NAN], 0.1, 0.1).is_err());
        assert!(Landmark::new([0.0, 0.0], 0.0, 0.1).is_err());
    }
}
