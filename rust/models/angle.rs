//! Angles on the circle: wrapping to (-pi, pi] and wrapped differences, for
//! the state components a model declares as angles ([`super::Dynamics::angles`]).

use std::f64::consts::{PI, TAU};

/// `v` wrapped to (-pi, pi].
pub fn wrap_angle(v: f64) -> f64 {
    if v > -PI && v <= PI {
        return v;
    }
    let mut r = v % TAU;
    if r > PI {
        r -= TAU;
    } else if r <= -PI {
        r += TAU;
    }
    r
}

/// `a - b` as the shortest signed arc, in (-pi, pi].
pub fn angle_difference(a: f64, b: f64) -> f64 {
    wrap_angle(a - b)
}

/// `a - b` componentwise, wrapped for the components in `angles`.
pub fn state_difference(a: &[f64], b: &[f64], angles: &[usize], out: &mut [f64]) {
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = x - y;
    }
    for &i in angles {
        out[i] = wrap_angle(out[i]);
    }
}

/// Checks angle indices: distinct and below the state dimension.
pub fn check_angles(what: &str, angles: &[usize], dim: usize) -> crate::error::Result<()> {
    for (k, &i) in angles.iter().enumerate() {
        if i >= dim || angles[..k].contains(&i) {
            return Err(crate::error::BeliefPlanError::param(
                what,
                format!("{angles:?}"),
                format!("need distinct indices below the state dimension {dim}"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_the_half_open_interval() {
        assert_eq!(wrap_angle(0.5), 0.5);
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - TAU)).abs() < 1e-15);
        assert!((wrap_angle(-7.0) - (-7.0 + TAU)).abs() < 1e-15);
        assert!((angle_difference(3.1, -3.1) - (6.2 - TAU)).abs() < 1e-12);
        for k in -50..50 {
            let v = wrap_angle(0.37 * k as f64 + 1e3 * k as f64);
            assert!(v > -PI && v <= PI);
        }
    }

    #[test]
    fn state_difference_wraps_only_the_angles() {
        let mut out = [0.0; 3];
        state_difference(&[10.0, 0.0, 3.0], &[0.0, 0.0, -3.0], &[2], &mut out);
        assert_eq!(out[0], 10.0);
        assert!((out[2] - (6.0 - TAU)).abs() < 1e-12);
        assert!(check_angles("angles", &[2, 2], 3).is_err());
        assert!(check_angles("angles", &[3], 3).is_err());
        assert!(check_angles("angles", &[2], 3).is_ok());
    }
}
