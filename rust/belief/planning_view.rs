//! The planner's view of a belief: the MAP and the scatter about it, or the
//! scatter about a given start.

use nalgebra::DVector;

use super::{MapEstimator, ParticleBelief};
use crate::cost::BeliefMoments;
use crate::error::{check_len, BeliefPlanError, Result};

/// The moments a plan starts from: the belief's MAP (default estimator) and
/// its scatter, or, with `start`, the scatter about `start`. The belief must
/// have the problem's `state_dim`, and `start` as many entries. The
/// components `angles` are angles (the MAP on the circle, wrapped differences).
pub fn planning_moments(belief: &ParticleBelief, state_dim: usize, start: Option<DVector<f64>>, angles: &[usize]) -> Result<BeliefMoments> {
    if belief.dim() != state_dim {
        return Err(BeliefPlanError::shape("belief dimension", state_dim, belief.dim()));
    }
    match start {
        Some(s) => {
            check_len("start", belief.dim(), s.len())?;
            let scatter = belief.scatter_about_on(&s, angles)?;
            Ok(BeliefMoments { map: s, scatter })
        }
        None => BeliefMoments::from_belief_on(belief, &MapEstimator::default(), angles),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn belief() -> ParticleBelief {
        ParticleBelief::new(vec![0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 1.0, 1.0], 2, None).unwrap()
    }

    #[test]
    fn map_or_start_and_shape_errors() {
        let b = belief();
        let m = planning_moments(&b, 2, None, &[]).unwrap();
        let reference = BeliefMoments::from_belief(&b, &MapEstimator::default());
        assert_eq!(m.map, reference.map);
        assert_eq!(m.scatter, reference.scatter);
        let start = DVector::from_vec(vec![0.5, -1.0]);
        let m = planning_moments(&b, 2, Some(start.clone()), &[]).unwrap();
        assert_eq!(m.map, start);
        assert_eq!(m.scatter, b.scatter_about(&start).unwrap());
        assert!(planning_moments(&b, 3, None, &[]).unwrap_err().to_string().contains("belief dimension"));
        assert!(planning_moments(&b, 2, Some(DVector::zeros(3)), &[]).unwrap_err().to_string().contains("start"));
    }
}
