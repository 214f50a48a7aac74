//! The planning problem: models, goal, weights and control bounds (the data
//! of the paper's inner-loop problem, eq. (main Problem_1)), independent of
//! the belief and the horizon, which change at every replan.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use crate::constraints::ControlSet;
use crate::cost::StatePenalty;
use crate::error::{check_finite, check_len, BeliefPlanError, Result};
use crate::geometry::ObstacleMap;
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
    /// The goal's components: x_K[i] = goal[i] where `goal_mask[i]` (all by default).
    goal_mask: Vec<bool>,
    control_weight: DMatrix<f64>,
    controls: ControlSet,
    information_scale: f64,
    penalties: Vec<Arc<dyn StatePenalty>>,
    penalty_weight: f64,
    segment_samples: Option<usize>,
    obstacle_map: Option<Arc<ObstacleMap>>,
}

/// The most sub-samples of a segment the automatic rule chooses.
pub const MAX_AUTO_SEGMENT_SAMPLES: usize = 64;
/// Whether an unset segment sampling is chosen from the penalties' features
/// (on: a plan cannot jump over a thin obstacle between two states; off, the
/// paper's penalty at the states alone, with 1 sample).
const AUTO_SEGMENT_SAMPLES: bool = true;
/// The most sub-samples of a segment a problem accepts.
pub const MAX_SEGMENT_SAMPLES: usize = 1024;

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
            goal_mask: vec![true; nx],
            control_weight,
            controls: ControlSet::unbounded(nu),
            information_scale: 1.0,
            penalties: Vec::new(),
            penalty_weight: 1.0,
            segment_samples: None,
            obstacle_map: None,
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
        self.controls = self.controls.with_ball(u_max)?;
        Ok(self)
    }

    /// Box bounds lower <= u_t <= upper (each entry may be infinite on one side).
    pub fn with_control_box(mut self, lower: DVector<f64>, upper: DVector<f64>) -> Result<Self> {
        self.controls = self.controls.with_rectangle(lower, upper)?;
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

    /// Evaluates the penalties at `m` points of every segment between
    /// consecutive MAP states (x_{t-1} + j/m (x_t - x_{t-1}), j = 1..m-1,
    /// each weighted 1/m) besides the states themselves, so that a step
    /// cannot jump over an obstacle between two time steps. 1: at the states
    /// only (the paper, the default).
    pub fn with_segment_samples(mut self, m: usize) -> Result<Self> {
        if !(1..=MAX_SEGMENT_SAMPLES).contains(&m) {
            return Err(BeliefPlanError::param("segment samples", m, format!("must be in 1..={MAX_SEGMENT_SAMPLES}")));
        }
        self.segment_samples = Some(m);
        Ok(self)
    }

    /// The true obstacles (polygons over two state components): the two-phase
    /// solve starts from global routes around them and reports whether each
    /// plan's MAP path is clear of them, segment by segment.
    pub fn with_obstacle_map(mut self, map: ObstacleMap) -> Result<Self> {
        let (i, j) = map.position();
        let nx = self.state_dim();
        if i >= nx || j >= nx {
            return Err(BeliefPlanError::param(
                "obstacle map position",
                format!("({i}, {j})"),
                format!("must index the {nx} state components"),
            ));
        }
        self.obstacle_map = Some(Arc::new(map));
        Ok(self)
    }

    pub fn obstacle_map(&self) -> Option<&ObstacleMap> {
        self.obstacle_map.as_deref()
    }

    /// The sub-samples per segment set by [`Self::with_segment_samples`], if any.
    pub fn segment_samples(&self) -> Option<usize> {
        self.segment_samples
    }

    /// The sub-samples per segment for a solve whose longest step is
    /// `step_length` (on the obstacle map's position components when there
    /// is a map): the set value, else (`AUTO_SEGMENT_SAMPLES`) ceil(2 L / feature) for the
    /// smallest feature any penalty resolves, with L the one-step reach of
    /// the dynamics under u_max when known, else `step_length` (at most
    /// [`MAX_AUTO_SEGMENT_SAMPLES`]; 1 without penalties).
    pub fn segment_samples_for(&self, step_length: f64) -> usize {
        if let Some(m) = self.segment_samples {
            return m;
        }
        if !AUTO_SEGMENT_SAMPLES {
            return 1;
        }
        let feature = self.penalties.iter().filter_map(|p| p.feature_size()).fold(f64::INFINITY, f64::min);
        if !(feature.is_finite() && feature > 0.0) {
            return 1;
        }
        let reach = self.u_max().and_then(|u| self.dynamics.reach_bound(1, u)).unwrap_or(step_length);
        let m = (2.0 * reach / feature).ceil();
        if m.is_finite() {
            (m as usize).clamp(1, MAX_AUTO_SEGMENT_SAMPLES)
        } else {
            MAX_AUTO_SEGMENT_SAMPLES
        }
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
    /// The set every control must lie in.
    pub fn control_set(&self) -> &ControlSet {
        &self.controls
    }
    /// The norm bound |u_t|_2 <= u_max, if any.
    pub fn u_max(&self) -> Option<f64> {
        self.controls.ball().map(|b| b.radius())
    }
    pub fn control_lower(&self) -> Option<&DVector<f64>> {
        self.controls.rectangle().map(|r| r.lower())
    }
    pub fn control_upper(&self) -> Option<&DVector<f64>> {
        self.controls.rectangle().map(|r| r.upper())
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

    /// A goal on some components only: the terminal constraint, the goal
    /// probability and the success test use `indices` (distinct, at least
    /// one); the goal's other entries are ignored. An angle component
    /// ([`Dynamics::angles`]) is met on the circle.
    pub fn with_goal_indices(mut self, indices: &[usize]) -> Result<Self> {
        let nx = self.state_dim();
        if indices.is_empty() {
            return Err(BeliefPlanError::param("goal indices", "[]", "need at least one state component"));
        }
        crate::models::angle::check_angles("goal indices", indices, nx)?;
        self.goal_mask = (0..nx).map(|i| indices.contains(&i)).collect();
        Ok(self)
    }

    /// Which components the goal constrains.
    pub fn goal_mask(&self) -> &[bool] {
        &self.goal_mask
    }

    /// The components the goal constrains, in increasing order.
    pub fn goal_indices(&self) -> Vec<usize> {
        (0..self.goal_mask.len()).filter(|&i| self.goal_mask[i]).collect()
    }

    /// True when the goal constrains every component.
    pub fn goal_is_full(&self) -> bool {
        self.goal_mask.iter().all(|&m| m)
    }

    /// The state components that are angles (the dynamics').
    pub fn angles(&self) -> &[usize] {
        self.dynamics.angles()
    }

    /// `out = goal - x` on the goal's components (the shortest arc on an
    /// angle), 0 on the others: the terminal constraint's residual.
    pub fn goal_residual(&self, x: &[f64], out: &mut [f64]) {
        for (i, (o, (g, xi))) in out.iter_mut().zip(self.goal.iter().zip(x)).enumerate() {
            *o = if self.goal_mask[i] { g - xi } else { 0.0 };
        }
        for &i in self.dynamics.angles() {
            out[i] = crate::models::angle::wrap_angle(out[i]);
        }
    }

    /// |goal - x|_2 over the goal's components ([`Self::goal_residual`]).
    pub fn goal_distance(&self, x: &[f64]) -> f64 {
        let mut r = vec![0.0; x.len()];
        self.goal_residual(x, &mut r);
        r.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    /// Replaces the goal (for example between replans or in a sweep).
    pub fn set_goal(&mut self, goal: DVector<f64>) -> Result<()> {
        check_len("goal", self.state_dim(), goal.len())?;
        check_finite("goal", goal.as_slice())?;
        self.goal = goal;
        Ok(())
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
        p.control_set().project(&mut u);
        assert!(u[0] <= 0.5 + 1e-12);
        assert!((u[0] * u[0] + u[1] * u[1]).sqrt() <= 1.0 + 1e-12);
    }
}
