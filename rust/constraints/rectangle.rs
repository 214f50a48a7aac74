//! The box lower <= u <= upper (each side may be infinite): nonnegative rows in Clarabel.

use nalgebra::DVector;

use crate::error::{check_len, BeliefPlanError, Result};

/// lower <= u <= upper, componentwise.
#[derive(Debug, Clone, PartialEq)]
pub struct Rectangle {
    lower: DVector<f64>,
    upper: DVector<f64>,
}

impl Rectangle {
    /// A box of dimension `nu`; a lower side may be -inf and an upper side +inf.
    pub fn new(nu: usize, lower: DVector<f64>, upper: DVector<f64>) -> Result<Self> {
        check_len("control lower bound", nu, lower.len())?;
        check_len("control upper bound", nu, upper.len())?;
        for i in 0..nu {
            if lower[i].is_nan() || upper[i].is_nan() {
                return Err(BeliefPlanError::NonFinite { what: "control bounds".into(), index: i });
            }
            if lower[i] == f64::INFINITY || upper[i] == f64::NEG_INFINITY {
                return Err(BeliefPlanError::param(
                    "control bounds",
                    format!("lower[{i}] = {}, upper[{i}] = {}", lower[i], upper[i]),
                    "a lower bound cannot be +inf nor an upper bound -inf",
                ));
            }
            if lower[i] > upper[i] {
                return Err(BeliefPlanError::param(
                    "control bounds",
                    format!("lower[{i}] = {} > upper[{i}] = {}", lower[i], upper[i]),
                    "lower must not exceed upper",
                ));
            }
        }
        Ok(Self { lower, upper })
    }

    pub fn lower(&self) -> &DVector<f64> {
        &self.lower
    }
    pub fn upper(&self) -> &DVector<f64> {
        &self.upper
    }

    /// Clamps `u` into the box.
    pub fn project(&self, u: &mut [f64]) {
        for (i, v) in u.iter_mut().enumerate() {
            *v = v.clamp(self.lower[i], self.upper[i]);
        }
    }

    /// Inside every finite side by `margin (1 + |bound|)` (margin 0: the closed box).
    pub fn contains(&self, u: &[f64], margin: f64) -> bool {
        u.iter().enumerate().all(|(i, &v)| {
            let (l, h) = (self.lower[i], self.upper[i]);
            (!h.is_finite() || v <= h - margin * (1.0 + h.abs())) && (!l.is_finite() || v >= l + margin * (1.0 + l.abs()))
        })
    }

    /// Largest distance outside a side (negative inside).
    pub fn excess(&self, u: &[f64]) -> f64 {
        u.iter().enumerate().fold(f64::NEG_INFINITY, |m, (i, &v)| m.max(self.lower[i] - v).max(v - self.upper[i]))
    }

    /// The point of the box nearest the origin.
    pub fn nearest_to_origin(&self) -> DVector<f64> {
        DVector::from_fn(self.lower.len(), |i, _| 0.0f64.clamp(self.lower[i], self.upper[i]))
    }

    /// Components with a finite upper side.
    pub fn finite_upper(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.upper.iter().copied().enumerate().filter(|(_, h)| h.is_finite())
    }
    /// Components with a finite lower side.
    pub fn finite_lower(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.lower.iter().copied().enumerate().filter(|(_, l)| l.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect() -> Rectangle {
        Rectangle::new(2, DVector::from_vec(vec![-1.0, f64::NEG_INFINITY]), DVector::from_vec(vec![2.0, 0.5])).unwrap()
    }

    #[test]
    fn projects_and_tests_membership() {
        let r = rect();
        let mut u = [5.0, -1e9];
        r.project(&mut u);
        assert_eq!(u, [2.0, -1e9]);
        assert!(r.contains(&u, 0.0) && !r.contains(&u, 1e-9));
        assert_eq!(r.excess(&[3.0, 0.0]), 1.0);
        assert!(r.excess(&[0.0, 0.0]) < 0.0);
        assert_eq!(r.nearest_to_origin().as_slice(), &[0.0, 0.0]);
        assert_eq!(r.finite_upper().count(), 2);
        assert_eq!(r.finite_lower().count(), 1);
    }

    #[test]
    fn rejects_bad_sides() {
        let v = |a: f64, b: f64| DVector::from_vec(vec![a, b]);
        assert!(Rectangle::new(2, v(1.0, 0.0), v(0.0, 1.0)).is_err());
        assert!(Rectangle::new(2, v(f64::NAN, 0.0), v(1.0, 1.0)).is_err());
        assert!(Rectangle::new(2, v(f64::INFINITY, 0.0), v(f64::INFINITY, 1.0)).is_err());
        assert!(Rectangle::new(3, v(0.0, 0.0), v(1.0, 1.0)).is_err());
    }
}
