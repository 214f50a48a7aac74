"""Planning on light-dark: the solution's constraints and optimality, the cost
and its gradient, determinism, QP forms, settings and bad input."""

import math

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import ParticleBelief, Planner, PlanResult, SqpSettings, evaluate_cost, load_scenario, plan

K = 20
U_MAX = 3.16


@pytest.fixture(scope="module")
def sc():
    return load_scenario("light-dark")


@pytest.fixture(scope="module")
def belief(sc):
    return sc.initial_belief(1000, seed=0)


@pytest.fixture(scope="module")
def result(sc, belief):
    return plan(sc, belief, horizon=K)


@pytest.fixture
def random_controls():
    rng = np.random.default_rng(2024)
    return rng.normal(scale=0.4, size=(K, 2))


# ------------------------------------------------------------ the solution


def test_plan_solved(result):
    assert isinstance(result, PlanResult)
    assert result.success is True
    assert result.status == "solved"
    assert result.message == ""
    assert result.iterations >= 1


def test_plan_shapes(result, sc):
    assert result.controls.shape == (K, 2)
    assert result.states.shape == (K + 1, 2)
    assert result.horizon == K
    assert result.terminal_multiplier.shape == (sc.state_dim,)
    assert np.all(np.isfinite(result.controls)) and np.all(np.isfinite(result.states))


def test_plan_reaches_goal(result, sc):
    assert np.max(np.abs(result.states[-1] - sc.goal)) <= 1e-8
    assert result.constraint_violation <= 1e-8


def test_plan_respects_control_bound(result):
    norms = np.linalg.norm(result.controls, axis=1)
    assert np.all(norms <= U_MAX + 1e-9), norms.max()


def test_plan_kkt(result):
    assert result.kkt_residual <= 1e-8
    assert math.isfinite(result.cost)


def test_plan_starts_at_map(result, belief):
    np.testing.assert_allclose(result.states[0], belief.map_estimate(), rtol=0, atol=1e-12)


def test_states_follow_dynamics(result):
    # light-dark: A = B = I, so x_{t+1} = x_t + u_t.
    np.testing.assert_allclose(result.states[1:], result.states[:-1] + result.controls, atol=1e-12)


def test_plan_seeks_information(result):
    # The plan first moves right (into the light) before going to the goal at the origin.
    assert result.states[:, 0].max() > result.states[0, 0] + 0.5


def test_plan_timings(result):
    assert result.solve_time >= 0 and result.belief_time >= 0
    assert set(result.timings) >= {"total", "qp"}
    assert result.qp_form == "sparse"


def test_default_horizon_is_scenarios(sc, belief):
    res = plan(sc, belief)
    assert res.horizon == sc.horizon


def test_plan_by_scenario_name(belief, result):
    res = plan("light-dark", belief, K)
    np.testing.assert_array_equal(res.controls, result.controls)


def test_plan_from_start(sc, belief):
    start = np.array([1.0, 1.0])
    res = plan(sc, belief, K, start=start)
    assert res.success
    np.testing.assert_array_equal(res.states[0], start)
    assert np.max(np.abs(res.states[-1] - sc.goal)) <= 1e-8


def test_information_scale_zero_is_the_min_energy_baseline(sc, belief):
    # Without the belief term, the cost is u^T V u only: the straight line to
    # the goal with equal steps.
    res = Planner(sc, information_scale=0.0).plan(belief, K)
    assert res.success
    x0 = res.states[0]
    np.testing.assert_allclose(res.controls, np.tile((sc.goal - x0) / K, (K, 1)), atol=1e-6)


# ------------------------------------------------------------ cost and gradient


def test_cost_at_solution_equals_plan_cost(sc, belief, result):
    c, g = evaluate_cost(sc, belief, result.controls)
    assert g.shape == (K, 2)
    assert c == pytest.approx(result.cost, rel=1e-9)


def test_fast_equals_reference(sc, belief, random_controls):
    c, g = evaluate_cost(sc, belief, random_controls)
    cr, gr = evaluate_cost(sc, belief, random_controls, reference=True)
    assert c == pytest.approx(cr, rel=1e-10)
    np.testing.assert_allclose(g, gr, rtol=1e-10, atol=1e-10 * np.abs(gr).max())


def test_fast_equals_reference_with_start(sc, belief, random_controls):
    start = [0.5, -0.5]
    c, g = evaluate_cost(sc, belief, random_controls, start=start)
    cr, gr = evaluate_cost(sc, belief, random_controls, start=start, reference=True)
    assert c == pytest.approx(cr, rel=1e-10)
    np.testing.assert_allclose(g, gr, rtol=1e-10, atol=1e-10 * np.abs(gr).max())


def test_gradient_matches_finite_differences(sc, belief, random_controls):
    u = random_controls
    _, g = evaluate_cost(sc, belief, u)
    h = 1e-6
    fd = np.zeros_like(u)
    for idx in np.ndindex(u.shape):
        up, um = u.copy(), u.copy()
        up[idx] += h
        um[idx] -= h
        fd[idx] = (evaluate_cost(sc, belief, up)[0] - evaluate_cost(sc, belief, um)[0]) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())


def test_gradient_at_solution_is_in_span_of_terminal_row(sc, belief, result):
    # At an interior optimum (no active control bound), grad J = B_t^T nu for
    # the terminal multiplier, and with A = B = I every row of grad J equals the
    # same vector.
    norms = np.linalg.norm(result.controls, axis=1)
    if np.any(norms > U_MAX - 1e-6):
        pytest.skip("a control bound is active")
    _, g = evaluate_cost(sc, belief, result.controls)
    np.testing.assert_allclose(g, np.tile(g[0], (K, 1)), atol=1e-6 * max(1.0, np.abs(g).max()))


def test_start_changes_cost(sc, belief, random_controls):
    c0, _ = evaluate_cost(sc, belief, random_controls)
    c1, _ = evaluate_cost(sc, belief, random_controls, start=belief.map_estimate() + np.array([0.5, 0.0]))
    assert abs(c1 - c0) > 1e-6 * abs(c0)
    # start = the MAP is the default.
    c2, _ = evaluate_cost(sc, belief, random_controls, start=belief.map_estimate())
    assert c2 == pytest.approx(c0, rel=1e-12)


def test_evaluate_cost_bad_shapes(sc, belief):
    with pytest.raises(ValueError, match="shape"):
        evaluate_cost(sc, belief, np.zeros((K, 3)))
    with pytest.raises(ValueError, match="shape"):
        evaluate_cost(sc, belief, np.zeros(K))
    with pytest.raises(ValueError, match=r"shape|length"):
        evaluate_cost(sc, belief, np.zeros((K, 2)), start=[0.0, 0.0, 0.0])


# ------------------------------------------------------------ warm start, determinism, QP forms


def test_warm_start_from_solution(sc, belief, result):
    res = plan(sc, belief, K, initial_controls=result.controls)
    assert res.success
    assert res.iterations <= 2
    np.testing.assert_allclose(res.controls, result.controls, atol=1e-7)


def test_same_input_same_controls(sc, belief, result):
    again = plan(sc, belief, K)
    np.testing.assert_array_equal(again.controls, result.controls)
    np.testing.assert_array_equal(again.states, result.states)
    # Also with a fresh belief sampled from the same seed.
    fresh = plan(sc, sc.initial_belief(1000, seed=0), K)
    np.testing.assert_array_equal(fresh.controls, result.controls)


def test_planner_reuse_same_controls(sc, belief, result):
    planner = Planner(sc)
    first = planner.plan(belief, K)
    # A different problem in between, then the original one again.
    planner.plan(belief, 10)
    second = planner.plan(belief, K)
    np.testing.assert_array_equal(first.controls, result.controls)
    np.testing.assert_array_equal(second.controls, result.controls)


@pytest.mark.parametrize("settings", [SqpSettings(qp_form="condensed"), {"qp_form": "condensed"}])
def test_condensed_equals_sparse(sc, belief, result, settings):
    res = plan(sc, belief, K, settings=settings)
    assert res.success
    assert res.qp_form == "condensed"
    np.testing.assert_allclose(res.controls, result.controls, atol=1e-6)
    assert res.cost == pytest.approx(result.cost, rel=1e-8)


def test_planner_settings_property(sc):
    p = Planner(sc, {"max_iterations": 17, "qp_form": "condensed"})
    assert p.settings.max_iterations == 17
    assert p.settings.qp_form == "condensed"


# ------------------------------------------------------------ bad input


@pytest.mark.parametrize("horizon", [0, -1, 2.5, True])
def test_bad_horizon(sc, belief, horizon):
    with pytest.raises(ValueError, match="horizon"):
        plan(sc, belief, horizon)


@pytest.mark.parametrize("shape", [(K - 1, 2), (K, 3), (K, 1)])
def test_initial_controls_wrong_shape(sc, belief, shape):
    with pytest.raises(ValueError, match="shape"):
        plan(sc, belief, K, initial_controls=np.zeros(shape))


def test_initial_controls_wrong_ndim(sc, belief):
    with pytest.raises(ValueError, match="shape"):
        plan(sc, belief, K, initial_controls=np.zeros(2 * K))


def test_initial_controls_nan(sc, belief):
    u = np.zeros((K, 2))
    u[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite|NaN"):
        plan(sc, belief, K, initial_controls=u)


def test_belief_of_wrong_dimension(sc):
    b3 = ParticleBelief(np.random.default_rng(0).normal(size=(100, 3)))
    with pytest.raises(ValueError, match="dimension"):
        plan(sc, b3, K)
    with pytest.raises(ValueError, match="dimension"):
        evaluate_cost(sc, b3, np.zeros((K, 2)))


def test_not_a_belief(sc):
    with pytest.raises(ValueError, match="ParticleBelief"):
        plan(sc, np.zeros((10, 2)), K)


def test_start_wrong_length(sc, belief):
    with pytest.raises(ValueError, match=r"shape|length"):
        plan(sc, belief, K, start=[0.0, 0.0, 0.0])


def test_unreachable_goal(tmp_path, belief):
    p = tmp_path / "slow.toml"
    p.write_text('extends = "light-dark"\nname = "slow"\n[planner]\nu_max = 0.01\nhorizon = 20\n')
    sc = load_scenario(p)
    assert sc.u_max == 0.01
    with pytest.raises(ValueError, match="unreachable"):
        plan(sc, belief, 20)


def test_settings_unknown_field():
    with pytest.raises(ValueError, match="foo"):
        SqpSettings(foo=1)


def test_settings_dict_unknown_field(sc, belief):
    with pytest.raises(ValueError, match="foo"):
        plan(sc, belief, K, settings={"foo": 1})


@pytest.mark.parametrize(
    "kwargs",
    [{"max_iterations": 0}, {"armijo": 0.7}, {"tol_stationarity": -1.0}, {"qp_form": "dense"}, {"time_limit": 0.0}],
)
def test_settings_invalid_value(kwargs):
    (name,) = kwargs
    with pytest.raises(ValueError, match=name):
        SqpSettings(**kwargs)


def test_settings_wrong_type(sc, belief):
    with pytest.raises(ValueError, match="settings"):
        plan(sc, belief, K, settings=[("max_iterations", 3)])


# ------------------------------------------------------------ not solved


def test_max_iterations_one(sc, belief):
    res = plan(sc, belief, K, settings=SqpSettings(max_iterations=1))
    assert res.status == "max_iterations"
    assert res.success is False
    assert res.message
    assert res.iterations == 1
    assert res.controls.shape == (K, 2)
    assert res.states.shape == (K + 1, 2)
    assert np.all(np.isfinite(res.controls))
    assert math.isfinite(res.cost)


# ------------------------------------------------------------ reprs and settings attributes


def test_plan_result_repr(result):
    r = repr(result)
    assert "status" in r and "solved" in r
    assert r.startswith("PlanResult(")


def test_settings_repr_lists_every_field():
    r = repr(SqpSettings(max_iterations=33))
    assert r.startswith("SqpSettings(")
    assert "max_iterations=33" in r
    for f in SqpSettings.fields():
        assert f"{f}=" in r


def test_settings_get_set_round_trip():
    s = SqpSettings()
    s.max_iterations = 7
    assert s.max_iterations == 7
    s.qp_form = "condensed"
    assert s.qp_form == "condensed"
    s.armijo = 0.25
    assert s.armijo == 0.25
    s.time_limit = 2.5
    assert s.time_limit == 2.5
    s.time_limit = None
    assert s.time_limit is None
    s.verbose = True
    assert s.verbose is True
    assert s == SqpSettings(max_iterations=7, qp_form="condensed", armijo=0.25, verbose=True)
    assert s != SqpSettings()


def test_settings_invalid_set_keeps_old_value():
    s = SqpSettings()
    s.max_iterations = 7
    with pytest.raises(ValueError, match="max_iterations"):
        s.max_iterations = 0
    assert s.max_iterations == 7
    with pytest.raises(ValueError, match="armijo"):
        s.armijo = 0.9
    assert s.armijo == pytest.approx(SqpSettings().armijo)
    with pytest.raises(ValueError, match="qp_form"):
        s.qp_form = "dense"
    assert s.qp_form == "sparse"


def test_settings_unknown_attribute():
    s = SqpSettings()
    with pytest.raises(AttributeError):
        _ = s.no_such_field
    with pytest.raises(ValueError, match="no_such_field"):
        s.no_such_field = 1


def test_settings_used_by_planner_are_a_copy(sc, belief):
    s = SqpSettings(max_iterations=1)
    p = Planner(sc, s)
    s.max_iterations = 100  # changing the object afterwards does not change the planner
    assert p.settings.max_iterations == 1
    assert p.plan(belief, K).status == "max_iterations"


def test_version():
    assert isinstance(bp.__version__, str) and bp.__version__
