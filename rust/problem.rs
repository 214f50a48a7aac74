//! The planning problem: models, goal, weights and control bounds (the data
//! of the paper's inner-loop problem, eq. (main Problem_1)), independent of
//! the belief and the horizon, which change at every replan.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use crate::cost::StatePenalty;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::models::dynamics::check_pd;
use crate::models::{Dynamics, InformationModel};

/// Everything about the problem that does not change between replans.
///
/// Cost of a control sequence u_0..u_{K-1} from MAP state x_0:
/// `J = sum_{t=1..K} [ rho * trace(W(x_t) Sigma_t) + beta * sum_p pen_p(x_t) ]
///      + sum_{t=0..K-1} u_t^T V u_t`,
/// subject to x_K = goal, |u_t|_2 <= u_max and lower <= u_t <= upper.
#[derive(Debug, Clone)]
pub struct PlanningProblem {
    dynamics: Arc<dyn Dynamics>,
    information: Arc<dyn InformationModel>,
    goal: DVector<f64>,
    control_weight: DMatrix<f64>,
    u_max: Option<f64>,
    control_lower: Option<DVector<f64>>,
    control_upper: Option<DVector<f64>>,
    information_scale: f64,
    penalties: Vec<Arc<dyn StatePenalty>>,
    penalty_weight: f64,
}

impl PlanningProblem {
    /// A problem with control cost `u^T V u` (V symmetric positive definite).
    pub fn new(
        dynamics: Arc<dyn Dynamics>,
        information: Arc<dyn InformationModel>,
        goal: DVector<f64>,
        control_weight: DMatrix<f64>,
    ) -> Result<Self> {
        let nx = dynamics.state_dim();
        let nu = dynamics.control_dim();
        if information.state_dim() != nx {
            return Err(BeliefPlanError::shape("observation model state dimension", nx, information.state_dim()));
        }
        check_len("goal", nx, goal.len())?;
        check_finite("goal", goal.as_slice())?;
        if control_weight.nrows() != nu || control_weight.ncols() != nu {
            return Err(BeliefPlanError::shape(
                "control weight V",
                format!("{nu}x{nu}"),
                format!("{}x{}", control_weight.nrows(), control_weight.ncols()),
            ));
        }
        check_finite("control weight V", control_weight.as_slice())?;
        check_pd("control weight V", &control_weight)?;
        Ok(Self {
            dynamics,
            information,
            goal,
            control_weight,
            u_max: None,
            control_lower: None,
            control_upper: None,
            information_scale: 1.0,
            penalties: Vec::new(),
            penalty_weight: 1.0,
        })
    }

    /// The paper's light-dark problem with the NOTES.md defaults: A = B = G = I,
    /// process noise 1e-4 I, the light-dark sensor, goal (0, 0), V = 0.065 I,
    /// |u_t| <= 3.16.
    pub fn light_dark() -> Result<Self> {
        Self::new(
            Arc::new(crate::models::LinearDynamics::light_dark(1e-4)?),
            Arc::new(crate::models::LightDarkSensor::paper()),
            DVector::zeros(2),
            DMatrix::identity(2, 2) * 0.065,
        )?
        .with_control_bound(3.16)
    }

    /// Bounds every control's Euclidean norm: |u_t|_2 <= u_max (a second-order cone).
    pub fn with_control_bound(mut self, u_max: f64) -> Result<Self> {
        if !(u_max > 0.0 && u_max.is_finite()) {
            return Err(BeliefPlanError::param("u_max", u_max, "must be finite and > 0"));
        }
        self.u_max = Some(u_max);
        Ok(self)
    }

    /// Box bounds lower <= u_t <= upper (each entry may be infinite on one side).
    pub fn with_control_box(mut self, lower: DVector<f64>, upper: DVector<f64>) -> Result<Self> {
        let nu = self.dynamics.control_dim();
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
        self.control_lower = Some(lower);
        self.control_upper = Some(upper);
        Ok(self)
    }

    /// Scales the belief (information) term: 1 is the paper's cost, 0 drops it
    /// (a minimum-energy path to the goal, the baseline that ignores information).
    pub fn with_information_scale(mut self, scale: f64) -> Result<Self> {
        if !(scale >= 0.0 && scale.is_finite()) {
            return Err(BeliefPlanError::param("information scale", scale, "must be finite and >= 0"));
        }
        self.information_scale = scale;
        Ok(self)
    }

    /// Adds a state penalty (for example an obstacle penalty) evaluated at
    /// every MAP state x_1..x_K, weighted by [`Self::with_penalty_weight`].
    pub fn with_penalty(mut self, penalty: Arc<dyn StatePenalty>) -> Result<Self> {
        if penalty.state_dim() != self.dynamics.state_dim() {
            return Err(BeliefPlanError::shape("state penalty dimension", self.dynamics.state_dim(), penalty.state_dim()));
        }
        self.penalties.push(penalty);
        Ok(self)
    }

    /// The paper's beta: 0 ignores the penalties (the convex problem), 1 uses them.
    pub fn with_penalty_weight(mut self, beta: f64) -> Result<Self> {
        if !(beta >= 0.0 && beta.is_finite()) {
            return Err(BeliefPlanError::param("penalty weight beta", beta, "must be finite and >= 0"));
        }
        self.penalty_weight = beta;
        Ok(self)
    }

    /// Sets beta in place (the two-phase solve and its continuation).
    pub fn set_penalty_weight(&mut self, beta: f64) -> Result<()> {
        if !(beta >= 0.0 && beta.is_finite()) {
            return Err(BeliefPlanError::param("penalty weight beta", beta, "must be finite and >= 0"));
        }
        self.penalty_weight = beta;
        Ok(())
    }

    pub fn dynamics(&self) -> &dyn Dynamics {
        self.dynamics.as_ref()
    }
    pub fn information(&self) -> &dyn InformationModel {
        self.information.as_ref()
    }
    pub fn dynamics_arc(&self) -> Arc<dyn Dynamics> {
        self.dynamics.clone()
    }
    pub fn information_arc(&self) -> Arc<dyn InformationModel> {
        self.information.clone()
    }
    pub fn goal(&self) -> &DVector<f64> {
        &self.goal
    }
    pub fn control_weight(&self) -> &DMatrix<f64> {
        &self.control_weight
    }
    pub fn u_max(&self) -> Option<f64> {
        self.u_max
    }
    pub fn control_lower(&self) -> Option<&DVector<f64>> {
        self.control_lower.as_ref()
    }
    pub fn control_upper(&self) -> Option<&DVector<f64>> {
        self.control_upper.as_ref()
    }
    pub fn information_scale(&self) -> f64 {
        self.information_scale
    }
    pub fn penalties(&self) -> &[Arc<dyn StatePenalty>] {
        &self.penalties
    }
    pub fn penalty_weight(&self) -> f64 {
        self.penalty_weight
    }
    pub fn state_dim(&self) -> usize {
        self.dynamics.state_dim()
    }
    pub fn control_dim(&self) -> usize {
        self.dynamics.control_dim()
    }

    /// Replaces the goal (for example between replans or in a sweep).
    pub fn set_goal(&mut self, goal: DVector<f64>) -> Result<()> {
        check_len("goal", self.state_dim(), goal.len())?;
        check_finite("goal", goal.as_slice())?;
        self.goal = goal;
        Ok(())
    }

    /// Projects one control onto the box and the norm ball (alternating
    /// projections; exact when the box contains 0).
    pub(crate) fn project_control(&self, u: &mut [f64]) {
        for _ in 0..50 {
            let mut moved = false;
            if let (Some(lo), Some(hi)) = (&self.control_lower, &self.control_upper) {
                for i in 0..u.len() {
                    let c = u[i].clamp(lo[i], hi[i]);
                    moved |= c != u[i];
                    u[i] = c;
                }
            }
            if let Some(umax) = self.u_max {
                let norm = u.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm > umax {
                    let s = umax / norm;
                    u.iter_mut().for_each(|v| *v *= s);
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{LightDarkSensor, LinearDynamics};

    fn problem() -> PlanningProblem {
        PlanningProblem::light_dark().unwrap()
    }

    #[test]
    fn validates_parameters() {
        assert!(problem().with_control_bound(0.0).is_err());
        assert!(problem().with_control_bound(f64::INFINITY).is_err());
        assert!(problem().with_information_scale(-1.0).is_err());
        let bad_v = PlanningProblem::new(
            Arc::new(LinearDynamics::light_dark(1e-4).unwrap()),
            Arc::new(LightDarkSensor::paper()),
            DVector::zeros(2),
            DMatrix::zeros(2, 2),
        );
        assert!(bad_v.is_err(), "V = 0 is not positive definite");
        let bad_goal = PlanningProblem::new(
            Arc::new(LinearDynamics::light_dark(1e-4).unwrap()),
            Arc::new(LightDarkSensor::paper()),
            DVector::zeros(3),
            DMatrix::identity(2, 2),
        );
        assert!(matches!(bad_goal, Err(BeliefPlanError::Shape { .. })));
        let lo = DVector::from_vec(vec![1.0, 0.0]);
        let hi = DVector::from_vec(vec![0.0, 1.0]);
        assert!(problem().with_control_box(lo, hi).is_err());
    }

    #[test]
    fn projection_lands_in_ball_and_box() {
        let p = problem()
            .with_control_bound(1.0)
            .unwrap()
            .with_control_box(DVector::from_vec(vec![-0.5, -2.0]), DVector::from_vec(vec![0.5, 2.0]))
            .unwrap();
        let mut u = [3.0, 4.0];
        p.project_control(&mut u);
        assert!(u[0] <= 0.5 + 1e-12);
        assert!((u[0] * u[0] + u[1] * u[1]).sqrt() <= 1.0 + 1e-12);
    }
}
