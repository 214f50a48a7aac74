"""The closed loop: stopping rule, history shapes, seeding, horizon policies,
the baseline policy, filter settings and bad input."""

import numpy as np
import pytest

import beliefplan as bp

SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def sc():
    return bp.load_scenario("light-dark")


@pytest.fixture(scope="module")
def runs():
    return {s: bp.run("light-dark", seed=s) for s in SEEDS}


def check_history(r, sc, max_steps=200):
    """Shapes and the invariants every run's history must satisfy."""
    t = r.steps
    assert 1 <= t <= max_steps
    assert r.true_states.shape == (t + 1, 2)
    assert r.map_estimates.shape == (t + 1, 2)
    assert r.controls.shape == (t, 2)
    assert r.goal_probability.shape == (t + 1,)
    assert r.ess.shape == (t + 1,)
    assert len(r.plans) == len(r.plan_steps) == len(r.plan_times)
    assert np.all(np.isfinite(r.true_states)) and np.all(np.isfinite(r.controls))
    assert np.all((r.goal_probability >= 0) & (r.goal_probability <= 1))
    assert np.all((r.ess > 0) & (r.ess <= 1 + 1e-12))  # ess[0] of equal weights can round to 1 + 4e-15
    assert np.all(r.plan_times >= 0)
    # Plans start where the belief's MAP was when they were made.
    assert r.plan_steps[0] == 0
    assert np.all(np.diff(r.plan_steps) > 0) and r.plan_steps[-1] < t
    for k, plan in zip(r.plan_steps, r.plans, strict=True):
        assert plan.ndim == 2 and plan.shape[1] == 2 and plan.shape[0] >= 2
        np.testing.assert_allclose(plan[0], r.map_estimates[k], atol=1e-9)
    # The controls respect |u| <= u_max, and the true state moves x' = x + u + w (std 0.01).
    assert np.all(np.linalg.norm(r.controls, axis=1) <= sc.u_max + 1e-6)
    w = r.true_states[1:] - r.true_states[:-1] - r.controls
    assert np.abs(w).max() < 0.06
    np.testing.assert_array_equal(r.goal, sc.goal)
    assert r.goal_radius == sc.goal_radius


@pytest.mark.parametrize("seed", SEEDS)
def test_run_reaches_the_goal_and_stops_by_the_rule(runs, sc, seed):
    r = runs[seed]
    assert r.status == "goal_reached", r.message
    assert r.reached and r.message == ""
    check_history(r, sc)
    th = sc.goal_threshold
    assert r.goal_probability[-1] >= th >= 0.9
    assert np.all(r.goal_probability[:-1] < th)  # stops at the first step the rule fires
    assert r.final_true_error < 1.0
    assert r.final_true_error == pytest.approx(np.linalg.norm(r.true_states[-1] - sc.goal))
    assert r.final_estimate_error == pytest.approx(np.linalg.norm(r.map_estimates[-1] - r.true_states[-1]))
    assert r.control_effort == pytest.approx(np.sum(r.controls**2))
    assert r.seed == seed and r.policy == "belief" and r.horizon_policy == "shrinking"
    assert r.wall_time > 0
    assert "goal_reached" in repr(r)


def test_most_runs_succeed(runs):
    assert sum(r.success for r in runs.values()) >= len(SEEDS) - 1


def test_step_limit(sc):
    r = bp.run("light-dark", seed=0, max_steps=3)
    assert r.status == "step_limit" and not r.reached and not r.success
    assert r.steps == 3
    assert "3 steps" in r.message
    check_history(r, sc, max_steps=3)
    assert np.all(r.goal_probability < sc.goal_threshold)


def test_same_seed_same_history(runs):
    a, b = runs[0], bp.run("light-dark", seed=0)
    for key in ("true_states", "controls", "map_estimates", "goal_probability", "ess", "plan_steps"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert len(a.plans) == len(b.plans)
    for p, q in zip(a.plans, b.plans, strict=True):
        np.testing.assert_array_equal(p, q)
    c = runs[1]
    assert not np.array_equal(a.true_states[0], c.true_states[0])
    assert a.controls.shape != c.controls.shape or not np.array_equal(a.controls, c.controls)


def test_scenario_object_and_name_agree(sc):
    a, b = bp.run(sc, seed=3), bp.run("light-dark", seed=3)
    np.testing.assert_array_equal(a.true_states, b.true_states)
    np.testing.assert_array_equal(a.controls, b.controls)


# ------------------------------------------------------------ horizon policies


def test_shrinking_plans_every_step(runs, sc):
    for r in runs.values():
        assert len(r.plans) == r.steps
        np.testing.assert_array_equal(r.plan_steps, np.arange(r.steps))
        # The first plan has the full horizon and ends at the goal.
        assert r.plans[0].shape == (sc.horizon + 1, 2)
        np.testing.assert_allclose(r.plans[0][-1], sc.goal, atol=1e-6)


def test_receding_plans_every_step_with_the_full_horizon(sc):
    r = bp.run("light-dark", seed=0, horizon_policy="receding", max_steps=40)
    assert r.horizon_policy == "receding"
    assert r.status in ("goal_reached", "step_limit")
    check_history(r, sc, max_steps=40)
    assert len(r.plans) == r.steps
    assert all(p.shape == (sc.horizon + 1, 2) for p in r.plans)


def test_deviation_replans_less_often(sc):
    r = bp.run("light-dark", seed=0, horizon_policy="deviation")
    assert r.horizon_policy == "deviation"
    assert r.status == "goal_reached", r.message
    check_history(r, sc)
    assert 1 <= len(r.plans) < r.steps
    # Between replans it executes the stored plan: controls are the plan's increments.
    for i, (k, plan) in enumerate(zip(r.plan_steps, r.plans, strict=True)):
        end = r.plan_steps[i + 1] if i + 1 < len(r.plans) else r.steps
        used = end - k
        assert used <= plan.shape[0] - 1
        np.testing.assert_allclose(r.controls[k:end], np.diff(plan, axis=0)[:used], atol=1e-9)


def test_deviation_tolerance_controls_replanning(sc):
    loose = bp.run("light-dark", seed=0, horizon_policy="deviation", deviation_tolerance=10.0, max_steps=30)
    tight = bp.run("light-dark", seed=0, horizon_policy="deviation", deviation_tolerance=1e-6, max_steps=30)
    # A huge tolerance replans only when the plan is used up; a tiny one at every step.
    assert len(loose.plans) <= int(np.ceil(loose.steps / sc.horizon))
    assert len(tight.plans) == tight.steps


def test_horizon_override(sc):
    r = bp.run("light-dark", seed=1, horizon=10, max_steps=5)
    assert r.plans[0].shape == (11, 2)


# ---------------------------------------------------------------- baseline


def test_baseline_plans_a_straight_line_and_skips_the_light(sc):
    base = bp.run("light-dark", "baseline", seed=0)
    assert base.policy == "baseline"
    assert base.status in ("goal_reached", "step_limit")
    check_history(base, sc)
    first = base.plans[0]
    steps = np.diff(first, axis=0)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-9)
    np.testing.assert_allclose(first[-1], sc.goal, atol=1e-6)
    # The belief policy's first plan detours into the light (larger x1); the baseline's does not.
    belief = bp.run("light-dark", seed=0)
    assert belief.plans[0][:, 0].max() > belief.plans[0][0, 0] + 0.5
    assert first[:, 0].max() <= first[0, 0] + 1e-9
    # Same seed, same initial state and belief; different controls.
    np.testing.assert_array_equal(base.true_states[0], belief.true_states[0])
    np.testing.assert_array_equal(base.map_estimates[0], belief.map_estimates[0])
    assert base.control_effort < belief.control_effort


# ------------------------------------------------------------------ filter


@pytest.mark.parametrize("scheme", ["systematic", "stratified", "residual", "multinomial"])
def test_filter_config_schemes(sc, scheme):
    r = bp.run("light-dark", seed=2, filter=bp.FilterConfig(scheme=scheme))
    assert r.status == "goal_reached", r.message
    check_history(r, sc)


def test_filter_config_changes_the_run():
    a = bp.run("light-dark", seed=2)
    b = bp.run("light-dark", seed=2, filter=bp.FilterConfig(scheme="stratified", ess_threshold=1.0))
    assert not np.array_equal(a.map_estimates[1:3], b.map_estimates[1:3]) or a.steps != b.steps
    r = bp.run("light-dark", seed=2, filter=bp.FilterConfig(ess_threshold=1.0, roughening=0.1), max_steps=10)
    assert r.steps >= 1


def test_n_particles(sc):
    r = bp.run("light-dark", seed=0, n_particles=300, max_steps=5)
    check_history(r, sc, max_steps=5)


# -------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(policy="greedy"), "policy"),
        (dict(horizon_policy="fixed"), "horizon_policy"),
        (dict(horizon=0), "horizon"),
        (dict(horizon=2.5), "horizon"),
        (dict(max_steps=0), "max_steps"),
        (dict(max_steps=True), "max_steps"),
        (dict(goal_threshold=1.5), "goal_threshold"),
        (dict(goal_threshold=0.0), "goal_threshold"),
        (dict(goal_radius=0.0), "goal_radius"),
        (dict(goal_radius=float("nan")), "goal_radius"),
        (dict(seed=-1), "seed"),
        (dict(seed=1.5), "seed"),
        (dict(deviation_tolerance=0.0), "deviation_tolerance"),
        (dict(n_particles=0), "n_particles"),
        (dict(true_start=[1.0]), "true_start"),
        (dict(true_start=[float("nan"), 0.0]), "true_start"),
    ],
)
def test_bad_input_is_value_error(kwargs, match):
    kwargs = dict(kwargs)
    policy = kwargs.pop("policy", "belief")
    with pytest.raises(ValueError, match=match):
        bp.run("light-dark", policy, **kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(scheme="bogus"), "scheme"),
        (dict(ess_threshold=0.0), "ess_threshold"),
        (dict(ess_threshold=1.5), "ess_threshold"),
        (dict(roughening=-0.1), "roughening"),
        (dict(roughening=float("nan")), "roughening"),
        (dict(ess_threshold=True), "ess_threshold"),
    ],
)
def test_bad_filter_config_is_value_error_when_made(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bp.FilterConfig(**kwargs)


def test_true_start_is_the_simulated_robots_first_state():
    r = bp.run("light-dark", seed=1, true_start=[2.5, -0.5], max_steps=3)
    np.testing.assert_array_equal(r.true_states[0], [2.5, -0.5])
    # the belief is the same as without it (the seed draws the particles)
    drawn = bp.run("light-dark", seed=1, max_steps=1)
    assert not np.array_equal(drawn.true_states[0], [2.5, -0.5])
    np.testing.assert_array_equal(drawn.map_estimates[0], r.map_estimates[0])


def test_true_start_inside_an_obstacle_is_an_error():
    sc = bp.load_scenario("two-walls")
    inside = sc.obstacles[0].vertices.mean(axis=0)
    with pytest.raises(ValueError, match="inside obstacle 0"):
        bp.run(sc, true_start=inside, max_steps=1)


def test_the_scenarios_filter_table_is_the_runs_default(tmp_path):
    f = tmp_path / "f.toml"
    f.write_text('extends = "light-dark"\n[filter]\ness_threshold = 1.0\nscheme = "stratified"\n')
    sc = bp.load_scenario(f)
    assert sc.filter == bp.FilterConfig(ess_threshold=1.0, scheme="stratified")
    a = bp.run(sc, seed=2, max_steps=6)
    b = bp.run("light-dark", seed=2, max_steps=6, filter=bp.FilterConfig(ess_threshold=1.0, scheme="stratified"))
    c = bp.run("light-dark", seed=2, max_steps=6)
    np.testing.assert_array_equal(a.map_estimates, b.map_estimates)
    assert not np.array_equal(a.map_estimates, c.map_estimates)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="unknown scenario"):
        bp.run("no-such-scenario")


def test_platt_policy_runs_algorithm_1_to_the_goal(sc):
    # Platt's Problem 1 planned with its maximum-likelihood hypothesis, executed
    # until the remaining plan's expected information halves, then replanned.
    for i in range(2):
        r = bp.run(sc, "platt", seed=bp.run_seed(0, i), n_particles=300)
        assert r.status == "goal_reached", r.message
        assert r.success, r.final_true_error
        assert 1 < len(r.plans) < r.steps, "it executes several steps of a plan before replanning"
        assert np.max(np.linalg.norm(r.controls, axis=1)) <= 3.16 + 1e-6
        # Its first plan heads into the light (x_1 grows) before the goal, as the paper's Fig. 2 shows.
        assert r.plans[0][:, 0].max() > r.plans[0][0, 0] + 0.3
    again = bp.run(sc, "platt", seed=bp.run_seed(0, 0), n_particles=300)
    first = bp.run(sc, "platt", seed=bp.run_seed(0, 0), n_particles=300)
    assert np.array_equal(again.true_states, first.true_states), "same seed, same run"


def test_platt_policy_needs_light_dark_and_a_valid_ratio(sc):
    with pytest.raises(ValueError, match="light-dark"):
        bp.run("two-walls", "platt")
    with pytest.raises(ValueError, match="platt_replan_ratio"):
        bp.run(sc, "platt", platt_replan_ratio=1.5)


def test_platt_information_falls_as_the_belief_concentrates(sc):
    from beliefplan.closed_loop import platt_information

    wide = sc.initial_belief(500, seed=0)
    u = np.zeros((10, 2))
    narrow = bp.ParticleBelief(wide.map_estimate() + 0.1 * (wide.particles - wide.map_estimate()))
    assert platt_information(narrow, u) < 0.05 * platt_information(wide, u)
    assert platt_information(wide, u[:0]) == 0.0


# ------------------------------------------------------ policies and horizon rules


def _execution(horizon, used, n_u=2):
    from beliefplan.closed_loop import Execution, Plan

    ex = Execution()
    controls = np.arange(horizon * n_u, dtype=float).reshape(horizon, n_u)
    states = np.vstack([np.zeros(n_u), np.cumsum(controls, axis=0)])
    ex.start(Plan(controls, states, horizon, 0.0))
    for _ in range(used):
        ex.next_control()
    return ex


def _estimate(x):
    from beliefplan.closed_loop import MapEstimate

    return MapEstimate(np.asarray(x, dtype=float), 0.0)


def test_shrinking_rule_shortens_the_horizon_and_warm_starts_with_the_rest():
    from beliefplan.closed_loop import Execution, ShrinkingHorizon

    rule = ShrinkingHorizon()
    assert rule.request(Execution(), _estimate([0, 0]), 20) == (20, None)
    ex = _execution(5, 1)
    k, warm = rule.request(ex, _estimate([0, 0]), 20)
    assert k == 4
    np.testing.assert_array_equal(warm, ex.plan.controls[1:])
    # A plan of one step is followed by the full horizon again.
    assert rule.request(_execution(1, 1), _estimate([0, 0]), 20) == (20, None)


def test_receding_rule_pads_the_rest_with_the_last_control():
    from beliefplan.closed_loop import RecedingHorizon

    ex = _execution(4, 1)
    k, warm = RecedingHorizon().request(ex, _estimate([0, 0]), 4)
    assert k == 4 and warm.shape == (4, 2)
    np.testing.assert_array_equal(warm[:3], ex.plan.controls[1:])
    np.testing.assert_array_equal(warm[3], ex.plan.controls[-1])
    assert RecedingHorizon().request(_execution(2, 2), _estimate([0, 0]), 4) == (4, None)


def test_deviation_rule_keeps_the_plan_while_the_map_follows_it():
    from beliefplan.closed_loop import DeviationHorizon

    ex = _execution(3, 1)
    expected = ex.plan.states[1]
    rule = DeviationHorizon(0.1)
    assert rule.request(ex, _estimate(expected + np.array([0.05, 0.0])), 3) is None
    assert rule.request(ex, _estimate(expected + np.array([0.5, 0.0])), 3) == (3, None)
    assert rule.request(_execution(3, 3), _estimate(expected), 3) == (3, None)  # used up


def test_execution_applies_controls_in_order_and_refuses_past_the_end():
    from beliefplan.closed_loop import Execution

    ex = _execution(2, 0)
    np.testing.assert_array_equal(ex.next_control(), [0.0, 1.0])
    np.testing.assert_array_equal(ex.remaining, [[2.0, 3.0]])
    ex.next_control()
    assert ex.remaining is None
    with pytest.raises(RuntimeError, match="no control left"):
        ex.next_control()
    with pytest.raises(RuntimeError, match="no control left"):
        Execution().next_control()


@pytest.mark.parametrize("policy", ["belief", "platt"])
def test_the_map_is_estimated_once_per_step(sc, policy, monkeypatch):
    calls = []
    original = bp.ParticleBelief.map_estimate

    def counted(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(bp.ParticleBelief, "map_estimate", counted)
    r = bp.run(sc, policy, seed=0, n_particles=200, max_steps=8)
    assert r.steps >= 1
    assert len(calls) == r.steps + 1  # the initial belief's, then one after each filter update


def test_platt_information_matches_its_formula(sc):
    from beliefplan.closed_loop import platt_information

    b = sc.initial_belief(300, seed=4)
    u = np.random.default_rng(0).normal(scale=0.3, size=(7, 2))
    x1 = b.map_estimate()
    d2 = np.sum((b.particles - x1) ** 2, axis=1)
    path = x1 + np.cumsum(u, axis=0)
    prec = 1.0 + 2.0 * np.maximum(path[:, 0], 0.0)
    expected = float(b.weights @ d2) * float(prec.sum()) / len(u)
    assert platt_information(b, u) == pytest.approx(expected, rel=1e-12)
    # A given hypothesis replaces the MAP.
    h = x1 + np.array([1.0, 0.0])
    assert platt_information(b, u, hypothesis=h) != pytest.approx(expected, rel=1e-6)
    assert platt_information(b, u, hypothesis=x1) == platt_information(b, u)


def test_the_planner_starts_from_the_steps_map_estimate(sc, monkeypatch):
    # The loop hands its MAP to the planner (start=...), so the core does not estimate it again.
    starts = []
    original = bp.Planner.plan

    def recorded(self, belief, horizon=None, initial_controls=None, start=None):
        starts.append(None if start is None else np.array(start))
        return original(self, belief, horizon, initial_controls, start)

    monkeypatch.setattr(bp.Planner, "plan", recorded)
    r = bp.run(sc, seed=1, n_particles=200, max_steps=6)
    assert len(starts) == len(r.plans) >= 1
    for step, start in zip(r.plan_steps, starts, strict=True):
        assert start is not None
        np.testing.assert_array_equal(start, r.map_estimates[step])


def test_the_terminal_phase_holds_the_goal_where_belief_plans_would_leave_it():
    # unicycle-landmarks with a goal radius of 0.3: the landmarks measure the
    # goal poorly, a plan that ends there without the stopping rule firing
    # used to be followed by another loop through the landmarks (the paper's
    # cost foresees no measurement update), losing the localisation on the
    # way back; 4 of these 12 runs hit the step limit. With the terminal
    # phase (the default) every run stops by the rule, faster, at least as
    # often inside the goal.
    seeds = [bp.run_seed(0, i) for i in range(12)]
    on = [bp.run("unicycle-landmarks", seed=s, goal_radius=0.3) for s in seeds]
    off = [bp.run("unicycle-landmarks", seed=s, goal_radius=0.3, terminal_phase=False) for s in seeds]
    assert all(r.reached for r in on) and all(r.terminal_step is not None for r in on)
    assert all(r.terminal_step is None for r in off)
    assert sum(r.status == "step_limit" for r in off) >= 3
    assert sum(r.success for r in on) >= sum(r.success for r in off)
    assert np.mean([r.steps for r in on]) < np.mean([r.steps for r in off])
    # The terminal plans keep the MAP at the goal: within twice the radius from then on.
    for r in on:
        d = np.linalg.norm(r.map_estimates[r.terminal_step + 1 :, :2] - r.goal[:2], axis=1)
        assert d.max() < 0.6


def test_the_terminal_phase_does_not_change_a_run_the_rule_stops_during_a_plan():
    a = bp.run("two-walls", seed=0)
    b = bp.run("two-walls", seed=0, terminal_phase=False)
    assert a.terminal_step is None and b.terminal_step is None
    np.testing.assert_array_equal(a.true_states, b.true_states)
    # Neither the baseline nor Platt's policy has one.
    assert bp.run("light-dark", "baseline", seed=1, n_particles=200).terminal_step is None


def test_the_terminal_phase_begins_at_a_plans_last_control_inside_the_radius():
    from beliefplan.closed_loop import Execution, MapEstimate, Plan, TerminalPhase

    # No goal indices: every component; the heading (component 2) on the circle.
    phase = TerminalPhase(None, np.array([1.0, 0.0, np.pi]), (), [2], 0.3)
    ex = Execution()
    at = lambda x: MapEstimate(np.array(x, dtype=float), 0.0)  # noqa: E731
    assert not phase.arrived(ex, at([1.0, 0.0, np.pi]))  # no plan yet
    ex.start(Plan(np.zeros((2, 2)), np.zeros((3, 3)), 2, 0.0))
    assert not phase.arrived(ex, at([1.0, 0.0, np.pi]))  # two controls left
    ex.next_control()
    assert phase.arrived(ex, at([1.1, 0.1, -np.pi + 0.05]))  # the heading wraps
    assert not phase.arrived(ex, at([1.1, 0.1, 0.0]))  # the heading counts too
    assert not phase.arrived(ex, at([1.4, 0.0, np.pi]))
    with pytest.raises(TypeError, match="terminal_phase"):
        bp.run("light-dark", terminal_phase="yes")
