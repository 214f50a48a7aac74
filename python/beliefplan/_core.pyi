"""Type stubs of the Rust extension ``beliefplan._core`` (thin bindings; the
public API is the ``beliefplan`` package)."""

from typing import Any, Optional, Union

import numpy as np
from numpy.typing import NDArray

__version__: str

F64 = NDArray[np.float64]

# The observation models the bindings accept wherever a sensor is asked for.
_Sensor = Union[LightDarkSensor, RangeSensor, BearingSensor]

# ---------------------------------------------------------------- beliefs

class ParticleBelief:
    """A weighted particle set (Rust core). Use `beliefplan.ParticleBelief`."""
    def __init__(self, particles: F64, weights: Optional[F64] = None, log_weights: Optional[F64] = None) -> None:
        """Particles (N, d) with linear weights (normalised here) or log-weights, not both; neither gives equal weights."""
    @property
    def particles(self) -> F64:
        """All particles, (N, d)."""
    @property
    def weights(self) -> F64:
        """Normalised weights (sum 1)."""
    @property
    def log_weights(self) -> F64:
        """Normalised log-weights (log-sum-exp 0)."""
    @property
    def n_particles(self) -> int:
        """Number of particles N."""
    @property
    def dim(self) -> int:
        """n_x."""
    def __len__(self) -> int:
        """Number of particles N."""
    def mean(self) -> F64:
        """Weighted mean."""
    def covariance(self) -> F64:
        """Weighted covariance about the mean."""
    def scatter_about(self, point: F64) -> F64:
        """Weighted scatter about `point`: S = sum_i w_i (x^i - p)(x^i - p)^T."""
    def effective_sample_size(self) -> float:
        """Effective sample size 1 / sum w_i^2, in [1, N]."""
    def map_estimate(self) -> F64:
        """The MAP estimate (the mode of the belief) with default settings."""
    def goal_probability(self, goal: F64, radius: float) -> float:
        """P(b, r, x_g): the belief mass strictly within distance `radius` of `goal`."""

# ---------------------------------------------------------------- filter and plant

class ParticleFilter:
    """The bootstrap particle filter; updates a ParticleBelief in place."""
    def __init__(
        self,
        dynamics: LinearDynamics,
        sensor: _Sensor,
        seed: int = 0,
        ess_threshold: float = 0.5,
        scheme: str = "systematic",
        roughening: float = 0.0,
        parallel_threshold: int = 20000,
    ) -> None:
        """Filter with `seed`; `scheme` is 'systematic', 'stratified', 'residual' or 'multinomial'."""
    def predict(self, belief: ParticleBelief, u: F64) -> None:
        """x_i <- f(x_i, u, w_i) for every particle."""
    def update(self, belief: ParticleBelief, z: F64) -> dict[str, Any]:
        """Bayesian update with z, resampling when ESS / N < ess_threshold; returns {ess_fraction, resampled, log_evidence}."""
    def step(self, belief: ParticleBelief, u: F64, z: F64) -> dict[str, Any]:
        """predict(u) then update(z); on error the belief is left as it was."""

class TrueSystem:
    """The simulated true system."""
    def __init__(self, dynamics: LinearDynamics, sensor: _Sensor, state: F64, seed: int) -> None:
        """Starts at `state`; `seed` drives process and observation noise."""
    @staticmethod
    def sample_from(dynamics: LinearDynamics, sensor: _Sensor, mixture: GaussianMixture, seed: int) -> TrueSystem:
        """Starts at a state drawn from `mixture` with `seed` (which then drives the noise)."""
    @property
    def state(self) -> F64:
        """The current true state."""
    def step(self, u: F64) -> F64:
        """Applies u with process noise; returns the new state."""
    def observe(self) -> F64:
        """An observation with the sensor's noise."""

class GaussianMixture:
    """A Gaussian mixture to sample initial beliefs from."""
    def __init__(self, weights: F64, means: F64, covariances: F64) -> None:
        """`weights` (k), `means` (k, d), `covariances` (k*d, d) stacked row blocks."""
    def sample(self, n: int, seed: int) -> ParticleBelief:
        """N equally weighted particles drawn with `seed`."""
    @property
    def dim(self) -> int:
        """n_x."""

# ---------------------------------------------------------------- models

class LinearDynamics:
    """x' = A x + B u + G w, w ~ N(0, Q)."""
    def __init__(self, a: F64, b: F64, g: F64, q: F64) -> None:
        """Builds the model, checking shapes, finiteness and that Q is symmetric positive semi-definite."""
    @property
    def state_dim(self) -> int:
        """n_x."""
    @property
    def control_dim(self) -> int:
        """n_u."""
    @property
    def process_noise_covariance(self) -> F64:
        """Covariance of w (noise_dim x noise_dim)."""
    def step(self, x: F64, u: F64) -> F64:
        """Noiseless step f(x, u)."""

class LightDarkSensor:
    """The light-dark sensor: z = x + v, v ~ N(0, I / (1 + gain max(x_axis - offset, 0)))."""
    def __init__(
        self, dim: int = 2, axis: int = 0, gain: float = 2.0, offset: float = 0.0, dark_extension: str = "clamp"
    ) -> None:
        """`dim`: state dimension; `axis`: where the light grows; `gain`: slope; `offset`: start of the light; `dark_extension`: 'clamp' or 'tangent'."""
    def noise_covariance(self, x: F64) -> F64:
        """Observation noise covariance at x."""
    def information_weight(self, x: F64) -> F64:
        """The information weight W(x) of the belief cost."""

class RangeSensor:
    """Ranges to landmarks, z_k = |p - L_k| + v_k, Var v_k = sigma0_k^2 + sigma1_k^2 r_k^2; designed weight w r_k^2."""
    def __init__(
        self,
        landmarks: F64,
        sigma0: F64,
        sigma1: F64,
        dim: int = 2,
        position: tuple[int, int] = (0, 1),
        weight: float = 1.0,
    ) -> None:
        """`landmarks` (K, 2) with one sigma0, sigma1 each; `weight` w scales the designed R_k = w r_k^2."""
    def information_weight(self, x: F64) -> F64:
        """`W(x) = H^T R H` (n_x x n_x)."""

class BearingSensor:
    """Bearings to landmarks (minus a heading when given); designed weight w r_k^power (4: convex on the position)."""
    def __init__(
        self,
        landmarks: F64,
        sigma0: F64,
        sigma1: F64,
        dim: int = 2,
        position: tuple[int, int] = (0, 1),
        heading: Optional[int] = None,
        weight: float = 1.0,
        power: int = 4,
    ) -> None:
        """`weight` w and `power` (4: the convex R_k = w r_k^4; 2: the paper's printed R_k = w r_k^2, not convex)."""
    def information_weight(self, x: F64) -> F64:
        """`W(x) = H^T R H` (n_x x n_x)."""

class ObstaclePenalty:
    """The obstacle penalty over ellipsoids M exp(-(x - c)^T A (x - c)): their sum (`combination="sum"`, the default: smooth) or the paper's max."""
    def __init__(self, dim: int, combination: str = "sum") -> None:
        """An empty penalty over n_x-dimensional states (value 0 until ellipsoids are added); combination "sum" or "max"."""
    @property
    def combination(self) -> str:
        """ "sum" or "max"."""
    def add_from_geometry(
        self,
        center: F64,
        semi_axes: F64,
        margin: float,
        axes: Optional[F64] = None,
        boundary_value: float = 100.0,
        margin_value: float = 1e-6,
    ) -> None:
        """An ellipsoid from centre, semi-axes (along the columns of `axes`, or the coordinate axes), safety margin and the penalty on the boundary / outside the margin."""
    def add_ellipsoid(self, center: F64, shape: F64, scale: float) -> None:
        """M exp(-(x - c)^T A (x - c)) with A positive definite."""
    def value(self, x: F64) -> float:
        """f(x)."""
    @property
    def n_ellipsoids(self) -> int:
        """The number of ellipsoids."""
    @property
    def covariance_scale(self) -> float:
        """s in E[f(x)], x ~ N(x_map, s Sigma_t): 0 is the paper's MAP penalty."""
    @covariance_scale.setter
    def covariance_scale(self, s: float) -> None: ...
    def expected_under(self, covariance: F64) -> ObstaclePenalty:
        """The penalty's expectation under x ~ N(m, covariance), as a penalty of m."""
    def __len__(self) -> int:
        """The number of ellipsoids."""
    def __repr__(self) -> str: ...

# ---------------------------------------------------------------- problem

class Problem:
    """The planning problem (models, goal, weights, bounds)."""
    def __init__(
        self,
        dynamics: LinearDynamics,
        sensor: _Sensor,
        goal: F64,
        control_weight: F64,
        u_max: Optional[float] = None,
        control_lower: Optional[F64] = None,
        control_upper: Optional[F64] = None,
        information_scale: float = 1.0,
        penalty: Optional[ObstaclePenalty] = None,
        penalty_weight: float = 1.0,
    ) -> None:
        """A problem with control cost `u^T V u` (V symmetric positive definite); give both control_lower and control_upper, or neither."""
    @property
    def state_dim(self) -> int:
        """n_x."""
    @property
    def control_dim(self) -> int:
        """n_u."""
    @property
    def goal(self) -> F64:
        """The goal state x_g."""
    @property
    def u_max(self) -> Optional[float]:
        """The bound on every control's Euclidean norm, |u_t|_2 <= u_max (a second-order cone), or None."""
    def with_information_scale(self, scale: float) -> Problem:
        """A copy with the information (belief) term scaled (0: the baseline that ignores it)."""
    def with_penalty_weight(self, beta: float) -> Problem:
        """A copy with the penalty weight beta (0: the convex problem, 1: with obstacles)."""
    @property
    def penalty_weight(self) -> float:
        """The penalty weight beta."""
    @property
    def has_penalty(self) -> bool:
        """Whether the problem has an obstacle penalty."""
    def with_goal(self, goal: F64) -> Problem:
        """A copy with another goal."""

# ---------------------------------------------------------------- settings

class SqpSettings:
    """SQP settings; every keyword is a field of the Rust `SqpSettings`."""

    # The fields are read and written through __getattr__ / __setattr__ (an
    # unknown or invalid value raises ValueError and leaves the settings as
    # they were); SqpSettings.fields() lists them.
    max_iterations: int
    tol_stationarity: float
    tol_feasibility: float
    tol_complementarity: float
    line_search_max_steps: int
    armijo: float
    qp_form: str
    bound_screening: bool
    exact_curvature: bool
    penalty_continuation: bool
    continuation_growth: float
    continuation_ratio: float
    reuse_qp_solver: bool
    qp_tolerance: float
    qp_max_iterations: int
    time_limit: Optional[float]
    verbose: bool
    def __init__(self, **kwargs: Any) -> None:
        """The defaults, with the given fields set; the result is validated."""
    @staticmethod
    def fields() -> list[str]:
        """The field names."""
    def __repr__(self) -> str: ...
    def __eq__(self, other: object) -> bool: ...

# ---------------------------------------------------------------- planner

class Planner:
    """The SQP planner for one problem; keeps its workspace between plans."""
    def __init__(self, problem: Problem, settings: Optional[SqpSettings] = None) -> None:
        """A solver for `problem` (settings validated here)."""
    def plan(
        self, belief: ParticleBelief, horizon: int, initial_controls: Optional[F64] = None, start: Optional[F64] = None
    ) -> dict[str, Any]:
        """Plans from a belief (its MAP and scatter), or from `start` with the belief's scatter about it; returns a dict of the solution's fields."""
    def plan_two_phase(
        self, belief: ParticleBelief, horizon: int, initial_controls: Optional[F64] = None, start: Optional[F64] = None
    ) -> dict[str, Any]:
        """The two-phase solve (convex problem, then the obstacle problem from its solution, with the penalty continuation); returns {convex (None when initial_controls are given, or without a penalty or with beta = 0), solution, penalty_weights, stage_iterations, total_iterations, totals (iterations, qp_iterations, clarabel_solves, bound_free_solves, exact_curvature_steps over every solve), total_time, belief_time}."""
    @property
    def settings(self) -> SqpSettings:
        """A copy of the planner's settings."""

# ---------------------------------------------------------------- Platt baseline

class PlattPlanner:
    """Platt's convex receding-horizon planner (WAFR 2012, Problem 1), the comparison method of the paper's Table I, on the light-dark domain (A = B = I, precision 1 + 2 x_1, domain x_1 >= 0)."""
    def __init__(
        self,
        goal: Optional[F64] = None,
        u_max: Optional[float] = 3.16,
        alpha: float = 0.4,
        tolerance: float = 1e-8,
        max_iterations: int = 200,
        max_variables: int = 20000000,
        time_limit: Optional[float] = None,
        a: Optional[F64] = None,
        b: Optional[F64] = None,
        axis: int = 0,
        gain: float = 2.0,
        offset: float = 0.0,
    ) -> None:
        """A planner for x' = A x + B u with the light-dark precision 1 + gain max(x[axis] - offset, 0) (affine on the domain x[axis] >= offset); `max_variables` refuses larger QPs with a ValueError, `time_limit` bounds Clarabel's solve (seconds)."""
    def counts(self, n: int, k: int) -> tuple[int, int, int, int]:
        """(variables, equality rows, inequality rows, cone rows) of the QP for N points over K steps."""
    def plan(self, belief: ParticleBelief, horizon: int, hypothesis: Optional[F64] = None) -> dict[str, Any]:
        """Plans from `belief` (the hypothesis its MAP, or `hypothesis`); a dict of the solution."""

def evaluate_cost(
    problem: Problem, belief: ParticleBelief, controls: F64, start: Optional[F64] = None, reference: bool = False
) -> tuple[float, F64]:
    """Cost and gradient of `controls` (K x n_u) from the belief's MAP (or `start`); `reference=True` evaluates the literal per-particle sum."""

# ---------------------------------------------------------------- geometry (helper E)

class ConvexPolygon:
    """A validated convex polygon (counter-clockwise), with exact predicates."""
    def __init__(self, vertices: F64) -> None:
        """Validates: >= 3 distinct finite vertices, non-zero area, convex, wound once."""
    @property
    def vertices(self) -> list[list[float]]:
        """The vertices (counter-clockwise, consecutive duplicates removed)."""
    def contains(self, point: F64) -> bool:
        """True inside or on the boundary (exact)."""
    def segment_intersects(self, a: F64, b: F64) -> bool:
        """True when the closed segment a-b touches the polygon (exact)."""
    def inflate(self, margin: float, max_arc_angle: float = 0.7853981633974483) -> ConvexPolygon:
        """A convex polygon containing every point within `margin` of this one."""
    def __len__(self) -> int: ...
    def __repr__(self) -> str: ...

def path_collisions(path: F64, polygons: list[ConvexPolygon]) -> list[tuple[int, int]]:
    """(segment, polygon) index pairs of every segment of `path` (first two columns) that touches a polygon."""

def paths_collisions(paths: list[F64], polygons: list[ConvexPolygon]) -> list[list[tuple[int, int]]]:
    """`path_collisions` of each path (in parallel)."""

def point_inside(point: F64, polygons: list[ConvexPolygon]) -> Optional[int]:
    """Index of the first polygon containing `point` (boundary included), or None."""

def global_routes(
    start: F64,
    goal: F64,
    polygons: list[ConvexPolygon],
    horizon: Optional[int] = None,
    u_max: Optional[float] = None,
    b: Optional[F64] = None,
    **settings: Any,
) -> dict[str, Any]:
    """The k best distinct collision-free routes: {routes: [{points, length, signature, and with a horizon waypoints, controls, reachable, max_control_norm, clipped, required_steps}], start_exit, goal_exit, graph_nodes, graph_edges, expansions, truncated, time, memory_bytes}; settings margin, routes, max_arc_angle, clearance_slack, max_length_ratio, max_expansions, endpoints."""
