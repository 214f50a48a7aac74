"""Planning: ``plan`` (one SQP solve) and ``evaluate_cost``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from . import _core
from .belief import ParticleBelief, _as_float_array
from .scenario import MAX_HORIZON, Scenario, load_scenario

__all__ = ["MAX_HORIZON", "PlanResult", "PlanStatus", "Planner", "SqpSettings", "evaluate_cost", "plan"]

SqpSettings = _core.SqpSettings


#: The statuses a plan ends with (the Rust ``SqpStatus``).
PlanStatus = Literal[
    "solved", "max_iterations", "time_limit", "infeasible", "line_search_failed", "numerical_error", "stalled"
]


@dataclass(repr=False)
class PlanResult:
    """The outcome of one plan (an ``OptimizeResult``-like record: ``x``,
    ``fun``, ``nit``, ``status``, ``message`` and ``success`` are there under
    SciPy's names too).

    Attributes
    ----------
    controls : ndarray, shape (K, n_u)
    states : ndarray, shape (K + 1, n_x)
        The MAP trajectory; ``states[0]`` is the MAP the plan started from.
    cost : float
        The objective at ``controls``.
    status : str
        ``solved``, ``max_iterations``, ``time_limit``, ``infeasible``,
        ``line_search_failed``, ``numerical_error`` or ``stalled`` (the
        obstacle continuation made no progress: the MAP path stays inside an
        obstacle, a local minimum of the penalty).
    success : bool
        ``status == "solved"`` and, with obstacles, ``collision_free``: a plan
        whose MAP path crosses an obstacle between two steps is no success.
    message : str
        Why it is not solved (empty when solved).
    iterations, qp_iterations : int
        SQP iterations and interior-point iterations summed over the QPs.
    clarabel_solves, bound_free_solves, ipm_solves : int
        QP steps solved by Clarabel, those whose bound-free solution
        (Riccati) already met the control bounds, and those with active bounds
        solved by the Riccati interior-point method.
    exact_curvature_steps : int
        Steps taken with the obstacle penalty's exact (indefinite) curvature,
        blended toward its PSD projection as far as convexity needed.
    kkt_residual, constraint_violation, complementarity : float
    solve_time : float
        Seconds in the solver (the belief's MAP and scatter excluded).
    belief_time : float
        Seconds for the MAP estimate and scatter (the O(N) pass).
    timings : dict
        Solver time by part.
    """

    controls: np.ndarray
    states: np.ndarray
    cost: float
    status: PlanStatus
    success: bool
    message: str
    iterations: int
    qp_iterations: int
    clarabel_solves: int
    bound_free_solves: int
    ipm_solves: int
    exact_curvature_steps: int
    kkt_residual: float
    constraint_violation: float
    complementarity: float
    terminal_multiplier: np.ndarray
    qp_form: str
    solve_time: float
    belief_time: float
    timings: dict = field(default_factory=dict)
    #: "single" (no obstacles), "obstacle" (phase 2 of the two-phase solve) or "convex".
    phase: str = "single"
    #: The MAP path against the true obstacle geometry, segment by segment (None: no obstacles).
    collision_free: bool | None = None
    #: Phase 1's MAP trajectory (the convex problem, beta = 0), when there was one.
    convex_states: np.ndarray | None = None
    #: The betas phase 2 solved for (a continuation when its start ran deep into an obstacle; last = beta).
    penalty_weights: list = field(default_factory=list)
    #: SQP iterations of each of phase 2's solves.
    stage_iterations: list = field(default_factory=list)
    #: Every start phase 2 ran from (the convex plan, the global routes, or given controls),
    #: each a dict with start, route, length, status, cost, iterations, collision_free.
    candidates: list = field(default_factory=list)
    #: The index in ``candidates`` of the plan kept (the cheapest solved and collision-free one).
    chosen: int = 0

    @classmethod
    def from_core(cls, sol: _core.SqpSolution, **overrides) -> PlanResult:
        """The record of one solve of the core (``overrides`` replace fields)."""
        fields: dict[str, Any] = {
            "controls": sol.controls,
            "states": sol.states,
            "cost": sol.cost,
            "status": sol.status,
            "success": sol.success,
            "message": sol.message,
            "iterations": sol.iterations,
            "qp_iterations": sol.qp_iterations,
            "clarabel_solves": sol.clarabel_solves,
            "bound_free_solves": sol.bound_free_solves,
            "ipm_solves": sol.ipm_solves,
            "exact_curvature_steps": sol.exact_curvature_steps,
            "kkt_residual": sol.kkt_residual,
            "constraint_violation": sol.constraint_violation,
            "complementarity": sol.complementarity,
            "terminal_multiplier": sol.terminal_multiplier,
            "qp_form": sol.qp_form,
            "solve_time": sol.solve_time,
            "belief_time": sol.belief_time,
            "timings": sol.timings,
        }
        fields.update(overrides)
        return cls(**fields)

    @classmethod
    def from_two_phase(cls, d: _core.TwoPhaseSolution) -> PlanResult:
        """The record of a two-phase solve: phase 2's solution with the counts
        and time over every solve of both phases."""
        return cls.from_core(
            d.solution,
            phase="obstacle",
            belief_time=d.belief_time,
            penalty_weights=list(d.penalty_weights),
            stage_iterations=list(d.stage_iterations),
            convex_states=None if d.convex is None else d.convex.states,
            iterations=d.total_iterations,
            qp_iterations=d.total_qp_iterations,
            clarabel_solves=d.total_clarabel_solves,
            bound_free_solves=d.total_bound_free_solves,
            ipm_solves=d.total_ipm_solves,
            exact_curvature_steps=d.total_exact_curvature_steps,
            solve_time=d.total_time,
            candidates=list(d.candidates),
            chosen=d.chosen,
            collision_free=d.collision_free,
            success=d.solution.success and d.collision_free is not False,
        )

    @property
    def horizon(self) -> int:
        return self.controls.shape[0]

    @property
    def x(self) -> np.ndarray:
        """SciPy's name for the solution: ``controls``, shape (K, n_u)."""
        return self.controls

    @property
    def fun(self) -> float:
        """SciPy's name for the objective at the solution: ``cost``."""
        return self.cost

    @property
    def nit(self) -> int:
        """SciPy's name for the iteration count: ``iterations``."""
        return self.iterations

    def __repr__(self) -> str:
        lines = [
            f"     status: {self.status}" + (f" ({self.message})" if self.message else ""),
            f"    success: {self.success}",
            f"       cost: {self.cost:.10g}",
            f"    horizon: {self.horizon}",
            f" iterations: {self.iterations}"
            + (
                f" over every solve (the plan kept: {self.stage_iterations[-1]}; the message counts those)"
                if self.phase == "obstacle" and self.stage_iterations and self.stage_iterations[-1] != self.iterations
                else ""
            )
            + f" ({self.bound_free_solves} QPs bound-free by Riccati, "
            f"{self.ipm_solves} by the Riccati IPM, {self.clarabel_solves} by Clarabel ({self.qp_form}); "
            f"{self.qp_iterations} IPM iterations)",
            f"        kkt: {self.kkt_residual:.3e}",
            f"  violation: {self.constraint_violation:.3e}",
            f" solve_time: {self.solve_time * 1e3:.3f} ms (+ {self.belief_time * 1e3:.3f} ms MAP and scatter)",
            f"      phase: {self.phase}"
            + ("" if self.collision_free is None else f" (collision-free: {self.collision_free})"),
            f"      start: {np.array2string(self.states[0], precision=4)}",
            f"        end: {np.array2string(self.states[-1], precision=4)}",
        ]
        return "PlanResult(\n" + "\n".join(lines) + "\n)"


def _settings(settings) -> _core.SqpSettings:
    if settings is None:
        return _core.SqpSettings()
    if isinstance(settings, _core.SqpSettings):
        return settings
    if isinstance(settings, dict):
        return _core.SqpSettings(**settings)
    raise ValueError(f"settings must be a SqpSettings, a dict or None, got {type(settings).__name__}")


def _check_belief(belief) -> ParticleBelief:
    if not isinstance(belief, ParticleBelief):
        raise ValueError(f"belief must be a beliefplan.ParticleBelief, got {type(belief).__name__}")
    return belief


class Planner:
    """An SQP planner bound to a scenario; keeps its workspace between plans
    (the receding-horizon loop replans with one).

    Parameters
    ----------
    scenario : Scenario or str
    settings : SqpSettings or dict, optional
        Solver settings (``SqpSettings.fields()`` lists them with the Rust
        defaults: tolerances, iteration and time limits, QP form, the
        exact-curvature and penalty-continuation switches).
    information_scale : float, optional
        Overrides the scenario's weight of the belief term (0: the
        minimum-energy baseline).

    Notes
    -----
    With obstacles, :meth:`plan` runs the paper's two-phase solve in the core:
    the convex problem (beta = 0), then the obstacle problem (beta = 1) from
    its solution, through a continuation on beta when that start runs deep
    into an obstacle; a given start (``initial_controls`` or the scenario's
    ``planner.initial_path``) goes to phase 2 directly.
    """

    def __init__(self, scenario: Scenario | str, settings=None, *, information_scale: float | None = None):
        self.scenario = load_scenario(scenario)
        problem = self.scenario.problem
        if information_scale is not None:
            problem = problem.with_information_scale(float(information_scale))
        s = _settings(settings)
        self._core = _core.Planner(problem, s)
        self._two_phase = problem.has_penalty and problem.penalty_weight > 0.0

    @property
    def settings(self) -> _core.SqpSettings:
        """A copy of the planner's settings (changing it does not change the
        planner: build a new Planner with the new settings)."""
        return self._core.settings

    def plan(self, belief: ParticleBelief, horizon: int | None = None, initial_controls=None, start=None) -> PlanResult:
        """Plans from ``belief`` (its MAP, or ``start``) over ``horizon`` steps.

        Parameters
        ----------
        belief : ParticleBelief
        horizon : int, optional
            K; the scenario's when omitted.
        initial_controls : array_like, shape (K, n_u), optional
            A warm start (for example the last plan shifted by one step).
        start : array_like, shape (n_x,), optional
            Plan from this state instead of the belief's MAP.

        Returns
        -------
        PlanResult
            Also when the solve did not succeed (see ``status``); bad input
            raises ``ValueError`` naming the problem.
        """
        belief = _check_belief(belief)
        k = self.scenario.horizon if horizon is None else horizon
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= MAX_HORIZON:
            raise ValueError(f"horizon must be an integer in 1..{MAX_HORIZON}, got {k!r}")
        u0 = None
        if initial_controls is not None:
            u0 = _as_float_array("initial_controls", initial_controls, 2)
            if u0.shape != (k, self.scenario.control_dim):
                raise ValueError(f"initial_controls must have shape ({k}, {self.scenario.control_dim}), got {u0.shape}")
        s = None if start is None else _as_float_array("start", start, 1)
        if not self._two_phase:
            return PlanResult.from_core(self._core.plan(belief._core, int(k), u0, s))
        if u0 is None and self.scenario.initial_path is not None:
            # The scenario's initial trajectory (the paper's house): straight to the obstacle problem.
            start_state = belief.map_estimate() if s is None else s
            u0 = self.scenario.path_controls(start_state, int(k))
        # The paper's two-phase solve (in the Rust core): the convex problem
        # (beta = 0) unless a start is given, then the obstacle problem from
        # its solution, through a penalty continuation when that start runs deep into an obstacle.
        # The core checks the MAP path against the true shapes, segment by segment.
        return PlanResult.from_two_phase(self._core.plan_two_phase(belief._core, int(k), u0, s))


def plan(
    scenario: Scenario | str,
    belief: ParticleBelief,
    horizon: int | None = None,
    settings=None,
    initial_controls=None,
    *,
    start=None,
) -> PlanResult:
    """Plans one control sequence for ``belief`` in ``scenario``.

    Parameters
    ----------
    scenario : Scenario or str
        A loaded scenario or its name / path.
    belief : ParticleBelief
    horizon : int, optional
        K; the scenario's horizon when omitted.
    settings : SqpSettings or dict, optional
    initial_controls : array_like, shape (K, n_u), optional
        Warm start (for example the last plan shifted by one step).
    start : array_like, shape (n_x,), optional
        Plan from this state instead of the belief's MAP.

    Returns
    -------
    PlanResult
        Also when the solve did not succeed: see ``status`` and ``message``.
        Bad input (shapes, NaN, an unreachable goal) raises ``ValueError``.
    """
    return Planner(scenario, settings).plan(belief, horizon, initial_controls, start)


def evaluate_cost(
    scenario: Scenario | str, belief: ParticleBelief, controls, start=None, *, reference: bool = False, nominal=None
) -> tuple[float, np.ndarray]:
    """The belief cost of ``controls`` and its gradient.

    Parameters
    ----------
    scenario : Scenario or str
    belief : ParticleBelief
    controls : array_like, shape (K, n_u)
    start : array_like, shape (n_x,), optional
        Replaces the belief's MAP as x_0.
    reference : bool
        Evaluate the literal per-particle sum (O(N K)) instead of the
        scatter-matrix fast path (O(K), after one O(N) pass); the two agree
        to round-off (tested).
    nominal : array_like, shape (K, n_u), optional
        The controls whose rollout the particles' deviations are propagated
        along (``controls`` by default), held fixed as the SQP holds its
        start's during a solve (the paper's linearisation), and along which
        the berth's spread is predicted (``covariance_scale`` >
        0). For linear dynamics without that berth it does not matter. For
        nonlinear ones the gradient is that
        of the cost with the nominal held: ``evaluate_cost(sc, b, u,
        nominal=u0)`` is a smooth function of ``u`` whose gradient it returns
        (the finite differences of ``evaluate_cost(sc, b, u)`` also move the
        nominal, and differ).

    Returns
    -------
    cost : float
    gradient : ndarray, shape (K, n_u)
    """
    sc = load_scenario(scenario)
    belief = _check_belief(belief)
    u = _as_float_array("controls", controls, 2)
    s = None if start is None else _as_float_array("start", start, 1)
    nom = None if nominal is None else _as_float_array("nominal", nominal, 2)
    return _core.evaluate_cost(sc.problem, belief._core, u, s, bool(reference), nom)
