"""Your own robot from Python: motion and sensor models written as Python
callables, usable wherever the built-in ones are (``plan``, ``Planner``,
``ParticleFilter``, ``TrueSystem``, ``run``), and :meth:`Scenario.replace`,
which puts them into a scenario.

>>> import numpy as np
>>> import beliefplan as bp
>>> sc = bp.load_scenario("light-dark")
>>> walk = bp.PythonDynamics(
...     2, 2, lambda X, U: X + U, lambda x, u: (np.eye(2), np.eye(2)), sc.process_noise
... )
>>> bp.plan(sc.replace(dynamics=walk), sc.initial_belief(seed=0)).status
'solved'

``PythonDynamics(state_dim, control_dim, step, jacobians, process_noise, angles=())``
    ``step(X, U) -> X'`` vectorised over rows: X (M, n_x) and U (M, n_u) float
    arrays (U the same control in every row), X' (M, n_x). ``jacobians(x, u)
    -> (A, B)`` for one state (n_x,) and control (n_u,): A (n_x, n_x), B
    (n_x, n_u). ``process_noise``: the (n_x, n_x) covariance Q of the noise
    added to the state (x' = step(x, u) + w, w ~ N(0, Q)). ``angles``: the
    state components that are headings (the filter and the true system wrap
    them to (-pi, pi], the belief's MAP and scatter treat them on the circle).
    The planner calls ``step`` (with M = 1) and ``jacobians`` along the MAP
    trajectory, and differences the Jacobians for the dynamics' curvature;
    the filter's prediction calls ``step`` once per step for all particles.

``PythonSensor(state_dim, observation_dim, observe, jacobian, noise_covariance, cost_weight=None, angles=(), vectorized=False)``
    ``observe(x) -> z`` (n_z,), ``jacobian(x) -> H`` (n_z, n_x),
    ``noise_covariance(x) -> R`` (n_z, n_z), symmetric positive definite (the
    filter's likelihood and the simulated sensor). ``cost_weight(x)``: the
    designed weight R(x) of the planner's information weight W = H^T R H,
    which must grow where the sensor is poor (the cost trace(W Sigma) steers
    the plan to where W is small). By default it is ``noise_covariance``
    itself, the light-dark convention (docs/method.md, decision 4); note that
    the inverse (the Fisher information) would steer the plan away from good
    sensing. dW/dx and the cost's derivatives are taken by central
    differences of W (steps 1e-5 and 1e-4 times max(|x_m|, 1)). ``angles``:
    the components of z that are angles; their residuals are wrapped to
    (-pi, pi] in the likelihood, and the simulated observations too.
    ``vectorized=True``: every callable takes an (M, n_x) array of states and
    returns its outputs stacked, (M, n_z), (M, n_z, n_x) or (M, n_z, n_z).
    The filter then weighs all particles in one call of ``observe`` and one
    of ``noise_covariance`` (instead of one of each per particle), and the
    planner evaluates W at a stage's 1 + n_x (n_x + 1) difference points in
    one call of ``jacobian`` and one of ``cost_weight``.

Errors: a callable that raises, returns the wrong shape or returns NaN / inf
makes the call that ran it (a plan, a filter step, a true-system step or
observation) raise ``ValueError`` naming it, e.g. ``PythonDynamics.step
raised ZeroDivisionError: division by zero`` (the exception as ``__cause__``)
or ``PythonDynamics.jacobians returned A of shape (2, 3), expected (3, 3)``;
the filter's belief is left unchanged.

The callables run with the GIL held, one call at a time: threads planning with
the same Python model take turns in it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from . import _core
from .scenario import (
    DynamicsSpec,
    GoalSpec,
    ObstacleSpec,
    Scenario,
    ScenarioError,
    SensorSpec,
    _build_planner,
    _penalty_levels,
)

__all__ = ["PythonDynamics", "PythonSensor", "ReplacedScenario"]

PythonDynamics = _core.PythonDynamics
PythonSensor = _core.PythonSensor

#: The scenario files' kind of each core model.
_DYNAMICS_KINDS = {"LinearDynamics": "linear", "UnicycleDynamics": "unicycle", "PythonDynamics": "python"}
_SENSOR_KINDS = {
    "LightDarkSensor": "light-dark",
    "RangeSensor": "range",
    "BearingSensor": "bearing",
    "RangeBearingSensor": "range-bearing",
    "PythonSensor": "python",
}


@dataclasses.dataclass(frozen=True, eq=False)
class ReplacedScenario(Scenario):
    """A scenario whose models :meth:`Scenario.replace` changed. It holds
    Python objects its TOML does not describe, so it does not pickle or
    deep-copy (``TypeError``), and :func:`beliefplan.evaluate` (whose workers
    rebuild the scenario from its TOML) refuses it. ``replaced_models`` holds
    the (dynamics, sensor) set by ``replace`` (None: the TOML's); a further
    ``replace`` keeps them."""

    replaced_models: tuple[Any, Any] = dataclasses.field(default=(None, None), repr=False)

    def __reduce__(self):
        raise TypeError(
            f"scenario {self.name!r} has models set by Scenario.replace, which its TOML does not describe: "
            "it cannot be pickled or deep-copied; rebuild it where it is needed "
            "(load_scenario(...).replace(dynamics=..., sensor=...))"
        )

    def __copy__(self) -> ReplacedScenario:
        return dataclasses.replace(self)


def _kind(model: Any, kinds: dict[str, str], what: str) -> str:
    name = type(model).__name__
    if name not in kinds or type(model) is not getattr(_core, name):
        raise ScenarioError(f"{what} must be one of beliefplan's models ({', '.join(kinds)}), got {name}")
    return kinds[name]


def _dynamics_spec(sc: Scenario, model: Any) -> DynamicsSpec:
    kind = _kind(model, _DYNAMICS_KINDS, "dynamics")
    for key in ("state_dim", "control_dim"):
        got, want = getattr(model, key), getattr(sc, key)
        if got != want:
            raise ScenarioError(f"{sc.name}: the dynamics' {key} is {got}, the scenario's is {want}")
    q = np.array(model.process_noise_covariance, dtype=float)
    if kind == "linear":
        return DynamicsSpec(model.a, model.b, model.g, q, model)
    return DynamicsSpec(None, None, np.eye(sc.state_dim), q, model, kind=kind, dt=getattr(model, "dt", None))


def _sensor_spec(sc: Scenario, model: Any) -> SensorSpec:
    kind = _kind(model, _SENSOR_KINDS, "sensor")
    n = getattr(model, "state_dim", sc.state_dim)  # built-in sensors: the core checks it
    if n != sc.state_dim:
        raise ScenarioError(f"{sc.name}: the sensor's state_dim is {n}, the scenario's is {sc.state_dim}")
    return SensorSpec(kind, model)


def replace_models(sc: Scenario, dynamics: Any = None, sensor: Any = None) -> ReplacedScenario:
    """:meth:`Scenario.replace`: ``sc`` with other models, its problem rebuilt."""
    dyn_spec = sc.dynamics_spec if dynamics is None else _dynamics_spec(sc, dynamics)
    sen_spec = sc.sensor_spec if sensor is None else _sensor_spec(sc, sensor)
    goal = GoalSpec(sc.goal, sc.goal_radius, sc.goal_threshold, sc.goal_indices)
    obstacles_t = sc.data.get("obstacles", {})
    if sc.obstacles:
        margin = _penalty_levels(sc.path, obstacles_t)[0]
        obstacles = ObstacleSpec(
            list(sc.obstacles), sc.penalty, sc.obstacle_max_aspect, margin, obstacles_t.get("segment_samples")
        )
    else:
        obstacles = ObstacleSpec([], None, sc.obstacle_max_aspect)
    planner = _build_planner(sc.path, sc.data["planner"], dyn_spec, sen_spec, goal, obstacles)
    fields = {f.name: getattr(sc, f.name) for f in dataclasses.fields(sc)}
    fields.update(
        problem=planner.problem,
        dynamics=dyn_spec.model,
        sensor=sen_spec.model,
        dynamics_spec=dyn_spec,
        sensor_spec=sen_spec,
        replaced_models=(dynamics, sensor),
    )
    return ReplacedScenario(**fields)
