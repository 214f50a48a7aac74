"""The binding layer: typed results, settings that pickle, batched fields."""

import copy
import pickle

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import _core, plots
from beliefplan.planning import PlanResult

K = 10


@pytest.fixture(scope="module")
def sc():
    return bp.load_scenario("light-dark")


@pytest.fixture(scope="module")
def belief(sc):
    return sc.initial_belief(300, seed=3)


# ---------------------------------------------------------------- typed results


def test_plan_returns_a_typed_solution(sc, belief):
    sol = _core.Planner(sc.problem).plan(belief._core, K)
    assert isinstance(sol, _core.SqpSolution)
    assert sol.status == "solved" and sol.success is True and sol.message == ""
    assert sol.controls.shape == (K, 2) and sol.states.shape == (K + 1, 2)
    assert sol.terminal_multiplier.shape == (2,)
    assert sol.qp_form == "sparse"
    assert set(sol.timings) == {"total", "setup", "assembly", "qp", "evaluation"}
    assert sol.solve_time == sol.timings["total"] and sol.belief_time > 0
    assert "SqpSolution(status='solved'" in repr(sol)
    with pytest.raises(AttributeError):
        sol.cost = 0.0  # read-only


def test_plan_result_is_built_from_the_solution(sc, belief):
    sol = _core.Planner(sc.problem).plan(belief._core, K)
    res = PlanResult.from_core(sol)
    assert np.array_equal(res.controls, sol.controls) and np.array_equal(res.states, sol.states)
    assert (res.cost, res.status, res.iterations, res.phase) == (sol.cost, sol.status, sol.iterations, "single")
    again = bp.plan(sc, belief, K)
    assert np.array_equal(again.controls, res.controls) and again.iterations == res.iterations


def test_two_phase_solution_sums_its_stages():
    sc = bp.load_scenario("light-dark-obstacle")
    b = sc.initial_belief(300, seed=1)
    d = _core.Planner(sc.problem).plan_two_phase(b._core, sc.horizon)
    assert isinstance(d, _core.TwoPhaseSolution) and isinstance(d.solution, _core.SqpSolution)
    assert d.convex is not None and d.convex.belief_time == 0.0 and d.solution.belief_time == 0.0
    assert d.total_iterations == d.convex.iterations + sum(d.stage_iterations)
    assert d.penalty_weights[-1] == sc.problem.penalty_weight
    res = PlanResult.from_two_phase(d)
    assert res.iterations == d.total_iterations and res.solve_time == d.total_time
    assert res.belief_time == d.belief_time and res.phase == "obstacle"
    assert np.array_equal(res.convex_states, d.convex.states)
    assert "TwoPhaseSolution(status=" in repr(d)


def test_platt_solution_fields_and_item_access(sc, belief):
    s = _core.PlattPlanner(goal=sc.goal, u_max=sc.u_max).plan(belief._core, K)
    assert isinstance(s, _core.PlattSolution)
    assert s.success and s.status in ("solved", "almost_solved")
    assert s.controls.shape == (K, 2) and s.states.shape == (K + 1, 2)
    assert s["objective"] == s.objective and np.array_equal(s["controls"], s.controls)
    with pytest.raises(KeyError, match="no_such_field"):
        s["no_such_field"]
    with pytest.raises(KeyError):
        s["__class__"]


def test_platt_axis_out_of_range_is_a_value_error():
    with pytest.raises(ValueError, match="axis"):
        _core.PlattPlanner(axis=2)


# ---------------------------------------------------------------- settings


def test_settings_pickle_and_copy():
    s = bp.SqpSettings(max_iterations=7, qp_form="condensed", time_limit=2.5, verbose=True, armijo=0.25)
    for t in (pickle.loads(pickle.dumps(s)), copy.deepcopy(s), copy.copy(s)):
        assert t == s and t is not s
        assert (t.max_iterations, t.qp_form, t.time_limit, t.verbose) == (7, "condensed", 2.5, True)
    t = copy.deepcopy(s)
    t.max_iterations = 9
    assert s.max_iterations == 7
    assert s.__getstate__() == {f: getattr(s, f) for f in bp.SqpSettings.fields()}


def test_settings_state_is_validated():
    s = bp.SqpSettings()
    with pytest.raises(ValueError, match="armijo"):
        s.__setstate__({"armijo": 0.9})
    assert s == bp.SqpSettings()


def test_settings_wrong_types_name_the_field():
    with pytest.raises(ValueError, match="verbose"):
        bp.SqpSettings(verbose=1)
    with pytest.raises(ValueError, match="max_iterations"):
        bp.SqpSettings(max_iterations=2.5)
    with pytest.raises(ValueError, match="qp_max_iterations"):
        bp.SqpSettings(qp_max_iterations=2**40)
    assert bp.SqpSettings(continuation_growth=3).continuation_growth == 3.0


# ---------------------------------------------------------------- batched fields


def _points(n, m=50, seed=0):
    rng = np.random.default_rng(seed)
    p = np.zeros((m, n))
    p[:, :2] = rng.uniform(-3.0, 8.0, size=(m, 2))
    return p


@pytest.mark.parametrize("name", ["light-dark", "two-walls", "house"])
def test_information_field_matches_single_point_calls(name):
    s = bp.load_scenario(name)
    p = _points(s.state_dim)
    batched = _core.information_field(s.sensor, p)
    single = [-np.log10(max(float(np.trace(s.sensor.information_weight(x))), 1e-300)) for x in p]
    np.testing.assert_allclose(batched, single, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", ["light-dark-obstacle", "two-walls", "house"])
def test_penalty_values_match_single_point_calls(name):
    s = bp.load_scenario(name)
    p = _points(s.state_dim)
    np.testing.assert_array_equal(s.penalty.values(p), [s.penalty.value(x) for x in p])


def test_batched_fields_check_the_point_dimension(sc):
    with pytest.raises(ValueError, match="information field points"):
        _core.information_field(sc.sensor, np.zeros((4, 3)))
    pen = bp.load_scenario("light-dark-obstacle").penalty
    with pytest.raises(ValueError, match="penalty points"):
        pen.values(np.zeros((4, 3)))


def test_plot_fields_use_the_batched_calls():
    s = bp.load_scenario("two-walls")
    X, Y, V = plots.information_field(s, (-1, 6), (-2, 3), resolution=7)
    assert X.shape == Y.shape == V.shape == (7, 7)
    x = np.zeros(s.state_dim)
    x[0], x[1] = X[3, 5], Y[3, 5]
    assert V[3, 5] == pytest.approx(-np.log10(np.trace(s.sensor.information_weight(x))), rel=1e-13)
    X, Y, P = plots.penalty_field(s, (-1, 6), (-2, 3), resolution=7)
    assert P[3, 5] == s.penalty.value(x)
