"""Scenarios cannot lie (issue 15, items 1 and 2): immutable, changed only by
``replace`` into a validated copy, which every tool honours; ``extends``
appends arrays of tables unless ``extends_replace`` names them."""

import copy
import dataclasses
import pickle
import textwrap
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def sc():
    return load_scenario("light-dark")


@pytest.mark.parametrize("attr, value", [("u_max", 0.1), ("goal", [1.0, 1.0]), ("goal_radius", 0.05), ("horizon", 5)])
def test_attributes_cannot_be_set(sc, attr, value):
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(sc, attr, value)


@pytest.mark.parametrize("attr", ["goal", "control_weight", "mixture_means", "mixture_covariances"])
def test_arrays_are_read_only(sc, attr):
    with pytest.raises(ValueError, match="read-only"):
        getattr(sc, attr)[0] = 7.0


def test_data_is_a_copy(sc):
    d = sc.data
    d["planner"]["u_max"] = 0.01
    assert sc.data["planner"]["u_max"] == sc.u_max != 0.01


def test_replace_changes_what_the_planner_sees(sc):
    b = sc.initial_belief(seed=0)
    tight = sc.replace(u_max=0.1, goal=[1.0, 1.0])
    r = bp.plan(tight, b)
    # The plan (its best iterate, whatever its status: see the next test)
    # keeps the new bound and meets the new goal.
    assert r.status in ("solved", "max_iterations")
    assert np.linalg.norm(r.controls, axis=1).max() <= 0.1 + 1e-6
    np.testing.assert_allclose(r.states[-1], [1.0, 1.0], atol=1e-6)
    # the original is unchanged
    r0 = bp.plan(sc, b)
    np.testing.assert_allclose(r0.states[-1], sc.goal, atol=1e-6)
    assert np.linalg.norm(r0.controls, axis=1).max() > 0.1


def test_every_plan_with_the_bound_active_at_every_step_is_solved(sc):
    tight = sc.replace(u_max=0.1, goal=[1.0, 1.0])
    # Issue 10, item 3: 3 of these 10 once stalled at max_iterations (the QP's
    # interior solution inside the bounds raised the merit by its duality gap).
    plans = [bp.plan(tight, sc.initial_belief(seed=s)) for s in range(10)]
    assert [r.status for r in plans] == ["solved"] * 10, [r.message for r in plans]
    assert max(r.iterations for r in plans) <= 20


def test_generated_bounds_and_goals_near_the_reach_are_solved(sc):
    # Bounds and goals nobody tuned: the goal 50-97 % of the bound's reach
    # K u_max from the MAP, in any direction, so the bound is active at most steps.
    rng = np.random.default_rng(7)
    for case in range(12):
        u_max = float(rng.uniform(0.06, 0.3))
        b = sc.initial_belief(seed=case)
        angle, reach = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 0.97) * 20 * u_max
        goal = np.asarray(b.map_estimate()) + reach * np.array([np.cos(angle), np.sin(angle)])
        r = bp.plan(sc.replace(u_max=u_max, goal=goal.tolist()), b)
        assert r.status == "solved" and r.iterations <= 20, (case, u_max, goal, r.message)
        assert np.linalg.norm(r.controls, axis=1).max() <= u_max + 1e-9
        np.testing.assert_allclose(r.states[-1], goal, atol=1e-6)


def test_replace_validates_like_a_file(sc):
    with pytest.raises(ScenarioError, match=r"replace\(u_max=-1\).*planner.u_max"):
        sc.replace(u_max=-1)
    with pytest.raises(ScenarioError, match=r"goal\.state"):
        sc.replace(goal=[1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="unknown attribute 'umax'"):
        sc.replace(umax=1.0)
    with pytest.raises(ScenarioError, match="inside obstacle"):
        load_scenario("two-walls").replace(goal=[2.0, -1.0])


def test_replace_none_removes_an_optional_key(sc):
    free = sc.replace(u_max=None)
    assert free.u_max is None and "u_max" not in free.data["planner"]


def test_replace_with_toml_and_filter(sc):
    base = sc.replace(toml={"planner": {"information_scale": 0.0}}, filter=bp.FilterConfig(ess_threshold=1.0))
    assert base.data["planner"]["information_scale"] == 0.0
    assert base.filter.ess_threshold == 1.0
    b = sc.initial_belief(seed=0)
    # information scale 0 is the minimum-energy baseline
    r = bp.plan(base, b)
    ref = bp.Planner(sc, information_scale=0.0).plan(b)
    np.testing.assert_allclose(r.controls, ref.controls, atol=1e-9)


def test_a_partial_goal_takes_a_full_state_or_its_components():
    u = load_scenario("unicycle-landmarks")
    assert u.goal_indices == (0, 1)
    a = u.replace(goal=[5.0, 0.5])
    b = u.replace(goal=[5.0, 0.5, 1.0])  # a full state: its goal components
    np.testing.assert_array_equal(a.goal, b.goal)
    np.testing.assert_array_equal(a.goal[:2], [5.0, 0.5])


def test_run_and_evaluate_honour_the_object_they_are_given(sc):
    small = sc.replace(goal_radius=0.05, goal_threshold=0.5)
    r = bp.run(small, seed=3, max_steps=40)
    assert r.goal_radius == 0.05
    ev = bp.evaluate(small, runs=2, seed=3, max_steps=40, executor=ThreadPoolExecutor(1))
    direct = [bp.run(small, seed=bp.run_seed(3, i), max_steps=40) for i in range(2)]
    assert [rec["steps"] for rec in ev.records] == [d.steps for d in direct]
    assert [rec["final_true_error"] for rec in ev.records] == [d.final_true_error for d in direct]
    base = bp.evaluate(sc, runs=2, seed=3, max_steps=40, executor=ThreadPoolExecutor(1))
    assert [rec["steps"] for rec in ev.records] != [rec["steps"] for rec in base.records]


def test_a_replaced_scenario_pickles_as_itself(sc):
    tight = sc.replace(u_max=0.5, horizon=9)
    for back in (pickle.loads(pickle.dumps(tight)), copy.deepcopy(tight)):
        assert back.u_max == 0.5 and back.horizon == 9
        b = sc.initial_belief(seed=1)
        np.testing.assert_array_equal(bp.plan(back, b).controls, bp.plan(tight, b).controls)


def test_models_set_from_python_are_kept_by_a_further_replace(sc):
    walk = bp.PythonDynamics(2, 2, lambda X, U: X + U, lambda x, u: (np.eye(2), np.eye(2)), sc.process_noise)
    mine = sc.replace(dynamics=walk)
    moved = mine.replace(goal=[0.5, 0.5])
    assert moved.dynamics is walk
    np.testing.assert_array_equal(moved.goal, [0.5, 0.5])
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(moved)


def _write(tmp_path, text):
    p = tmp_path / "ext.toml"
    p.write_text(textwrap.dedent(text).lstrip())
    return p


WALL = """
[[obstacles.rectangles]]
min = [5.0, 2.0]
max = [5.5, 3.0]
"""


def test_extends_appends_arrays_of_tables(tmp_path):
    base = load_scenario("two-walls")
    sc = load_scenario(_write(tmp_path, 'extends = "two-walls"\nname = "three"\n' + WALL))
    assert len(sc.obstacles) == len(base.obstacles) + 1
    np.testing.assert_array_equal(sc.obstacles[: len(base.obstacles)][0].vertices, base.obstacles[0].vertices)


def test_extends_replace_replaces_them(tmp_path):
    sc = load_scenario(
        _write(tmp_path, 'extends = "two-walls"\nname = "one"\nextends_replace = ["obstacles.rectangles"]\n' + WALL)
    )
    assert len(sc.obstacles) == 1
    np.testing.assert_array_equal(sc.obstacles[0].vertices.min(axis=0), [5.0, 2.0])
    # the rest of [obstacles] (margin, ...) is still merged from the base
    assert sc.data["obstacles"]["margin"] == load_scenario("two-walls").data["obstacles"]["margin"]


def test_extends_replace_drops_an_array_the_file_leaves_out(tmp_path):
    sc = load_scenario(
        _write(tmp_path, 'extends = "two-walls"\nname = "open"\nextends_replace = ["obstacles.rectangles"]\n')
    )
    assert sc.obstacles == ()
    # the rest of the base's [obstacles] stays
    assert sc.data["obstacles"]["margin"] == load_scenario("two-walls").data["obstacles"]["margin"]


def test_extends_replace_can_drop_a_table(tmp_path):
    sc = load_scenario(_write(tmp_path, 'extends = "two-walls"\nname = "open"\nextends_replace = ["obstacles"]\n'))
    assert sc.obstacles == () and sc.penalty is None


def test_mixture_components_append_or_replace(tmp_path):
    comp = "[[initial_belief.components]]\nmean = [2.0, 2.0]\ncovariance = 0.1\n"
    more = load_scenario(_write(tmp_path, 'extends = "light-dark"\nname = "m"\n' + comp))
    assert more.mixture_means.shape[0] == load_scenario("light-dark").mixture_means.shape[0] + 1
    only = load_scenario(
        _write(tmp_path, 'extends = "light-dark"\nname = "m"\nextends_replace = ["initial_belief.components"]\n' + comp)
    )
    np.testing.assert_array_equal(only.mixture_means, [[2.0, 2.0]])


@pytest.mark.parametrize(
    "line, match",
    [
        ('extends_replace = ["obstacles.circles"]', "does not have"),
        ('extends_replace = "obstacles"', "list of dotted key names"),
    ],
)
def test_extends_replace_errors(tmp_path, line, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_write(tmp_path, f'extends = "two-walls"\nname = "x"\n{line}\n'))


def test_extends_replace_needs_extends(tmp_path):
    # (a top-level key: before the tables)
    text = 'extends_replace = ["goal"]\n' + load_scenario("light-dark").path.read_text()
    with pytest.raises(ScenarioError, match="needs 'extends'"):
        load_scenario(_write(tmp_path, text))
