//! A route turned into a plan's start: points evenly spaced by arc length
//! and the controls of a linear model x' = x + B u that follow them.

use nalgebra::DMatrix;

use super::polygon::Point;
use crate::error::{BeliefPlanError, Result};

/// `steps + 1` points along the polyline, evenly spaced by arc length (the
/// first and last are the polyline's ends).
pub fn resample(polyline: &[Point], steps: usize) -> Result<Vec<Point>> {
    if steps == 0 {
        return Err(BeliefPlanError::InvalidHorizon(0));
    }
    if polyline.is_empty() {
        return Err(BeliefPlanError::shape("route", "at least 1 point", "0 points"));
    }
    let mut s = vec![0.0];
    for w in polyline.windows(2) {
        s.push(s.last().copied().unwrap_or(0.0) + dist(w[0], w[1]));
    }
    let total = *s.last().unwrap_or(&0.0);
    let mut out = Vec::with_capacity(steps + 1);
    let mut seg = 0;
    for j in 0..=steps {
        let target = total * j as f64 / steps as f64;
        while seg + 2 < s.len() && s[seg + 1] < target {
            seg += 1;
        }
        let p = if polyline.len() == 1 || s[seg + 1] <= s[seg] {
            polyline[seg.min(polyline.len() - 1)]
        } else {
            let f = ((target - s[seg]) / (s[seg + 1] - s[seg])).clamp(0.0, 1.0);
            let (a, b) = (polyline[seg], polyline[seg + 1]);
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        };
        out.push(p);
    }
    out[steps] = *polyline.last().unwrap_or(&out[steps]);
    Ok(out)
}

/// The controls that follow a route under x_{t+1} = x_t + B u_t.
#[derive(Debug, Clone)]
pub struct RouteControls {
    /// K x n_u: u_t = B^+ (p_{t+1} - p_t), scaled down to |u_t| <= u_max.
    pub controls: DMatrix<f64>,
    /// The largest |u_t| before clipping.
    pub max_control_norm: f64,
    /// Steps whose control was clipped to u_max.
    pub clipped: usize,
    /// False when some step needed more than u_max: the route is longer than
    /// K steps can cover (for B = I: its length exceeds K u_max), so the
    /// clipped controls end short of the goal.
    pub reachable: bool,
    /// The fewest steps at this spacing that would keep every |u_t| <= u_max
    /// (ceil(K max|u_t| / u_max); for B = I, ceil(length / u_max)).
    pub required_steps: usize,
}

/// Controls along `points` (K + 1 points, e.g. from [`resample`]) for the
/// planar model x' = x + B u, B of shape 2 x n_u with full row rank 2.
pub fn route_controls(points: &[Point], b: &DMatrix<f64>, u_max: Option<f64>) -> Result<RouteControls> {
    if points.len() < 2 {
        return Err(BeliefPlanError::shape("route points", "at least 2 (K + 1)", points.len()));
    }
    if b.nrows() != 2 || b.ncols() == 0 {
        return Err(BeliefPlanError::shape("B (the position rows)", "2 x n_u", format!("{} x {}", b.nrows(), b.ncols())));
    }
    crate::error::check_finite("B", b.as_slice())?;
    if let Some(m) = u_max {
        if !(m > 0.0 && m.is_finite()) {
            return Err(BeliefPlanError::param("u_max", m, "must be finite and > 0"));
        }
    }
    let pinv = b.clone().pseudo_inverse(1e-12).map_err(|e| BeliefPlanError::param("B", "matrix", e))?;
    if (b * &pinv - DMatrix::identity(2, 2)).abs().max() > 1e-9 {
        return Err(BeliefPlanError::param("B", format!("{b}"), "needs full row rank 2 to follow a planar route"));
    }
    let k = points.len() - 1;
    let mut controls = DMatrix::zeros(k, b.ncols());
    let (mut max_norm, mut clipped) = (0.0f64, 0);
    for t in 0..k {
        let d = nalgebra::DVector::from_vec(vec![points[t + 1][0] - points[t][0], points[t + 1][1] - points[t][1]]);
        let mut u = &pinv * d;
        let norm = u.norm();
        max_norm = max_norm.max(norm);
        if let Some(m) = u_max {
            if norm > m {
                u *= m / norm;
                clipped += 1;
            }
        }
        controls.set_row(t, &u.transpose());
    }
    let required_steps = match u_max {
        Some(m) => ((k as f64 * max_norm / m) * (1.0 - 1e-12)).ceil().max(1.0) as usize,
        None => k,
    };
    Ok(RouteControls { controls, max_control_norm: max_norm, clipped, reachable: clipped == 0, required_steps })
}

pub(crate) fn dist(a: Point, b: Point) -> f64 {
    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
}
