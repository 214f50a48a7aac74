"""The closed loop (the paper's Algorithm 1 and its RHC loop): plan, apply the
first control, observe, update the belief with the particle filter, replan,
until the belief is at the goal, P(b, r, x_goal) >= w_th.

The planners, the filter and the belief's MAP, scatter and goal probability
run in the Rust core. This module holds the policies (:class:`Policy`: when to
replan, over which horizon, from which warm start), the horizon rules and the
loop that sequences them; Platt's replanning test (:func:`platt_information`)
is evaluated here, with the scatter from the core and the light-dark precision
along the plan in NumPy.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from . import _core
from .belief import ParticleBelief
from .filter import ParticleFilter, TrueSystem
from .filter_config import FilterConfig
from .geometry import point_inside
from .planning import MAX_HORIZON, Planner
from .scenario import LightDarkSpec, Scenario, goal_distance, load_scenario

__all__ = [
    "HORIZON_POLICIES",
    "POLICIES",
    "BeliefPolicy",
    "DeviationHorizon",
    "Execution",
    "FilterConfig",
    "HorizonPolicyName",
    "HorizonRule",
    "MapEstimate",
    "Plan",
    "PlanFailed",
    "PlattPolicy",
    "Policy",
    "PolicyName",
    "RecedingHorizon",
    "RunResult",
    "RunStatus",
    "ShrinkingHorizon",
    "TerminalPhase",
    "platt_information",
    "run",
]

HORIZON_POLICIES = ("shrinking", "receding", "deviation")
POLICIES = ("belief", "baseline", "platt")
#: The closed loop's policies, its horizon policies and how a run ends.
PolicyName = Literal["belief", "baseline", "platt"]
HorizonPolicyName = Literal["shrinking", "receding", "deviation"]
RunStatus = Literal["goal_reached", "step_limit", "plan_failed", "filter_failed"]


@dataclass(repr=False)
class RunResult:
    """History of one closed-loop run (arrays over time steps).

    Attributes
    ----------
    status : str
        ``goal_reached`` (the stopping rule fired), ``step_limit``,
        ``plan_failed`` or ``filter_failed``; ``message`` says why.
    true_states, map_estimates : ndarray, shape (T + 1, n_x)
        The simulated robot's state and the belief's MAP at each step.
    controls : ndarray, shape (T, n_u)
    goal_probability, ess : ndarray, shape (T + 1,)
        P(b, r, goal) and ESS / N after each filter update.
    plans : list of ndarray, shape (K + 1, n_x)
        The MAP trajectory of every plan made; ``plan_steps`` the step each
        was made at, ``plan_times`` its time in seconds, ``plan_statuses``
        its solver status (``solved``, or ``max_iterations``, ``time_limit``,
        ...: the loop executes an unconverged plan's controls, and says so;
        ``unconverged_plans`` counts them).
    particle_snapshots : dict
        ``{step: (particles, weights)}`` at the steps ``run(record_particles=...)`` asked for.
    terminal_step : int or None
        The step at which the belief policy's terminal phase began (its plans
        from then on with the belief term off; ``run(terminal_phase=...)``),
        None when it did not.
    success, reached, collisions, final_true_error, final_estimate_error, control_effort
        Derived properties (see each).
    """

    scenario: str
    policy: PolicyName
    horizon_policy: HorizonPolicyName | None
    seed: int
    status: RunStatus
    message: str
    true_states: np.ndarray
    map_estimates: np.ndarray
    controls: np.ndarray
    goal_probability: np.ndarray
    ess: np.ndarray
    plan_times: np.ndarray
    plan_steps: np.ndarray
    plans: list = field(default_factory=list)
    plan_statuses: list = field(default_factory=list)
    goal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    goal_radius: float = 0.0
    #: The components the goal constrains (empty: all) and the angle components.
    goal_indices: tuple = ()
    angles: tuple = ()
    wall_time: float = 0.0
    obstacles: list = field(default_factory=list, repr=False)
    #: {step: (particles (N, n_x), weights (N,))} at the steps asked for by ``record_particles``.
    particle_snapshots: dict = field(default_factory=dict, repr=False)
    terminal_step: int | None = None

    @property
    def steps(self) -> int:
        return int(self.controls.shape[0])

    @property
    def unconverged_plans(self) -> int:
        """Plans executed whose solver status is not ``solved``."""
        return sum(st != "solved" for st in self.plan_statuses)

    @property
    def reached(self) -> bool:
        """The stopping rule fired (the belief says the robot is at the goal)."""
        return self.status == "goal_reached"

    def _distance(self, a: np.ndarray, b: np.ndarray) -> float:
        """|a - b| over the goal's components, angles on the circle."""
        return float(goal_distance(a, b, self.goal_indices, self.angles)[0])

    @property
    def final_true_error(self) -> float:
        """|x_true - x_goal| at the stop, over the goal's components (a unicycle's position)."""
        return self._distance(self.true_states[-1], self.goal)

    @property
    def final_estimate_error(self) -> float:
        """|x_map - x_true| at the stop, over the goal's components: how wrong the belief's estimate is."""
        return self._distance(self.map_estimates[-1], self.true_states[-1])

    @property
    def success(self) -> bool:
        """Stopped by the rule with the true state inside the goal region (and,
        with obstacles, no collision of the true path)."""
        return self.reached and self.final_true_error < self.goal_radius and self.collisions == 0

    @property
    def collisions(self) -> int:
        """Segments of the true state path that touch an obstacle (true geometry)."""
        from .geometry import path_collisions

        return len({t for t, _ in path_collisions(self.true_states, self.obstacles)}) if self.obstacles else 0

    @property
    def control_effort(self) -> float:
        """sum_t |u_t|^2."""
        return float(np.sum(self.controls**2))

    def __repr__(self) -> str:
        return (
            f"RunResult(scenario={self.scenario!r}, policy={self.policy!r}, status={self.status!r}, "
            f"steps={self.steps}, success={self.success}, final_true_error={self.final_true_error:.4f}, "
            f"final_estimate_error={self.final_estimate_error:.4f}, plans={len(self.plans)}, "
            f"unconverged_plans={self.unconverged_plans}, "
            f"wall_time={self.wall_time * 1e3:.1f} ms)"
        )


# ---------------------------------------------------------------- plans and policies


@dataclass(frozen=True)
class Plan:
    """A plan a policy made: ``controls`` (K, n_u), the ``states`` (K + 1, n_x)
    it expects (the MAP trajectory, or Platt's hypothesis), its ``horizon`` K,
    the seconds it took and the solver's ``status`` (``solved``, or why the
    plan executed is not a converged one: ``max_iterations``, ``time_limit``,
    ...)."""

    controls: np.ndarray
    states: np.ndarray
    horizon: int
    seconds: float
    status: str = "solved"
    #: Made in the belief policy's terminal phase (the belief term off; :func:`run`).
    terminal: bool = False


@dataclass(frozen=True)
class MapEstimate:
    """The belief's MAP at one step (estimated once per step) and the seconds the estimate took."""

    state: np.ndarray
    seconds: float

    @classmethod
    def of(cls, belief: ParticleBelief, angles=()) -> MapEstimate:
        t0 = time.perf_counter()
        state = belief.map_estimate(angles=angles)
        return cls(state, time.perf_counter() - t0)


class PlanFailed(RuntimeError):
    """A policy could not make a plan; the message says why."""


class Execution:
    """The plan being executed and how many of its controls have been applied."""

    def __init__(self) -> None:
        self.plan: Plan | None = None
        self.used = 0

    @property
    def remaining(self) -> np.ndarray | None:
        """The controls not applied yet (None without a plan or when it is used up)."""
        if self.plan is None or self.used >= len(self.plan.controls):
            return None
        return self.plan.controls[self.used :]

    def start(self, plan: Plan) -> None:
        self.plan, self.used = plan, 0

    def next_control(self) -> np.ndarray:
        if self.plan is None or self.used >= len(self.plan.controls):
            raise RuntimeError("no control left to apply: the policy made no plan")
        u = self.plan.controls[self.used]
        self.used += 1
        return u


class Policy(Protocol):
    """What the closed loop asks of a policy at each step: a new plan (or None
    to keep executing the current one), then the control to apply."""

    def plan(self, belief: ParticleBelief, estimate: MapEstimate) -> Plan | None:
        """A new plan from this step's belief and MAP, or None; raises :class:`PlanFailed`."""
        ...

    def control(self) -> np.ndarray:
        """The next control of the plan being executed."""
        ...


class HorizonRule(Protocol):
    """When the belief policies replan and how: ``(K, warm start or None)``, or None to keep executing."""

    def request(
        self, execution: Execution, estimate: MapEstimate, k_full: int
    ) -> tuple[int, np.ndarray | None] | None: ...


class ShrinkingHorizon:
    """Replans at every step over K, K-1, ... 1 (warm-started by the rest of
    the last plan), then over K again."""

    def request(self, execution: Execution, estimate: MapEstimate, k_full: int) -> tuple[int, np.ndarray | None] | None:
        if execution.plan is None or execution.plan.horizon <= 1:
            return k_full, None
        return execution.plan.horizon - 1, execution.remaining


class RecedingHorizon:
    """Replans at every step over K, warm-started by the rest of the last plan
    padded with its last control."""

    def request(self, execution: Execution, estimate: MapEstimate, k_full: int) -> tuple[int, np.ndarray | None] | None:
        rest = execution.remaining
        if rest is None or execution.plan is None:
            return k_full, None
        pad = np.repeat(execution.plan.controls[-1:], execution.used, axis=0)
        return k_full, np.vstack([rest, pad])


class DeviationHorizon:
    """Executes the plan; replans over K when the MAP leaves the plan's
    expected state by more than ``tolerance`` or the plan is used up."""

    def __init__(self, tolerance: float) -> None:
        self.tolerance = tolerance

    def request(self, execution: Execution, estimate: MapEstimate, k_full: int) -> tuple[int, np.ndarray | None] | None:
        if execution.plan is not None and execution.remaining is not None:
            expected = execution.plan.states[execution.used]
            if np.linalg.norm(estimate.state - expected) <= self.tolerance:
                return None
        return k_full, None


def _belief_policy(sc, policy: str, settings, rule: HorizonRule, cfg, terminal_phase: bool) -> BeliefPolicy:
    """The belief or baseline policy of :func:`run`; the belief policy with its terminal phase unless it is off."""
    planner = Planner(sc, settings, information_scale=0.0 if policy == "baseline" else None)
    terminal = None
    if policy == "belief" and terminal_phase:
        terminal_planner = Planner(sc, settings, information_scale=0.0)
        terminal = TerminalPhase(terminal_planner, sc.goal, sc.goal_indices, sc.angles, cfg.radius)
    return BeliefPolicy(planner, rule, cfg.k_full, terminal)


def _horizon_rule(name: str, deviation_tolerance: float) -> HorizonRule:
    if name == "shrinking":
        return ShrinkingHorizon()
    if name == "receding":
        return RecedingHorizon()
    return DeviationHorizon(deviation_tolerance)


class TerminalPhase:
    """When the belief policy's terminal phase begins: a plan is ending (one
    control left) with the MAP within ``radius`` of the goal (over the goal's
    components, angles on the circle) without the stopping rule having fired.
    From then on the policy plans with ``planner`` (the belief term off: the
    minimum-energy path to the goal's centre, which then holds still while
    the filter integrates the measurements). It needs plans that end: the
    shrinking and deviation horizon rules; under the receding rule (K at
    every step) a plan never has one control left, and the phase does not
    begin. The paper's cost foresees no measurement update (its spread
    Phi S Phi^T), so a plan made at the goal cannot see that staying
    localises: it leaves on another loop through the information and loses
    the localisation on the way back (docs/method.md, "The terminal phase")."""

    def __init__(self, planner: Planner, goal: np.ndarray, indices, angles, radius: float) -> None:
        self.planner, self.radius = planner, radius
        self.goal, self.indices, self.angles = np.asarray(goal, dtype=float), tuple(indices), tuple(angles)

    def arrived(self, execution: Execution, estimate: MapEstimate) -> bool:
        rest = execution.remaining
        if execution.plan is None or rest is None or len(rest) > 1:
            return False
        return bool(goal_distance(estimate.state, self.goal, self.indices, self.angles)[0] <= self.radius)


class BeliefPolicy:
    """The SQP planner (the paper's cost, or the baseline without the belief
    term) under a horizon rule. A plan is tried warm-started, then cold, then
    over the full horizon (a shrunk horizon can be too short after the MAP
    jumps). With ``terminal``, the belief policy's terminal phase
    (:class:`TerminalPhase`): once it begins, every plan is the terminal
    phase's planner's."""

    def __init__(self, planner: Planner, rule: HorizonRule, k_full: int, terminal: TerminalPhase | None = None) -> None:
        self.planner, self.rule, self.k_full = planner, rule, k_full
        self.execution = Execution()
        self.terminal = terminal
        self.in_terminal_phase = False

    def plan(self, belief: ParticleBelief, estimate: MapEstimate) -> Plan | None:
        if self.terminal is not None and not self.in_terminal_phase and self.terminal.arrived(self.execution, estimate):
            self.in_terminal_phase = True
            self.planner = self.terminal.planner
        request = self.rule.request(self.execution, estimate, self.k_full)
        if request is None:
            return None
        k, warm = request
        if warm is not None and warm.shape[0] != k:
            warm = None
        attempts: list[tuple[int, np.ndarray | None]] = [(k, warm)] if warm is not None else []
        attempts += [(k, None)] + ([(self.k_full, None)] if k != self.k_full else [])
        res, errors = None, []
        for k_try, warm_try in attempts:
            try:
                res = self.planner.plan(belief, k_try, initial_controls=warm_try, start=estimate.state)
            except ValueError as e:  # e.g. the goal is out of reach in k_try steps
                errors.append(str(e))
                res = None
                continue
            k = k_try
            if res.success:
                break
        if (
            res is None
            or not np.all(np.isfinite(res.controls))
            or res.status in ("infeasible", "numerical_error", "stalled")
        ):
            raise PlanFailed(errors[-1] if res is None else f"{res.status}: {res.message}")
        # The plan's time includes the belief pass (this step's MAP estimate and the scatter).
        seconds = res.solve_time + res.belief_time + estimate.seconds
        plan = Plan(res.controls, res.states, k, seconds, res.status, terminal=self.in_terminal_phase)
        self.execution.start(plan)
        return plan

    def control(self) -> np.ndarray:
        return self.execution.next_control()


class PlattPolicy:
    """Platt's Algorithm 1: plan by Problem 1 with the MAP as the hypothesis,
    execute while the remaining plan's information per step
    (:func:`platt_information`) stays at or above ``replan_ratio`` times its
    value when planned, then replan over the plan's remaining steps (its
    hypothesis arrives on time), over K once a plan is used up or when the
    shorter horizon fails."""

    def __init__(self, planner: _core.PlattPlanner, sensor: LightDarkSpec, k_full: int, replan_ratio: float) -> None:
        self.planner, self.k_full, self.replan_ratio = planner, k_full, replan_ratio
        self.precision = (sensor.axis, sensor.gain, sensor.offset)
        self.execution = Execution()
        self.information_at_plan = 0.0

    def _information(self, belief: ParticleBelief, controls: np.ndarray, estimate: MapEstimate) -> float:
        return platt_information(belief, controls, *self.precision, hypothesis=estimate.state)

    def plan(self, belief: ParticleBelief, estimate: MapEstimate) -> Plan | None:
        rest = self.execution.remaining
        if rest is not None:
            info = self._information(belief, rest, estimate)
            if not info < self.replan_ratio * self.information_at_plan:
                return None
        k_platt = len(rest) if rest is not None else self.k_full
        d, why = None, ""
        for k_try in dict.fromkeys([k_platt, self.k_full]):
            try:
                d = self.planner.plan(belief._core, k_try, estimate.state)
            except ValueError as e:
                d, why = None, str(e)
                continue
            if d["success"] and np.all(np.isfinite(d["controls"])):
                break
            why, d = f"{d['status']} ({d['solver_status']})", None
        if d is None:
            raise PlanFailed(why)
        plan = Plan(d["controls"], d["states"], len(d["controls"]), d["setup_time"] + d["solve_time"], str(d["status"]))
        self.execution.start(plan)
        self.information_at_plan = self._information(belief, plan.controls, estimate)
        return plan

    def control(self) -> np.ndarray:
        return self.execution.next_control()


def _platt_policy(sc: Scenario, k_full: int, replan_ratio: float) -> PlattPolicy:
    """Platt's planner for a light-dark scenario (the model its Problem 1 needs)."""
    ld = sc.sensor_spec.light_dark
    if ld is None or sc.obstacles:
        raise ValueError(
            "the platt policy needs a light-dark sensor and no obstacles (its Problem 1 is a QP "
            f"only for an affine precision); scenario {sc.name!r} has a {sc.sensor_spec.kind!r} sensor"
            + (" and obstacles" if sc.obstacles else "")
        )
    a, b = sc.dynamics_spec.a, sc.dynamics_spec.b
    if (
        a is None
        or b is None
        or a.shape != b.shape
        or not (np.array_equal(a, np.eye(len(a))) and np.array_equal(b, np.eye(len(b))))
    ):
        raise ValueError(
            "the platt policy needs A = B = I (its replanning rule propagates the support points "
            f"by the controls alone); scenario {sc.name!r} has other dynamics"
        )
    planner = _core.PlattPlanner(goal=sc.goal, u_max=sc.u_max, a=a, b=b, axis=ld.axis, gain=ld.gain, offset=ld.offset)
    return PlattPolicy(planner, ld, k_full, replan_ratio)


def platt_information(
    belief: ParticleBelief,
    controls,
    axis: int = 0,
    gain: float = 2.0,
    offset: float = 0.0,
    *,
    hypothesis: np.ndarray | None = None,
) -> float:
    """The information term of Platt's objective for the remaining plan,
    per step: (1/T) sum_i w_i |x^1 - x^i|^2 sum_tau (1 + gain (x^1_tau[axis] - offset)),
    x^1 the belief's MAP (or ``hypothesis``; A = B = I). Algorithm 1 replans
    when it falls below a fraction of its value when the plan was made."""
    controls = np.asarray(controls, dtype=float)
    if controls.shape[0] == 0:
        return 0.0
    x1 = belief.map_estimate() if hypothesis is None else np.asarray(hypothesis, dtype=float)
    spread = float(np.trace(belief.scatter_about(x1)))  # sum_i w_i |x^i - x^1|^2, in the core
    path = x1 + np.cumsum(controls, axis=0)
    prec = 1.0 + gain * np.maximum(path[:, axis] - offset, 0.0)
    return spread * float(prec.sum()) / controls.shape[0]


# ---------------------------------------------------------------- the loop


def _is_int(value: Any, minimum: int) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and bool(value >= minimum)


def _check_choice(name: str, value: str, allowed: Iterable[str]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


@dataclass(frozen=True)
class _LoopConfig:
    """The validated arguments of :func:`run`."""

    k_full: int
    max_steps: int
    radius: float
    threshold: float
    seed: int
    record: frozenset[int]


def _validate(
    sc: Scenario,
    *,
    policy: str,
    horizon_policy: str,
    horizon: Any,
    max_steps: Any,
    goal_radius: float | None,
    goal_threshold: float | None,
    platt_replan_ratio: float,
    deviation_tolerance: float,
    seed: Any,
    record_particles: Iterable[Any],
    terminal_phase: Any = True,
) -> _LoopConfig:
    """Checks :func:`run`'s arguments, each named in its error."""
    _check_choice("policy", policy, POLICIES)
    if not isinstance(terminal_phase, (bool, np.bool_)):
        raise TypeError(f"terminal_phase must be True or False, got {terminal_phase!r}")
    _check_choice("horizon_policy", horizon_policy, HORIZON_POLICIES)
    k_full = sc.horizon if horizon is None else horizon
    if not _is_int(k_full, 1) or k_full > MAX_HORIZON:
        raise ValueError(f"horizon must be an integer in 1..{MAX_HORIZON}, got {k_full!r}")
    if not _is_int(max_steps, 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    radius = sc.goal_radius if goal_radius is None else float(goal_radius)
    if not (radius > 0 and np.isfinite(radius)):
        raise ValueError(f"goal_radius must be > 0, got {radius}")
    threshold = sc.goal_threshold if goal_threshold is None else float(goal_threshold)
    if not (0 < threshold < 1):
        raise ValueError(f"goal_threshold must be in (0, 1), got {threshold}")
    if not (0 < platt_replan_ratio < 1):
        raise ValueError(f"platt_replan_ratio must be in (0, 1), got {platt_replan_ratio}")
    if not (deviation_tolerance > 0):
        raise ValueError(f"deviation_tolerance must be > 0, got {deviation_tolerance}")
    if not _is_int(seed, 0) or seed >= 2**64:
        raise ValueError(f"seed must be an integer in 0..2**64 - 1, got {seed!r}")
    record = []
    for step in record_particles:
        if not _is_int(step, 0):
            raise ValueError(f"record_particles must hold step numbers >= 0, got {step!r}")
        record.append(int(step))
    return _LoopConfig(int(k_full), int(max_steps), radius, threshold, int(seed), frozenset(record))


def _particle_filter(sc: Scenario, config: FilterConfig | None, seed: int) -> ParticleFilter:
    """The loop's filter, with ``config`` (the scenario's ``[filter]`` when None)."""
    fc = sc.filter if config is None else config
    if not isinstance(fc, FilterConfig):
        raise TypeError(f"filter must be a beliefplan.FilterConfig, got {type(fc).__name__}")
    return ParticleFilter(sc, seed, ess_threshold=fc.ess_threshold, scheme=fc.scheme, roughening=fc.roughening)


def _true_start(sc: Scenario, state) -> np.ndarray | None:
    """:func:`run`'s ``true_start`` checked: n_x finite values outside the obstacles (None: drawn)."""
    if state is None:
        return None
    x = np.asarray(state, dtype=float)
    if x.shape != (sc.state_dim,) or not np.all(np.isfinite(x)):
        raise ValueError(f"true_start must hold {sc.state_dim} finite values, got {np.asarray(state).tolist()!r}")
    hit = point_inside(x[:2], sc.obstacles) if sc.obstacles else None
    if hit is not None:
        raise ValueError(f"true_start {x.tolist()} is inside obstacle {hit}")
    return x


class _History:
    """What the loop records, step by step."""

    def __init__(self, truth: TrueSystem, belief: ParticleBelief, estimate: MapEstimate, sc: Scenario, radius: float):
        self.true_states = [truth.state]
        self.maps = [estimate.state]
        self.probs = [sc.goal_probability(belief, radius)]
        self.ess = [min(1.0, belief.effective_sample_size() / belief.n_particles)]
        self.controls: list[np.ndarray] = []
        self.plans: list[np.ndarray] = []
        self.plan_times: list[float] = []
        self.plan_steps: list[int] = []
        self.plan_statuses: list[str] = []
        self.snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.terminal_step: int | None = None

    def add_plan(self, plan: Plan, step: int) -> None:
        if plan.terminal and self.terminal_step is None:
            self.terminal_step = step
        self.plans.append(plan.states)
        self.plan_times.append(plan.seconds)
        self.plan_steps.append(step)
        self.plan_statuses.append(plan.status)

    def add_step(self, x: np.ndarray, u: np.ndarray, x_map: np.ndarray, prob: float, ess: float) -> None:
        self.true_states.append(x)
        self.controls.append(u)
        self.maps.append(x_map)
        self.probs.append(prob)
        self.ess.append(ess)

    def snapshot(self, step: int, belief: ParticleBelief) -> None:
        self.snapshots[step] = (belief.particles.copy(), belief.weights.copy())


def _simulate(
    sc: Scenario, policy: Policy, belief: ParticleBelief, truth: TrueSystem, pf: ParticleFilter, cfg: _LoopConfig
) -> tuple[_History, RunStatus, str]:
    """Plan, apply, observe, filter, until the stopping rule, a failure or the step limit: (history, status, message)."""
    estimate = MapEstimate.of(belief, sc.angles)
    hist = _History(truth, belief, estimate, sc, cfg.radius)
    if 0 in cfg.record:
        hist.snapshot(0, belief)
    for t in range(cfg.max_steps):
        if hist.probs[-1] >= cfg.threshold:
            return hist, "goal_reached", ""
        try:
            plan = policy.plan(belief, estimate)
        except PlanFailed as e:
            return hist, "plan_failed", f"plan at step {t}: {e}"
        if plan is not None:
            hist.add_plan(plan, t)
        u = policy.control()
        x = truth.step(u)
        z = truth.observe()
        try:
            report = pf.step(belief, u, z)
        except ValueError as e:
            hist.add_step(x, u, hist.maps[-1], hist.probs[-1], hist.ess[-1])
            return hist, "filter_failed", f"filter at step {t}: {e}"
        estimate = MapEstimate.of(belief, sc.angles)
        hist.add_step(x, u, estimate.state, sc.goal_probability(belief, cfg.radius), report["ess_fraction"])
        if t + 1 in cfg.record:
            hist.snapshot(t + 1, belief)
    if hist.probs[-1] >= cfg.threshold:
        return hist, "goal_reached", ""
    message = f"{cfg.max_steps} steps without reaching P(b, r, goal) >= {cfg.threshold}"
    unconverged = [st for st in hist.plan_statuses if st != "solved"]
    if unconverged:
        counts = ", ".join(f"{n} {st}" for st, n in sorted(Counter(unconverged).items()))
        message += f"; {len(unconverged)} of {len(hist.plan_statuses)} plans executed were not converged ({counts})"
    return hist, "step_limit", message


def _run_result(sc, policy, horizon_policy, cfg, hist: _History, status, message: str, t_start: float) -> RunResult:
    """:func:`run`'s result from the loop's history."""
    return RunResult(
        scenario=sc.name,
        policy=policy,
        horizon_policy=None if policy == "platt" else horizon_policy,  # Platt's rule replans on its own
        seed=cfg.seed,
        status=status,
        message=message,
        true_states=np.array(hist.true_states),
        map_estimates=np.array(hist.maps),
        controls=np.array(hist.controls).reshape(-1, sc.control_dim),
        goal_probability=np.array(hist.probs),
        ess=np.array(hist.ess),
        plan_times=np.array(hist.plan_times),
        plan_steps=np.array(hist.plan_steps, dtype=int),
        plans=hist.plans,
        plan_statuses=hist.plan_statuses,
        goal=sc.goal.copy(),
        goal_radius=cfg.radius,
        goal_indices=tuple(sc.goal_indices),
        angles=tuple(sc.angles),
        wall_time=time.perf_counter() - t_start,
        obstacles=list(sc.obstacles),
        particle_snapshots=hist.snapshots,
        terminal_step=hist.terminal_step,
    )


def run(
    scenario: Scenario | str,
    policy: PolicyName = "belief",
    *,
    n_particles: int | None = None,
    seed: int = 0,
    horizon: int | None = None,
    horizon_policy: HorizonPolicyName = "shrinking",
    max_steps: int = 200,
    deviation_tolerance: float = 0.1,
    settings=None,
    filter: FilterConfig | None = None,
    goal_radius: float | None = None,
    goal_threshold: float | None = None,
    platt_replan_ratio: float = 0.5,
    record_particles: Iterable[int] = (),
    true_start=None,
    terminal_phase: bool = True,
) -> RunResult:
    """One closed-loop episode.

    Parameters
    ----------
    scenario : Scenario or str
    policy : ``"belief"`` (the paper's cost), ``"baseline"`` (the belief term
        switched off: a minimum-energy path to the believed goal) or
        ``"platt"`` (the comparison method: Platt's Problem 1 with its
        Algorithm 1, light-dark scenarios only; ``horizon_policy`` does not
        apply: it executes a plan until the remaining plan's expected
        information per step, :func:`platt_information`, falls below
        ``platt_replan_ratio`` times its value when planned, then replans
        over the plan's remaining steps; a plan used up is followed by one
        over K).
    n_particles, seed : the belief's size; ``seed`` drives the initial particles,
        the true initial state, the process and sensor noise and the filter.
    horizon : K (the scenario's by default).
    horizon_policy : ``"shrinking"`` (K, K-1, ... 1, then K again),
        ``"receding"`` (K at every step), or ``"deviation"`` (execute the plan,
        replan with K when the MAP leaves the plan by more than
        ``deviation_tolerance`` or the plan is used up).
    max_steps : the step limit (status ``step_limit`` when reached).
    settings : SqpSettings or dict for the planner.
    filter : FilterConfig (the scenario's ``[filter]`` by default).
    goal_radius, goal_threshold : override the scenario's r and w_th.
    record_particles : steps at which to keep a copy of the belief's particles
        and weights (``RunResult.particle_snapshots``; step 0 is the initial
        belief, step t the belief after t filter updates).
    true_start : the simulated robot's initial state (n_x values, outside the
        obstacles); by default it is drawn, with ``seed``, from the initial
        belief's mixture, as the particles are.
    terminal_phase : the belief policy only: once a plan ends (one control
        left) with the MAP within the goal radius and the stopping rule has
        not fired, plan with the belief term off from then on (the
        minimum-energy path to the goal's centre, holding there while the
        filter localises; :class:`TerminalPhase`). False: the paper's loop,
        belief plans to the end (from the goal they leave on another loop
        through the information). Under ``horizon_policy="receding"`` plans
        never end, and it does not begin. ``RunResult.terminal_step`` says
        when its first plan was made.
    """
    t_start = time.perf_counter()
    sc = load_scenario(scenario)
    cfg = _validate(
        sc,
        policy=policy,
        horizon_policy=horizon_policy,
        horizon=horizon,
        max_steps=max_steps,
        goal_radius=goal_radius,
        goal_threshold=goal_threshold,
        platt_replan_ratio=platt_replan_ratio,
        deviation_tolerance=deviation_tolerance,
        seed=seed,
        record_particles=record_particles,
        terminal_phase=terminal_phase,
    )
    belief = sc.initial_belief(n_particles, seed=cfg.seed)
    # The true system's and the filter's streams: offsets of the seed, modulo 2^64.
    truth = TrueSystem(sc, (cfg.seed + 1_000_003) % 2**64, state=_true_start(sc, true_start))
    pf = _particle_filter(sc, filter, (cfg.seed + 2_000_006) % 2**64)
    agent: Policy
    if policy == "platt":
        agent = _platt_policy(sc, cfg.k_full, platt_replan_ratio)
    else:
        rule = _horizon_rule(horizon_policy, deviation_tolerance)
        agent = _belief_policy(sc, policy, settings, rule, cfg, terminal_phase)
    hist, status, message = _simulate(sc, agent, belief, truth, pf, cfg)
    return _run_result(sc, policy, horizon_policy, cfg, hist, status, message, t_start)
