"""Type stubs of the Rust extension ``beliefplan._core`` (thin bindings; the
public API is the ``beliefplan`` package)."""

from collections.abc import Callable, Sequence
from typing import Any, Literal, Optional, TypedDict, Union, final

import numpy as np
from numpy.typing import NDArray
from typing_extensions import Self

__version__: str
SQP_STATUSES: list[str]

_F64 = NDArray[np.float64]

# The observation models the bindings accept wherever a sensor is asked for.
_Sensor = Union[LightDarkSensor, RangeSensor, BearingSensor, RangeBearingSensor, PythonSensor]
_Dynamics = Union[LinearDynamics, UnicycleDynamics, PythonDynamics]

# The names of the statuses (the Rust SqpStatus and PlattStatus) and QP forms.
_SqpStatus = Literal[
    "solved", "max_iterations", "time_limit", "infeasible", "line_search_failed", "numerical_error", "stalled"
]
_PlattStatus = Literal["solved", "almost_solved", "max_iterations", "infeasible", "numerical_error"]
_QpForm = Literal["condensed", "sparse"]

class _UpdateReport(TypedDict):
    """What one filter update did (a dict at runtime)."""

    ess_fraction: float
    resampled: bool
    log_evidence: float

# ---------------------------------------------------------------- beliefs

@final
class ParticleBelief:
    """A weighted particle set (Rust core). Use `beliefplan.ParticleBelief`."""
    def __new__(cls, particles: _F64, weights: Optional[_F64] = None, log_weights: Optional[_F64] = None) -> Self:
        """Particles (N, d) with linear weights (normalised here) or log-weights, not both; neither gives equal weights."""
    @property
    def particles(self) -> _F64:
        """All particles, (N, d)."""
    @property
    def weights(self) -> _F64:
        """Normalised weights (sum 1)."""
    @property
    def log_weights(self) -> _F64:
        """Normalised log-weights (log-sum-exp 0)."""
    @property
    def n_particles(self) -> int:
        """Number of particles N."""
    @property
    def dim(self) -> int:
        """n_x."""
    def __len__(self) -> int:
        """Number of particles N."""
    def mean(self) -> _F64:
        """Weighted mean."""
    def covariance(self) -> _F64:
        """Weighted covariance about the mean."""
    def scatter_about(self, point: _F64, angles: list[int] = ...) -> _F64:
        """Weighted scatter about `point`: S = sum_i w_i (x^i - p)(x^i - p)^T, the differences of `angles` wrapped."""
    def effective_sample_size(self) -> float:
        """Effective sample size 1 / sum w_i^2, in [1, N]."""
    @staticmethod
    def _restore(particles: _F64, log_weights: _F64, weights: _F64) -> ParticleBelief:
        """Rebuilds a belief exactly from (particles, log_weights, weights) as
        another holds them (pickling; `ParticleBelief::from_parts`)."""
    def map_estimate(self, grid: bool = True, angles: list[int] = ...) -> _F64:
        """The MAP estimate (the mode of the belief); `grid` (default): the binned KDE over all particles (1- to 3-D), False: the sampled estimator; `angles`: components on the circle."""
    def goal_probability(
        self, goal: _F64, radius: float, indices: Optional[list[int]] = None, angles: list[int] = ...
    ) -> float:
        """P(b, r, x_g): the belief mass strictly within distance `radius` of `goal` (over `indices`, `angles` wrapped)."""

# ---------------------------------------------------------------- filter and plant

@final
class ParticleFilter:
    """The bootstrap particle filter; updates a ParticleBelief in place."""
    def __new__(
        cls,
        dynamics: _Dynamics,
        sensor: _Sensor,
        seed: int = 0,
        ess_threshold: float = 0.5,
        scheme: str = "systematic",
        roughening: float = 0.0,
        parallel_threshold: int = 20000,
    ) -> Self:
        """Filter with `seed`; `scheme` is 'systematic', 'stratified', 'residual' or 'multinomial'."""
    def predict(self, belief: ParticleBelief, u: _F64) -> None:
        """x_i <- f(x_i, u, w_i) for every particle."""
    def update(self, belief: ParticleBelief, z: _F64) -> _UpdateReport:
        """Bayesian update with z, resampling when ESS / N < ess_threshold; returns {ess_fraction, resampled, log_evidence}."""
    def step(self, belief: ParticleBelief, u: _F64, z: _F64) -> _UpdateReport:
        """predict(u) then update(z); on error the belief is left as it was."""

@final
class TrueSystem:
    """The simulated true system."""
    def __new__(cls, dynamics: _Dynamics, sensor: _Sensor, state: _F64, seed: int) -> Self:
        """Starts at `state`; `seed` drives process and observation noise."""
    @staticmethod
    def sample_from(dynamics: _Dynamics, sensor: _Sensor, mixture: GaussianMixture, seed: int) -> TrueSystem:
        """Starts at a state drawn from `mixture` with `seed` (which then drives the noise)."""
    @property
    def state(self) -> _F64:
        """The current true state."""
    def step(self, u: _F64) -> _F64:
        """Applies u with process noise; returns the new state."""
    def observe(self) -> _F64:
        """An observation with the sensor's noise."""

@final
class GaussianMixture:
    """A Gaussian mixture to sample initial beliefs from."""
    def __new__(cls, weights: _F64, means: _F64, covariances: _F64) -> Self:
        """`weights` (k), `means` (k, d), `covariances` (k*d, d) stacked row blocks."""
    def sample(self, n: int, seed: int) -> ParticleBelief:
        """N equally weighted particles drawn with `seed`."""
    @property
    def dim(self) -> int:
        """n_x."""

# ---------------------------------------------------------------- models

@final
class LinearDynamics:
    """x' = A x + B u + G w, w ~ N(0, Q)."""
    def __new__(cls, a: _F64, b: _F64, g: _F64, q: _F64) -> Self:
        """Builds the model, checking shapes, finiteness and that Q is symmetric positive semi-definite."""
    @property
    def state_dim(self) -> int:
        """n_x."""
    @property
    def control_dim(self) -> int:
        """n_u."""
    @property
    def process_noise_covariance(self) -> _F64:
        """Covariance of w (noise_dim x noise_dim)."""
    @property
    def angles(self) -> list[int]:
        """The state components that are angles (none)."""
    @property
    def a(self) -> _F64:
        """A (n_x x n_x)."""
    @property
    def b(self) -> _F64:
        """B (n_x x n_u)."""
    @property
    def g(self) -> _F64:
        """G (n_x x noise_dim)."""
    def step(self, x: _F64, u: _F64) -> _F64:
        """Noiseless step f(x, u)."""

@final
class UnicycleDynamics:
    """A unicycle: state (x, y, theta), control (v, omega), x' = x + dt v cos(theta),
    y' = y + dt v sin(theta), theta' = theta + dt omega, plus N(0, Q) on the state."""
    def __new__(cls, dt: float, q: _F64) -> Self:
        """Step `dt` (> 0) and the 3 x 3 process noise covariance `q`."""
    @property
    def state_dim(self) -> int:
        """3."""
    @property
    def control_dim(self) -> int:
        """2."""
    @property
    def dt(self) -> float:
        """The time step."""
    @property
    def angles(self) -> list[int]:
        """The heading's index, [2]."""
    @property
    def process_noise_covariance(self) -> _F64:
        """Q (3 x 3)."""
    def step(self, x: _F64, u: _F64) -> _F64:
        """Noiseless step f(x, u)."""
    def jacobians(self, x: _F64, u: _F64) -> tuple[_F64, _F64]:
        """(A, B) = (df/dx, df/du) at (x, u)."""

@final
class PythonDynamics:
    """A motion model written in Python (see `beliefplan.models`): x' = step(x, u) + w, w ~ N(0, process_noise)."""
    def __new__(
        cls,
        state_dim: int,
        control_dim: int,
        step: Callable[[_F64, _F64], Any],
        jacobians: Callable[[_F64, _F64], tuple[Any, Any]],
        process_noise: Any,
        angles: Sequence[int] = ...,  # ()
    ) -> Self:
        """`step(X, U) -> X'` over rows (M, n_x), (M, n_u); `jacobians(x, u) -> (A, B)`; `process_noise` Q (n_x, n_x); `angles` the heading indices."""
    @property
    def state_dim(self) -> int:
        """n_x."""
    @property
    def control_dim(self) -> int:
        """n_u."""
    @property
    def angles(self) -> list[int]:
        """The state components that are angles."""
    @property
    def process_noise_covariance(self) -> _F64:
        """Q (n_x x n_x)."""
    def step(self, x: _F64, u: _F64) -> _F64:
        """The noiseless step f(x, u) of one state, through the callable (its checks included)."""
    def jacobians(self, x: _F64, u: _F64) -> tuple[_F64, _F64]:
        """(A, B) at (x, u), through the callable (its checks included)."""

@final
class LightDarkSensor:
    """The light-dark sensor: z = x + v, v ~ N(0, I / (1 + gain max(x_axis - offset, 0)))."""
    def __new__(
        cls, dim: int = 2, axis: int = 0, gain: float = 2.0, offset: float = 0.0, dark_extension: str = "clamp"
    ) -> Self:
        """`dim`: state dimension; `axis`: where the light grows; `gain`: slope; `offset`: start of the light; `dark_extension`: 'clamp' or 'tangent'."""
    def noise_covariance(self, x: _F64) -> _F64:
        """Observation noise covariance at x."""
    def information_weight(self, x: _F64) -> _F64:
        """The information weight W(x) of the belief cost."""

@final
class RangeSensor:
    """Ranges to landmarks, z_k = |p - L_k| + v_k, Var v_k = sigma0_k^2 + sigma1_k^2 r_k^2; designed weight w r_k^2."""
    def __new__(
        cls,
        landmarks: _F64,
        sigma0: _F64,
        sigma1: _F64,
        dim: int = 2,
        position: tuple[int, int] = ...,  # (0, 1)
        weight: float = 1.0,
    ) -> Self:
        """`landmarks` (K, 2) with one sigma0, sigma1 each; `weight` w scales the designed R_k = w r_k^2."""
    def information_weight(self, x: _F64) -> _F64:
        """`W(x) = H^T R H` (n_x x n_x)."""

@final
class BearingSensor:
    """Bearings to landmarks (minus a heading when given); designed weight w r_k^power (4: convex on the position)."""
    def __new__(
        cls,
        landmarks: _F64,
        sigma0: _F64,
        sigma1: _F64,
        dim: int = 2,
        position: tuple[int, int] = ...,  # (0, 1)
        heading: Optional[int] = None,
        weight: float = 1.0,
        power: int = 4,
    ) -> Self:
        """`weight` w and `power` (4: the convex R_k = w r_k^4; 2: the paper's printed R_k = w r_k^2, not convex)."""
    def information_weight(self, x: _F64) -> _F64:
        """`W(x) = H^T R H` (n_x x n_x)."""

@final
class RangeBearingSensor:
    """Range and bearing (relative to the heading) to each landmark, z = [ranges, bearings];
    designed weights range_weight r_k^2 and bearing_weight r_k^power."""
    def __new__(
        cls,
        landmarks: _F64,
        sigma0: _F64,
        sigma1: _F64,
        dim: int = 3,
        position: tuple[int, int] = ...,  # (0, 1)
        heading: int = 2,
        range_weight: float = 1.0,
        bearing_weight: float = 1.0,
        power: int = 4,
    ) -> Self:
        """Landmarks (K, 2) with noise std sigma0 + growth sigma1 per landmark."""
    def information_weight(self, x: _F64) -> _F64:
        """`W(x) = H^T R H` (n_x x n_x)."""
    def observe(self, x: _F64) -> _F64:
        """The noiseless observation h(x) (ranges, then bearings in (-pi, pi])."""

@final
class PythonSensor:
    """An observation model written in Python (see `beliefplan.models`): z = observe(x) + v, v ~ N(0, noise_covariance(x))."""
    def __new__(
        cls,
        state_dim: int,
        observation_dim: int,
        observe: Callable[[_F64], Any],
        jacobian: Callable[[_F64], Any],
        noise_covariance: Callable[[_F64], Any],
        cost_weight: Optional[Callable[[_F64], Any]] = None,
        angles: Sequence[int] = ...,  # ()
        vectorized: bool = False,
    ) -> Self:
        """`observe(x) -> z`, `jacobian(x) -> H`, `noise_covariance(x) -> R`; `cost_weight(x)` the designed R of W = H^T R H (default: the noise covariance); `angles` the angle components of z; `vectorized`: every callable takes an (M, n_x) array of states and returns its outputs stacked along a first axis of length M."""
    @property
    def vectorized(self) -> bool:
        """Whether the callables take (M, n_x) arrays of states."""
    @property
    def state_dim(self) -> int:
        """n_x."""
    @property
    def observation_dim(self) -> int:
        """n_z."""
    @property
    def angles(self) -> list[int]:
        """The components of z that are angles."""
    def observe(self, x: _F64) -> _F64:
        """h(x), through the callable (its checks included)."""
    def jacobian(self, x: _F64) -> _F64:
        """H(x), through the callable."""
    def noise_covariance(self, x: _F64) -> _F64:
        """The observation noise covariance at x, through the callable."""
    def cost_weight(self, x: _F64) -> _F64:
        """The designed weight R(x) (the noise covariance by default)."""
    def information_weight(self, x: _F64) -> _F64:
        """W(x) = H^T R H."""
    def log_likelihood(self, x: _F64, z: _F64) -> float:
        """log p(z | x) up to a constant (angle residuals wrapped)."""

@final
class ObstaclePenalty:
    """The obstacle penalty over ellipsoids M exp(-(x - c)^T A (x - c)): their sum (`combination="sum"`, the default: smooth) or the paper's max."""
    def __new__(cls, dim: int, combination: str = "sum") -> Self:
        """An empty penalty over n_x-dimensional states (value 0 until ellipsoids are added); combination "sum" or "max"."""
    @property
    def combination(self) -> str:
        """ "sum" or "max"."""
    def add_from_geometry(
        self,
        center: _F64,
        semi_axes: _F64,
        margin: float,
        axes: Optional[_F64] = None,
        boundary_value: float = 100.0,
        margin_value: float = 1e-6,
    ) -> None:
        """An ellipsoid from centre, semi-axes (along the columns of `axes`, or the coordinate axes), safety margin and the penalty on the boundary / outside the margin."""
    def add_ellipsoid(self, center: _F64, shape: _F64, scale: float) -> None:
        """M exp(-(x - c)^T A (x - c)) with A positive definite."""
    def value(self, x: _F64) -> float:
        """f(x)."""
    @property
    def n_ellipsoids(self) -> int:
        """The number of ellipsoids."""
    @property
    def covariance_scale(self) -> float:
        """The berth: each covering grown by s Sigma_t (sqrt(s) standard deviations); 0 is the paper's MAP penalty."""
    @covariance_scale.setter
    def covariance_scale(self, s: float) -> None: ...
    def values(self, points: _F64) -> _F64:
        """f at each row of `points` (M, n_x)."""
    def expected_under(self, covariance: _F64) -> ObstaclePenalty:
        """The penalty's expectation under x ~ N(m, covariance), as a penalty of m."""
    def grown_by(self, covariance: _F64) -> ObstaclePenalty:
        """The penalty of the obstacles grown by the spread `covariance` (the planner's berth)."""
    def __len__(self) -> int:
        """The number of ellipsoids."""
    def __repr__(self) -> str: ...

# ---------------------------------------------------------------- problem

@final
class Problem:
    """The planning problem (models, goal, weights, bounds)."""
    def __new__(
        cls,
        dynamics: _Dynamics,
        sensor: _Sensor,
        goal: _F64,
        control_weight: _F64,
        u_max: Optional[float] = None,
        control_lower: Optional[_F64] = None,
        control_upper: Optional[_F64] = None,
        information_scale: float = 1.0,
        penalty: Optional[ObstaclePenalty] = None,
        penalty_weight: float = 1.0,
        obstacles: Optional[list[ConvexPolygon]] = None,
        obstacle_margin: float = 0.1,
        position: tuple[int, int] = ...,
        segment_samples: Optional[int] = None,
        goal_indices: Optional[list[int]] = None,
    ) -> Self:
        """A problem with control cost `u^T V u` (V symmetric positive definite); give both control_lower and control_upper, or neither. `obstacles` (the true shapes over the state components `position`) give the two-phase solve its global routes (keeping `obstacle_margin`) and its collision check; `segment_samples` fixes the penalty's samples per segment (default: from the narrowest covering ellipse)."""
    @property
    def state_dim(self) -> int:
        """n_x."""
    @property
    def control_dim(self) -> int:
        """n_u."""
    @property
    def goal(self) -> _F64:
        """The goal state x_g."""
    @property
    def goal_indices(self) -> list[int]:
        """The state components the goal constrains."""
    @property
    def angles(self) -> list[int]:
        """The state components that are angles."""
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
    def with_goal(self, goal: _F64) -> Problem:
        """A copy with another goal."""

# ---------------------------------------------------------------- settings

@final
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
    projected_search: bool
    closed_loop_search: bool
    damping: float
    qp_form: _QpForm
    bound_screening: bool
    riccati_ipm: bool
    exact_curvature: bool
    penalty_continuation: bool
    continuation_growth: float
    continuation_ratio: float
    continuation_tolerance: float
    continuation_stage_iterations: int
    global_routes: int
    all_routes: bool
    parallel_starts: bool
    speculative_start_after: int
    spread_follows_iterate: bool
    reuse_qp_solver: bool
    qp_tolerance: float
    qp_max_iterations: int
    time_limit: Optional[float]
    verbose: bool
    def __new__(
        cls,
        *,
        max_iterations: int = ...,
        tol_stationarity: float = ...,
        tol_feasibility: float = ...,
        tol_complementarity: float = ...,
        line_search_max_steps: int = ...,
        armijo: float = ...,
        projected_search: bool = ...,
        closed_loop_search: bool = ...,
        damping: float = ...,
        qp_form: _QpForm = ...,
        bound_screening: bool = ...,
        riccati_ipm: bool = ...,
        exact_curvature: bool = ...,
        penalty_continuation: bool = ...,
        continuation_growth: float = ...,
        continuation_ratio: float = ...,
        continuation_tolerance: float = ...,
        continuation_stage_iterations: int = ...,
        global_routes: int = ...,
        all_routes: bool = ...,
        parallel_starts: bool = ...,
        speculative_start_after: int = ...,
        spread_follows_iterate: bool = ...,
        reuse_qp_solver: bool = ...,
        qp_tolerance: float = ...,
        qp_max_iterations: int = ...,
        time_limit: Optional[float] = ...,
        verbose: bool = ...,
    ) -> Self:
        """The defaults, with the given fields set; the result is validated."""
    @staticmethod
    def fields() -> list[str]:
        """The field names."""
    @staticmethod
    def doc(name: str) -> str:
        """Field `name`'s documentation, with its default (ValueError for an unknown name)."""
    def __getstate__(self) -> dict[str, Any]:
        """`{field: value}` for every field."""
    def __setstate__(self, state: dict[str, Any], /) -> None:
        """Restores the fields of `state` (validated)."""
    def __reduce__(self) -> tuple[type[SqpSettings], tuple[()], dict[str, Any]]:
        """Pickles as `SqpSettings()` and its state."""
    def __copy__(self) -> SqpSettings: ...
    def __deepcopy__(self, memo: Any, /) -> SqpSettings: ...
    def __eq__(self, other: object, /) -> bool: ...

# ---------------------------------------------------------------- results

@final
class SqpSolution:
    """The outcome of one SQP solve (the Rust `SqpSolution`)."""
    @property
    def controls(self) -> _F64:
        """u_0..u_{K-1}, (K, n_u)."""
    @property
    def states(self) -> _F64:
        """The MAP trajectory x_0..x_K, (K + 1, n_x)."""
    @property
    def cost(self) -> float:
        """The objective at `controls`."""
    @property
    def status(self) -> _SqpStatus:
        """How the solve ended."""
    @property
    def success(self) -> bool:
        """`status == "solved"`."""
    @property
    def message(self) -> str:
        """Why it is not solved (empty when solved)."""
    @property
    def iterations(self) -> int: ...
    @property
    def qp_iterations(self) -> int: ...
    @property
    def clarabel_solves(self) -> int: ...
    @property
    def bound_free_solves(self) -> int: ...
    @property
    def ipm_solves(self) -> int: ...
    @property
    def exact_curvature_steps(self) -> int: ...
    @property
    def kkt_residual(self) -> float: ...
    @property
    def constraint_violation(self) -> float: ...
    @property
    def complementarity(self) -> float: ...
    @property
    def terminal_multiplier(self) -> _F64:
        """The multiplier of x_K = goal, (n_x,)."""
    @property
    def qp_form(self) -> _QpForm: ...
    @property
    def timings(self) -> dict[str, float]:
        """Seconds by part: total, setup, assembly, qp, evaluation."""
    @property
    def solve_time(self) -> float:
        """Seconds in the solver (`timings["total"]`)."""
    @property
    def belief_time(self) -> float:
        """Seconds of the belief's MAP and scatter before the solve (0 for the stages of a two-phase solve)."""

@final
class TwoPhaseSolution:
    """The outcome of the two-phase solve (the Rust `TwoPhaseSolution`)."""
    @property
    def convex(self) -> Optional[SqpSolution]:
        """Phase 1's solution (beta = 0); None when initial controls were given, or without a penalty, or with beta = 0."""
    @property
    def solution(self) -> SqpSolution:
        """The obstacle problem's solution (the last stage of the continuation)."""
    @property
    def penalty_weights(self) -> list[float]:
        """The betas phase 2 solved for (last = the problem's beta)."""
    @property
    def stage_iterations(self) -> list[int]:
        """SQP iterations of each of phase 2's solves."""
    @property
    def total_iterations(self) -> int: ...
    @property
    def total_qp_iterations(self) -> int: ...
    @property
    def total_clarabel_solves(self) -> int: ...
    @property
    def total_bound_free_solves(self) -> int: ...
    @property
    def total_ipm_solves(self) -> int: ...
    @property
    def total_exact_curvature_steps(self) -> int: ...
    @property
    def total_time(self) -> float:
        """Seconds over every solve."""
    @property
    def belief_time(self) -> float:
        """Seconds of the belief's MAP and scatter before the solves."""
    @property
    def candidates(self) -> list[dict[str, Any]]:
        """Every start's phase 2: start ("given", "convex" or "route"), route, length, clearance (the route's distance kept from the obstacles: the margin plus the berth's), status, cost, iterations, collision_free, penalty, within_berth."""
    @property
    def chosen(self) -> int:
        """The index in `candidates` of the plan kept."""
    @property
    def collision_free(self) -> Optional[bool]:
        """The plan's MAP path against the problem's obstacles, segment by segment (None without them)."""
    @property
    def route_time(self) -> float:
        """Seconds spent finding the global routes."""

# ---------------------------------------------------------------- planner

@final
class Planner:
    """The SQP planner for one problem; keeps its workspace between plans."""
    def __new__(cls, problem: Problem, settings: Optional[SqpSettings] = None) -> Self:
        """A solver for `problem` (settings validated here)."""
    def plan(
        self,
        belief: ParticleBelief,
        horizon: int,
        initial_controls: Optional[_F64] = None,
        start: Optional[_F64] = None,
    ) -> SqpSolution:
        """Plans from a belief (its MAP and scatter), or from `start` with the belief's scatter about it."""
    def plan_two_phase(
        self,
        belief: ParticleBelief,
        horizon: int,
        initial_controls: Optional[_F64] = None,
        start: Optional[_F64] = None,
    ) -> TwoPhaseSolution:
        """The two-phase solve (convex problem, then the obstacle problem from its solution, with the penalty continuation)."""
    @property
    def settings(self) -> SqpSettings:
        """A copy of the planner's settings."""

# ---------------------------------------------------------------- Platt baseline

@final
class PlattSolution:
    """A Platt plan and what it cost (the Rust `PlattSolution`); `plan["status"]` reads a field by name too."""
    def __getitem__(self, key: str, /) -> Any:
        """The field `key` (a KeyError for an unknown one)."""
    @property
    def status(self) -> _PlattStatus: ...
    @property
    def success(self) -> bool:
        """`status` is "solved" or "almost_solved"."""
    @property
    def solver_status(self) -> str:
        """Clarabel's own status name."""
    @property
    def controls(self) -> _F64:
        """u_0..u_{K-1}, (K, n_u)."""
    @property
    def states(self) -> _F64:
        """The hypothesis path x_0..x_K, (K + 1, n_x)."""
    @property
    def objective(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def variables(self) -> int: ...
    @property
    def constraint_rows(self) -> int: ...
    @property
    def equality_constraints(self) -> int: ...
    @property
    def inequality_constraints(self) -> int: ...
    @property
    def cone_rows(self) -> int: ...
    @property
    def nonzeros(self) -> int: ...
    @property
    def paper_variables(self) -> int: ...
    @property
    def paper_constraints(self) -> int: ...
    @property
    def primal_residual(self) -> float: ...
    @property
    def dual_residual(self) -> float: ...
    @property
    def gap(self) -> float: ...
    @property
    def max_violation(self) -> float:
        """Largest violation of any constraint at the returned point, from the model."""
    @property
    def matrix_bytes(self) -> int: ...
    @property
    def setup_time(self) -> float: ...
    @property
    def solve_time(self) -> float: ...

@final
class PlattPlanner:
    """Platt's convex receding-horizon planner (WAFR 2012, Problem 1), the comparison method of the paper's Table I, on the light-dark domain (A = B = I, precision 1 + 2 x_1, domain x_1 >= 0)."""
    def __new__(
        cls,
        goal: Optional[_F64] = None,
        u_max: Optional[float] = ...,  # 3.16
        alpha: float = 0.4,
        tolerance: float = 1e-8,
        max_iterations: int = 200,
        max_variables: int = 20000000,
        time_limit: Optional[float] = None,
        a: Optional[_F64] = None,
        b: Optional[_F64] = None,
        axis: int = 0,
        gain: float = 2.0,
        offset: float = 0.0,
        max_memory_mb: float = 8192.0,
    ) -> Self:
        """A planner for x' = A x + B u with the light-dark precision 1 + gain max(x[axis] - offset, 0) (affine on the domain x[axis] >= offset); `max_variables` and `max_memory_mb` (the QP's estimated peak memory, about 1.7 kB per variable) refuse larger QPs with a ValueError, `time_limit` bounds Clarabel's solve (seconds)."""
    def counts(self, n: int, k: int) -> tuple[int, int, int, int]:
        """(variables, equality rows, inequality rows, cone rows) of the QP for N points over K steps."""
    def plan(self, belief: ParticleBelief, horizon: int, hypothesis: Optional[_F64] = None) -> PlattSolution:
        """Plans from `belief` (the hypothesis its MAP, or `hypothesis`)."""

def evaluate_cost(
    problem: Problem,
    belief: ParticleBelief,
    controls: _F64,
    start: Optional[_F64] = None,
    reference: bool = False,
    nominal: Optional[_F64] = None,
) -> tuple[float, _F64]:
    """Cost and gradient of `controls` (K x n_u) from the belief's MAP (or `start`); `reference=True` evaluates the literal per-particle sum; the spread follows the rollout of `nominal` (`controls` by default), held fixed."""

def information_field(sensor: _Sensor, points: _F64) -> _F64:
    """-log10 trace W(x) (floored at 1e-300 inside the log) at each row of `points` (M, n_x)."""

# ---------------------------------------------------------------- geometry

@final
class ConvexPolygon:
    """A validated convex polygon (counter-clockwise), with exact predicates."""
    def __new__(cls, vertices: _F64) -> ConvexPolygon:
        """Validates: >= 3 distinct finite vertices, non-zero area, convex, wound once."""
    @property
    def vertices(self) -> list[list[float]]:
        """The vertices (counter-clockwise, consecutive duplicates removed)."""
    def contains(self, point: _F64) -> bool:
        """True inside or on the boundary (exact)."""
    def segment_intersects(self, a: _F64, b: _F64) -> bool:
        """True when the closed segment a-b touches the polygon (exact)."""
    def inflate(self, margin: float, max_arc_angle: float = ...) -> ConvexPolygon:
        """A convex polygon containing every point within `margin` of this one."""
    def __len__(self) -> int: ...
    def __repr__(self) -> str: ...

def path_collisions(path: _F64, polygons: list[ConvexPolygon]) -> list[tuple[int, int]]:
    """(segment, polygon) index pairs of every segment of `path` (first two columns) that touches a polygon."""

def paths_collisions(paths: list[_F64], polygons: list[ConvexPolygon]) -> list[list[tuple[int, int]]]:
    """`path_collisions` of each path (in parallel)."""

def point_inside(point: _F64, polygons: list[ConvexPolygon]) -> Optional[int]:
    """Index of the first polygon containing `point` (boundary included), or None."""

def global_routes(
    start: _F64,
    goal: _F64,
    polygons: list[ConvexPolygon],
    horizon: Optional[int] = None,
    u_max: Optional[float] = None,
    b: Optional[_F64] = None,
    **settings: Any,
) -> dict[str, Any]:
    """The k best distinct collision-free routes: {routes: [{points, length, signature, and with a horizon waypoints, controls, reachable, max_control_norm, clipped, required_steps}], start_exit, goal_exit, graph_nodes, graph_edges, expansions, truncated, time, memory_bytes}; settings margin, routes, max_arc_angle, clearance_slack, max_length_ratio, max_expansions, endpoints."""
