//! Beliefs with angle components (a heading): the MAP as a mode on the
//! circle, the scatter and the goal probability by wrapped differences.
//!
//! An angle's particles live in (-pi, pi] (the filter wraps them), so a mode
//! straddling pi is split in two at the cut. The MAP therefore first cuts
//! each angle's circle where the belief has the least weight (the emptiest of
//! [`CIRCLE_BINS`] equal arcs), lays the particles out on the interval that
//! starts there, runs the ordinary estimator, and wraps the result back.

use std::f64::consts::{PI, TAU};

use nalgebra::{DMatrix, DVector};

use super::map_estimate::MapEstimator;
use super::particle_belief::ParticleBelief;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::angle::{check_angles, wrap_angle};

/// Arcs of the histogram that finds each angle's emptiest place.
pub const CIRCLE_BINS: usize = 64;

/// The centre of the interval each angle is laid out on: opposite the
/// emptiest arc of the belief's weight on the circle (the first of equal ones).
fn layout_centre(belief: &ParticleBelief, i: usize) -> f64 {
    let d = belief.dim();
    let mut bins = [0.0f64; CIRCLE_BINS];
    for (x, w) in belief.particles().chunks_exact(d).zip(belief.weights()) {
        let t = (wrap_angle(x[i]) + PI) / TAU; // (0, 1]
        let b = ((t * CIRCLE_BINS as f64) as usize).min(CIRCLE_BINS - 1);
        bins[b] += w;
    }
    let (mut best, mut least) = (0, f64::INFINITY);
    for (b, &v) in bins.iter().enumerate() {
        if v < least {
            least = v;
            best = b;
        }
    }
    let emptiest = -PI + (best as f64 + 0.5) * TAU / CIRCLE_BINS as f64;
    wrap_angle(emptiest + PI)
}

/// A copy of `belief` with each angle `angles[k]` laid out on
/// (centres[k] - pi, centres[k] + pi] (the same points on the circle).
fn laid_out(belief: &ParticleBelief, angles: &[usize], centres: &[f64]) -> Result<ParticleBelief> {
    let d = belief.dim();
    let mut particles = belief.particles().to_vec();
    for p in particles.chunks_exact_mut(d) {
        for (&i, &c) in angles.iter().zip(centres) {
            p[i] = c + wrap_angle(p[i] - c);
        }
    }
    ParticleBelief::from_parts(particles, d, belief.log_weights().to_vec(), belief.weights().to_vec())
}

impl MapEstimator {
    /// The MAP of a belief whose components `angles` are angles: a mode on
    /// the circle (wrapped to (-pi, pi]), not an average through the cut.
    /// [`Self::estimate`] when `angles` is empty.
    pub fn estimate_on(&self, belief: &ParticleBelief, angles: &[usize]) -> Result<DVector<f64>> {
        check_angles("angle components", angles, belief.dim())?;
        if angles.is_empty() {
            return Ok(self.estimate(belief));
        }
        let centres: Vec<f64> = angles.iter().map(|&i| layout_centre(belief, i)).collect();
        let mut map = self.estimate(&laid_out(belief, angles, &centres)?);
        for &i in angles {
            map[i] = wrap_angle(map[i]);
        }
        Ok(map)
    }
}

impl ParticleBelief {
    /// The weighted scatter about `point` with the differences of the
    /// components `angles` wrapped (the shortest arc):
    /// S = sum_i w_i d_i d_i^T, d_i = x^i - p on the circle where it is one.
    pub fn scatter_about_on(&self, point: &DVector<f64>, angles: &[usize]) -> Result<DMatrix<f64>> {
        check_angles("angle components", angles, self.dim())?;
        if angles.is_empty() {
            return self.scatter_about(point);
        }
        check_len("scatter point", self.dim(), point.len())?;
        check_finite("scatter point", point.as_slice())?;
        let centres: Vec<f64> = angles.iter().map(|&i| point[i]).collect();
        laid_out(self, angles, &centres)?.scatter_about(point)
    }

    /// P(b, r, x_g) on some components: the mass strictly within `radius` of
    /// `goal` measured over the components where `mask` is true (all when it
    /// is empty), the differences of `angles` wrapped.
    pub fn goal_probability_on(&self, goal: &[f64], radius: f64, mask: &[bool], angles: &[usize]) -> Result<f64> {
        let d = self.dim();
        check_len("goal", d, goal.len())?;
        check_finite("goal", goal)?;
        check_angles("angle components", angles, d)?;
        if !mask.is_empty() {
            check_len("goal mask", d, mask.len())?;
        }
        if !(radius > 0.0 && radius.is_finite()) {
            return Err(BeliefPlanError::param("goal radius", radius, "must be finite and > 0"));
        }
        let r2 = radius * radius;
        let mut p = 0.0;
        for (x, w) in self.particles().chunks_exact(d).zip(self.weights()) {
            let mut s = 0.0;
            for j in 0..d {
                if mask.is_empty() || mask[j] {
                    let e = if angles.contains(&j) { wrap_angle(x[j] - goal[j]) } else { x[j] - goal[j] };
                    s += e * e;
                }
            }
            if s < r2 {
                p += w;
            }
        }
        Ok(p.min(1.0) + 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// Particles (x, y, theta) about (1, 2, theta0), theta wrapped.
    fn straddling(theta0: f64, n: usize, seed: u64) -> ParticleBelief {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut p = Vec::with_capacity(3 * n);
        for _ in 0..n {
            let z: [f64; 3] = [rng.sample(StandardNormal), rng.sample(StandardNormal), rng.sample(StandardNormal)];
            p.extend([1.0 + 0.1 * z[0], 2.0 + 0.1 * z[1], wrap_angle(theta0 + 0.2 * z[2])]);
        }
        ParticleBelief::new(p, 3, None).unwrap()
    }

    #[test]
    fn the_map_of_a_belief_straddling_pi_lands_near_pi() {
        for seed in 0..5 {
            let b = straddling(PI - 0.05, 3000, seed);
            let plain = MapEstimator::default().estimate(&b);
            let m = MapEstimator::default().estimate_on(&b, &[2]).unwrap();
            assert!(wrap_angle(m[2] - (PI - 0.05)).abs() < 0.1, "seed {seed}: circular MAP heading {}", m[2]);
            assert!(m[2] > -PI && m[2] <= PI);
            assert!((m[0] - 1.0).abs() < 0.05 && (m[1] - 2.0).abs() < 0.05);
            // The plain estimator sees two half-modes at +-pi; what it returns is not the mode's centre in general.
            let _ = plain;
        }
        // Away from the cut the circular MAP is the ordinary one, shifted by nothing.
        let b = straddling(0.3, 3000, 9);
        let m = MapEstimator::default().estimate_on(&b, &[2]).unwrap();
        let plain = MapEstimator::default().estimate(&b);
        assert!((m - plain).amax() < 1e-9);
    }

    #[test]
    fn scatter_and_goal_probability_wrap_the_heading() {
        let b = straddling(PI, 2000, 3);
        let centre = DVector::from_vec(vec![1.0, 2.0, PI]);
        let s = b.scatter_about_on(&centre, &[2]).unwrap();
        assert!((s[(2, 2)] - 0.04).abs() < 0.01, "heading variance {} (0.2^2 expected)", s[(2, 2)]);
        let naive = b.scatter_about(&centre).unwrap();
        assert!(naive[(2, 2)] > 10.0 * s[(2, 2)], "without wrapping the particles near -pi count as 2 pi away");
        let near_minus_pi = [1.0, 2.0, -PI + 1e-3];
        let p = b.goal_probability_on(&near_minus_pi, 0.5, &[], &[2]).unwrap();
        let p_naive = b.goal_probability_on(&near_minus_pi, 0.5, &[], &[]).unwrap();
        assert!(p > 0.8 && p_naive < 0.7, "{p} {p_naive}");
        let position_only = b.goal_probability_on(&[1.0, 2.0, 0.0], 0.5, &[true, true, false], &[2]).unwrap();
        assert!(position_only > 0.99);
        assert!(b.goal_probability_on(&[1.0, 2.0, 0.0], 0.5, &[true], &[2]).is_err());
        assert!(b.scatter_about_on(&centre, &[3]).is_err());
    }

    #[test]
    fn the_circular_map_does_not_depend_on_the_particles_order() {
        let b = straddling(-PI + 0.02, 1500, 4);
        let d = 3;
        let n = b.len();
        let mut idx: Vec<usize> = (0..n).collect();
        idx.reverse();
        let p: Vec<f64> = idx.iter().flat_map(|&i| b.particle(i).to_vec()).collect();
        let r = ParticleBelief::new(p, d, None).unwrap();
        let e = MapEstimator { grid: true, density_sample: 256, ..MapEstimator::default() };
        let (m1, m2) = (e.estimate_on(&b, &[2]).unwrap(), e.estimate_on(&r, &[2]).unwrap());
        assert!((m1 - m2).amax() < 1e-6);
    }
}
