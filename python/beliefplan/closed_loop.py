"""The closed loop (the paper's Algorithm 1 and its RHC loop): plan, apply the
first control, observe, update the belief with the particle filter, replan,
until the belief is at the goal, P(b, r, x_goal) >= w_th.

Every numerical step runs in the Rust core; this module only sequences them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .filter import ParticleFilter, TrueSystem
from .planning import Planner
from .scenario import Scenario, load_scenario

__all__ = ["HORIZON_POLICIES", "POLICIES", "FilterConfig", "RunResult", "platt_information", "run"]

HORIZON_POLICIES = ("shrinking", "receding", "deviation")
POLICIES = ("belief", "baseline", "platt")


@dataclass(frozen=True)
class FilterConfig:
    """Particle-filter settings: resample when ESS / N < ``ess_threshold``
    (in (0, 1]) with ``scheme`` (systematic, stratified, residual,
    multinomial); ``roughening`` > 0 jitters resampled particles."""

    ess_threshold: float = 0.5
    scheme: str = "systematic"
    roughening: float = 0.0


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
        was made at, ``plan_times`` its time in seconds.
    particle_snapshots : dict
        ``{step: (particles, weights)}`` at the steps ``run(record_particles=...)`` asked for.
    success, reached, collisions, final_true_error, final_estimate_error, control_effort
        Derived properties (see each).
    """

    scenario: str
    policy: str
    horizon_policy: str
    seed: int
    status: str
    message: str
    true_states: np.ndarray
    map_estimates: np.ndarray
    controls: np.ndarray
    goal_probability: np.ndarray
    ess: np.ndarray
    plan_times: np.ndarray
    plan_steps: np.ndarray
    plans: list = field(default_factory=list)
    goal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    goal_radius: float = 0.0
    wall_time: float = 0.0
    obstacles: list = field(default_factory=list, repr=False)
    #: {step: (particles (N, n_x), weights (N,))} at the steps asked for by ``record_particles``.
    particle_snapshots: dict = field(default_factory=dict, repr=False)

    @property
    def steps(self) -> int:
        return int(self.controls.shape[0])

    @property
    def reached(self) -> bool:
        """The stopping rule fired (the belief says the robot is at the goal)."""
        return self.status == "goal_reached"

    @property
    def final_true_error(self) -> float:
        """|x_true - x_goal| at the stop."""
        return float(np.linalg.norm(self.true_states[-1] - self.goal))

    @property
    def final_estimate_error(self) -> float:
        """|x_map - x_true| at the stop: how wrong the belief's estimate is."""
        return float(np.linalg.norm(self.map_estimates[-1] - self.true_states[-1]))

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
            f"wall_time={self.wall_time * 1e3:.1f} ms)"
        )


def _platt_planner(sc: Scenario, settings):
    """Platt's planner for a light-dark scenario (the model its Problem 1 needs)."""
    from . import _core

    sen = sc.data.get("sensor", {})
    if sen.get("kind") != "light-dark" or sc.obstacles:
        raise ValueError(
            "the platt policy needs a light-dark sensor and no obstacles (its Problem 1 is a QP "
            f"only for an affine precision); scenario {sc.name!r} has a {sen.get('kind')!r} sensor"
            + (" and obstacles" if sc.obstacles else "")
        )
    a = np.asarray(sc.data["dynamics"]["A"], dtype=float)
    b = np.asarray(sc.data["dynamics"]["B"], dtype=float)
    if a.shape != b.shape or not (np.array_equal(a, np.eye(len(a))) and np.array_equal(b, np.eye(len(b)))):
        raise ValueError(
            "the platt policy needs A = B = I (its replanning rule propagates the support points "
            f"by the controls alone); scenario {sc.name!r} has other dynamics"
        )
    kw = dict(settings or {})
    return _core.PlattPlanner(
        goal=sc.goal,
        u_max=sc.u_max,
        a=np.asarray(sc.data["dynamics"]["A"], dtype=float),
        b=np.asarray(sc.data["dynamics"]["B"], dtype=float),
        axis=int(sen.get("axis", 0)),
        gain=float(sen.get("gain", 2.0)),
        offset=float(sen.get("offset", 0.0)),
        **kw,
    )


def platt_information(belief, controls, axis: int = 0, gain: float = 2.0, offset: float = 0.0) -> float:
    """The information term of Platt's objective for the remaining plan,
    per step: (1/T) sum_i w_i |x^1 - x^i|^2 sum_tau (1 + gain (x^1_tau[axis] - offset)),
    x^1 the belief's MAP (A = B = I). Algorithm 1 replans when it falls
    below a fraction of its value when the plan was made."""
    controls = np.asarray(controls, dtype=float)
    if controls.shape[0] == 0:
        return 0.0
    x1 = belief.map_estimate()
    d2 = np.sum((belief.particles - x1) ** 2, axis=1)
    path = x1 + np.cumsum(controls, axis=0)
    prec = 1.0 + gain * np.maximum(path[:, axis] - offset, 0.0)
    return float(belief.weights @ d2) * float(prec.sum()) / controls.shape[0]


def _check_choice(name: str, value: str, allowed) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


def run(
    scenario: Scenario | str,
    policy: str = "belief",
    *,
    n_particles: int | None = None,
    seed: int = 0,
    horizon: int | None = None,
    horizon_policy: str = "shrinking",
    max_steps: int = 200,
    deviation_tolerance: float = 0.1,
    settings=None,
    filter: FilterConfig | None = None,
    goal_radius: float | None = None,
    goal_threshold: float | None = None,
    platt_replan_ratio: float = 0.5,
    record_particles=(),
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
    filter : FilterConfig.
    goal_radius, goal_threshold : override the scenario's r and w_th.
    record_particles : steps at which to keep a copy of the belief's particles
        and weights (``RunResult.particle_snapshots``; step 0 is the initial
        belief, step t the belief after t filter updates).
    """
    import time

    t_start = time.perf_counter()
    sc = load_scenario(scenario)
    _check_choice("policy", policy, POLICIES)
    _check_choice("horizon_policy", horizon_policy, HORIZON_POLICIES)
    k_full = sc.horizon if horizon is None else horizon
    if isinstance(k_full, bool) or not isinstance(k_full, (int, np.integer)) or k_full < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {k_full!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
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
    fc = FilterConfig() if filter is None else filter
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)

    record = set()
    for step in record_particles:
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"record_particles must hold step numbers >= 0, got {step!r}")
        record.add(int(step))
    snapshots = {}
    belief = sc.initial_belief(n_particles, seed=seed)
    if 0 in record:
        snapshots[0] = (belief.particles.copy(), belief.weights.copy())
    truth = TrueSystem(sc, seed + 1_000_003)
    pf = ParticleFilter(
        sc, seed + 2_000_006, ess_threshold=fc.ess_threshold, scheme=fc.scheme, roughening=fc.roughening
    )
    platt = None
    if policy == "platt":
        # Platt's Algorithm 1: plan by Problem 1, execute while the remaining
        # plan still expects to gather information, then replan.
        platt = _platt_planner(sc, None)
        sen = sc.data.get("sensor", {})
        platt_args = (int(sen.get("axis", 0)), float(sen.get("gain", 2.0)), float(sen.get("offset", 0.0)))
        platt_at_plan = 0.0
        planner = None
    else:
        planner = Planner(sc, settings, information_scale=0.0 if policy == "baseline" else None)

    true_states = [truth.state]
    maps = [belief.map_estimate()]
    probs = [belief.goal_probability(sc.goal, radius)]
    ess = [min(1.0, belief.effective_sample_size() / belief.n_particles)]
    controls, plans, plan_times, plan_steps = [], [], [], []
    status, message = "step_limit", f"{max_steps} steps without reaching P(b, r, goal) >= {threshold}"
    current = None  # controls of the plan being executed
    used = 0  # how many of them have been applied
    k_now = k_full  # the shrinking horizon's current length

    for t in range(max_steps):
        if probs[-1] >= threshold:
            status, message = "goal_reached", ""
            break
        # Decide the plan for this step.
        replan, k, warm = True, k_full, None
        if platt is not None:
            if current is not None and used < len(current):
                info = platt_information(belief, current[used:], *platt_args)
                replan = info < platt_replan_ratio * platt_at_plan
            if replan:
                # Over the rest of the current plan's horizon (its hypothesis
                # arrives on time), the full K once a plan is used up.
                k_platt = len(current) - used if current is not None and used < len(current) else k_full
                d, why = None, ""
                # The shrunk horizon can be infeasible after the MAP jumps: then over K.
                for k_try in dict.fromkeys([k_platt, k_full]):
                    try:
                        d = platt.plan(belief._core, k_try)
                    except ValueError as e:
                        d, why = None, str(e)
                        continue
                    if d["success"] and np.all(np.isfinite(d["controls"])):
                        break
                    why, d = f"{d['status']} ({d['solver_status']})", None
                if d is None:
                    status, message = "plan_failed", f"plan at step {t}: {why}"
                    break
                current, used = d["controls"], 0
                platt_at_plan = platt_information(belief, current, *platt_args)
                plans.append(d["states"])
                plan_times.append(d["setup_time"] + d["solve_time"])
                plan_steps.append(t)
            replan = False
        elif horizon_policy == "shrinking":
            if current is None or k_now <= 1:
                k, warm = k_full, None
            else:
                k, warm = k_now - 1, current[used:] if used < len(current) else None
        elif horizon_policy == "receding":
            if current is not None and used < len(current):
                warm = np.vstack([current[used:], np.repeat(current[-1:], used, axis=0)])
        else:  # deviation
            if current is not None and used < len(current):
                expected = plans[-1][used]
                if np.linalg.norm(maps[-1] - expected) <= deviation_tolerance:
                    replan = False
        if replan:
            if warm is not None and warm.shape[0] != k:
                warm = None
            # Warm start first; then cold; then the full horizon (a shrunk
            # horizon can be too short after the MAP jumps).
            attempts = [(k, warm)] if warm is not None else []
            attempts += [(k, None)] + ([(k_full, None)] if k != k_full else [])
            res, errors = None, []
            for k_try, warm_try in attempts:
                try:
                    res = planner.plan(belief, k_try, initial_controls=warm_try)
                except ValueError as e:  # e.g. the goal is out of reach in k_try steps
                    errors.append(str(e))
                    res = None
                    continue
                k = k_try
                if res.success:
                    break
            if res is None or not np.all(np.isfinite(res.controls)) or res.status in ("infeasible", "numerical_error"):
                why = errors[-1] if res is None else f"{res.status}: {res.message}"
                status, message = "plan_failed", f"plan at step {t}: {why}"
                break
            current, used, k_now = res.controls, 0, k
            plans.append(res.states)
            plan_times.append(res.solve_time + res.belief_time)
            plan_steps.append(t)
        u = current[used]
        used += 1
        x = truth.step(u)
        z = truth.observe()
        try:
            report = pf.step(belief, u, z)
        except ValueError as e:
            true_states.append(x)
            controls.append(u)
            maps.append(maps[-1])
            probs.append(probs[-1])
            ess.append(ess[-1])
            status, message = "filter_failed", f"filter at step {t}: {e}"
            break
        true_states.append(x)
        controls.append(u)
        maps.append(belief.map_estimate())
        probs.append(belief.goal_probability(sc.goal, radius))
        ess.append(report["ess_fraction"])
        if t + 1 in record:
            snapshots[t + 1] = (belief.particles.copy(), belief.weights.copy())
    else:
        if probs[-1] >= threshold:
            status, message = "goal_reached", ""

    nu = sc.control_dim
    return RunResult(
        scenario=sc.name,
        policy=policy,
        horizon_policy=horizon_policy,
        seed=seed,
        status=status,
        message=message,
        true_states=np.array(true_states),
        map_estimates=np.array(maps),
        controls=np.array(controls).reshape(-1, nu),
        goal_probability=np.array(probs),
        ess=np.array(ess),
        plan_times=np.array(plan_times),
        plan_steps=np.array(plan_steps, dtype=int),
        plans=plans,
        goal=sc.goal.copy(),
        goal_radius=radius,
        wall_time=time.perf_counter() - t_start,
        obstacles=list(sc.obstacles),
        particle_snapshots=snapshots,
    )
