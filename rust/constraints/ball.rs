//! The Euclidean ball |u|_2 <= r: a second-order cone (r, u) in Clarabel.

use crate::error::{BeliefPlanError, Result};

/// |u|_2 <= radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ball {
    radius: f64,
}

impl Ball {
    /// A ball of finite positive radius.
    pub fn new(radius: f64) -> Result<Self> {
        if !(radius > 0.0 && radius.is_finite()) {
            return Err(BeliefPlanError::param("u_max", radius, "must be finite and > 0"));
        }
        Ok(Self { radius })
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Scales `u` onto the ball when it lies outside.
    pub fn project(&self, u: &mut [f64]) {
        let norm = norm(u);
        if norm > self.radius {
            let s = self.radius / norm;
            u.iter_mut().for_each(|v| *v *= s);
        }
    }

    /// |u| <= r (1 - margin): inside by a relative margin (margin 0: the closed ball).
    pub fn contains(&self, u: &[f64], margin: f64) -> bool {
        norm(u) <= self.radius * (1.0 - margin)
    }

    /// |u| - r: positive outside, negative inside.
    pub fn excess(&self, u: &[f64]) -> f64 {
        norm(u) - self.radius
    }

    /// Rows of its cone: (r, u).
    pub fn rows(&self, nu: usize) -> usize {
        nu + 1
    }

    /// |s^T z| for the cone's slack s = (r, u) and dual z (length nu + 1).
    pub fn complementarity(&self, u: &[f64], z: &[f64]) -> f64 {
        let mut sz = self.radius * z[0];
        for (ui, zi) in u.iter().zip(&z[1..]) {
            sz += zi * ui;
        }
        sz.abs()
    }

    /// Adds A^T z of its rows (A = [0; -I] on u) to the stationarity residual `r` of one step.
    pub fn add_dual_term(&self, z: &[f64], r: &mut [f64]) {
        for (ri, zi) in r.iter_mut().zip(&z[1..]) {
            *ri -= zi;
        }
    }
}

pub(crate) fn norm(u: &[f64]) -> f64 {
    u.iter().map(|v| v * v).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projects_and_tests_membership() {
        let b = Ball::new(1.0).unwrap();
        let mut u = [3.0, 4.0];
        b.project(&mut u);
        assert!((norm(&u) - 1.0).abs() < 1e-15);
        assert!(b.contains(&u, 0.0));
        assert!(!b.contains(&u, 1e-9));
        assert!(b.contains(&[0.5, 0.5], 1e-9));
        assert!((b.excess(&[2.0, 0.0]) - 1.0).abs() < 1e-15);
        assert!(Ball::new(0.0).is_err() && Ball::new(f64::NAN).is_err() && Ball::new(f64::INFINITY).is_err());
    }

    #[test]
    fn complementarity_and_dual_term() {
        let b = Ball::new(2.0).unwrap();
        // z = (z0, z1, z2): s^T z = 2 z0 + u . z_1:
        assert_eq!(b.complementarity(&[1.0, -1.0], &[1.0, 0.5, 0.25]), (2.0 + 0.5 - 0.25f64).abs());
        let mut r = [1.0, 1.0];
        b.add_dual_term(&[9.0, 0.5, -0.5], &mut r);
        assert_eq!(r, [0.5, 1.5]);
    }
}
