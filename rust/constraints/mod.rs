//! The set each control must lie in: a Euclidean ball |u|_2 <= u_max, a box
//! lower <= u <= upper, or their intersection (one place for projections,
//! membership tests, violations and the bound rows of the QPs).
//!
//! Every solver component asks this set: the start's projection, the
//! bound-free step's acceptance (`contains` with a margin, so that a bound
//! active at the optimum goes to the QP solver), the feasibility correction,
//! the cone rows of the Clarabel QPs, the multipliers' stationarity and
//! complementarity terms and the reported violation.

mod ball;
mod bound_rows;
mod rectangle;

pub use ball::Ball;
pub use bound_rows::{BoundRow, BoundRows, BoundSide, ColumnRows};
pub use rectangle::Rectangle;

use nalgebra::DVector;

use crate::error::{BeliefPlanError, Result};

/// Margin of [`ControlSet::contains`] with which a bound-free QP step counts as
/// strictly inside (an active bound then goes to Clarabel).
pub const STRICT_MARGIN: f64 = 1e-9;
/// Margin within which a control counts as on its bound for the feasibility
/// correction (such controls are not moved).
pub const ACTIVE_MARGIN: f64 = 1e-7;

/// Ball, box or both, for one control u_t in R^{n_u}.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlSet {
    nu: usize,
    ball: Option<Ball>,
    rectangle: Option<Rectangle>,
}

impl ControlSet {
    /// R^{n_u}: no bound.
    pub fn unbounded(nu: usize) -> Self {
        Self { nu, ball: None, rectangle: None }
    }

    /// The same set with the ball |u| <= radius (replacing any ball).
    pub fn with_ball(mut self, radius: f64) -> Result<Self> {
        self.ball = Some(Ball::new(radius)?);
        self.check_nonempty()?;
        Ok(self)
    }

    /// The same set with the box lower <= u <= upper (replacing any box).
    pub fn with_rectangle(mut self, lower: DVector<f64>, upper: DVector<f64>) -> Result<Self> {
        self.rectangle = Some(Rectangle::new(self.nu, lower, upper)?);
        self.check_nonempty()?;
        Ok(self)
    }

    fn check_nonempty(&self) -> Result<()> {
        if let (Some(b), Some(r)) = (&self.ball, &self.rectangle) {
            let near = r.nearest_to_origin();
            if near.norm() > b.radius() {
                return Err(BeliefPlanError::param(
                    "control bounds",
                    format!("u_max = {}, box nearest the origin at distance {}", b.radius(), near.norm()),
                    "the norm bound and the box have no control in common",
                ));
            }
        }
        Ok(())
    }

    pub fn dim(&self) -> usize {
        self.nu
    }
    pub fn ball(&self) -> Option<&Ball> {
        self.ball.as_ref()
    }
    pub fn rectangle(&self) -> Option<&Rectangle> {
        self.rectangle.as_ref()
    }
    pub fn is_bounded(&self) -> bool {
        self.ball.is_some() || self.rectangle.is_some()
    }

    /// The Euclidean projection of one control onto the set (exact for the
    /// intersection too: u(lambda) = clamp(v / (1 + lambda)) with the ball's
    /// multiplier lambda found by bisection).
    pub fn project(&self, u: &mut [f64]) {
        match (&self.ball, &self.rectangle) {
            (None, None) => {}
            (Some(b), None) => b.project(u),
            (None, Some(r)) => r.project(u),
            (Some(b), Some(r)) => {
                let v = u.to_vec();
                r.project(u);
                if b.contains(u, 0.0) {
                    return;
                }
                // |clamp(s v)| decreases from > r at s = 1 to <= r at s = 0.
                let (mut lo, mut hi) = (0.0f64, 1.0f64);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if mid <= lo || mid >= hi {
                        break;
                    }
                    let mut w: Vec<f64> = v.iter().map(|x| x * mid).collect();
                    r.project(&mut w);
                    if b.contains(&w, 0.0) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                for (ui, vi) in u.iter_mut().zip(&v) {
                    *ui = vi * lo;
                }
                r.project(u);
            }
        }
    }

    /// In the set by a relative `margin` on every bound (0: the closed set).
    pub fn contains(&self, u: &[f64], margin: f64) -> bool {
        self.ball.as_ref().is_none_or(|b| b.contains(u, margin)) && self.rectangle.as_ref().is_none_or(|r| r.contains(u, margin))
    }

    /// How far one control lies outside the set (0 inside).
    pub fn violation(&self, u: &[f64]) -> f64 {
        let b = self.ball.as_ref().map_or(0.0, |b| b.excess(u));
        let r = self.rectangle.as_ref().map_or(0.0, |r| r.excess(u));
        b.max(r).max(0.0)
    }

    /// The largest violation over a flat sequence of controls (K x n_u).
    pub fn sequence_violation(&self, controls: &[f64]) -> f64 {
        controls.chunks_exact(self.nu).fold(0.0, |m, u| m.max(self.violation(u)))
    }

    /// Whether every control of a flat sequence lies in the set by `margin`.
    pub fn sequence_contains(&self, controls: &[f64], margin: f64) -> bool {
        controls.chunks_exact(self.nu).all(|u| self.contains(u, margin))
    }

    /// Projects every control of a flat sequence.
    pub fn project_sequence(&self, controls: &mut [f64]) {
        controls.chunks_exact_mut(self.nu).for_each(|u| self.project(u));
    }

    /// The bound rows of a QP over `horizon` controls.
    pub fn rows(&self, horizon: usize) -> BoundRows {
        BoundRows::new(self, horizon)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn both() -> ControlSet {
        ControlSet::unbounded(2)
            .with_ball(1.0)
            .unwrap()
            .with_rectangle(DVector::from_vec(vec![-0.5, -2.0]), DVector::from_vec(vec![0.5, 2.0]))
            .unwrap()
    }

    /// The projection onto the intersection against a brute-force search over a fine grid of the set.
    #[test]
    fn intersection_projection_is_the_nearest_point() {
        let set = both();
        for v in [[3.0, 4.0], [0.2, 5.0], [-4.0, -0.1], [0.1, 0.2], [0.45, -0.95], [2.0, 0.0]] {
            let mut u = v;
            set.project(&mut u);
            assert!(set.contains(&u, 0.0), "{u:?} outside");
            let d = ((u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2)).sqrt();
            let n = 400;
            let mut best = f64::INFINITY;
            for i in 0..=n {
                for j in 0..=n {
                    let w = [-0.5 + i as f64 / n as f64, -1.0 + 2.0 * j as f64 / n as f64];
                    if set.contains(&w, 0.0) {
                        best = best.min(((w[0] - v[0]).powi(2) + (w[1] - v[1]).powi(2)).sqrt());
                    }
                }
            }
            assert!(d <= best + 1e-9, "projection of {v:?} at {d}, grid finds {best}");
        }
    }

    #[test]
    fn membership_and_violation() {
        let set = both();
        assert!(set.contains(&[0.1, 0.1], STRICT_MARGIN));
        assert!(!set.contains(&[0.5, 0.0], STRICT_MARGIN) && set.contains(&[0.5, 0.0], 0.0));
        assert_eq!(set.violation(&[0.0, 0.0]), 0.0);
        assert!((set.violation(&[0.0, 3.0]) - 2.0).abs() < 1e-15);
        assert!((set.sequence_violation(&[0.0, 0.0, 0.9, 0.0]) - 0.4).abs() < 1e-15);
        let u = ControlSet::unbounded(2);
        assert!(u.contains(&[1e300, -1e300], STRICT_MARGIN) && !u.is_bounded());
    }

    #[test]
    fn empty_intersection_is_an_error() {
        let e = ControlSet::unbounded(2)
            .with_ball(0.5)
            .unwrap()
            .with_rectangle(DVector::from_vec(vec![1.0, 0.0]), DVector::from_vec(vec![2.0, 1.0]));
        assert!(matches!(e, Err(BeliefPlanError::InvalidParameter { .. })));
    }
}
