"""Scenario files: the built-in light-dark, initial beliefs, and loader errors."""

import textwrap
from pathlib import Path

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import ScenarioError, builtin_scenarios, load_scenario


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip())
    return p


def write_override(tmp_path: Path, body: str, name: str = "bad.toml") -> Path:
    return write(tmp_path, name, 'extends = "light-dark"\nname = "override"\n' + textwrap.dedent(body))


CUSTOM = """
name = "custom"
description = "a from-scratch scenario"

[dynamics]
kind = "linear"
A = [[1.0, 0.0], [0.0, 1.0]]
B = [[1.0, 0.0], [0.0, 1.0]]
process_noise = 1e-4

[sensor]
kind = "light-dark"

[goal]
state = [1.0, -1.0]
radius = 0.25
threshold = 0.8

[planner]
horizon = {horizon}
control_weight = [0.1, 0.2]
u_max = {u_max}

[initial_belief]
kind = "gaussian-mixture"
particles = 300

[[initial_belief.components]]
weight = 1.0
mean = [2.0, 0.5]
covariance = [[0.04, 0.01], [0.01, 0.04]]
"""


@pytest.fixture(scope="module")
def light_dark():
    return load_scenario("light-dark")


# ------------------------------------------------------------ light-dark


def test_light_dark_fields(light_dark):
    sc = light_dark
    assert sc.name == "light-dark"
    np.testing.assert_array_equal(sc.goal, [0.0, 0.0])
    assert sc.goal_radius == 0.5
    assert sc.goal_threshold == 0.9
    assert sc.horizon == 20
    assert sc.u_max == pytest.approx(3.16)
    np.testing.assert_allclose(sc.control_weight, 0.065 * np.eye(2), rtol=1e-15)
    assert sc.state_dim == 2 and sc.control_dim == 2
    assert sc.default_particles == 1000
    np.testing.assert_allclose(sc.mixture_weights.sum(), 1.0)
    assert "light-dark" in repr(sc)


def test_builtin_scenarios():
    names = builtin_scenarios()
    assert "light-dark" in names
    assert names == sorted(names)
    for n in names:
        assert load_scenario(n).name  # every built-in loads


def test_load_by_path_and_passthrough(light_dark):
    p = light_dark.path
    for arg in (p, str(p)):
        sc = load_scenario(arg)
        assert sc.name == "light-dark"
        np.testing.assert_array_equal(sc.control_weight, light_dark.control_weight)
    assert load_scenario(light_dark) is light_dark


def test_scenario_error_is_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_initial_belief_reproducible(light_dark):
    a = light_dark.initial_belief(1000, seed=3)
    b = light_dark.initial_belief(1000, seed=3)
    c = light_dark.initial_belief(1000, seed=4)
    assert a.n_particles == 1000 and a.dim == 2
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert not np.array_equal(a.particles, c.particles)
    np.testing.assert_allclose(a.weights, 1e-3, rtol=1e-12)


def test_initial_belief_default_size(light_dark):
    assert light_dark.initial_belief().n_particles == light_dark.default_particles


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_initial_belief_mean(light_dark, seed):
    b = light_dark.initial_belief(1000, seed=seed)
    np.testing.assert_allclose(b.mean(), [1.875, 0.25], atol=0.05)
    # Mixture covariance: 0.0625 I + between-component spread (0.125, 0.25)(.)^T.
    d = np.array([0.125, 0.25])
    np.testing.assert_allclose(b.covariance(), 0.0625 * np.eye(2) + np.outer(d, d), atol=0.02)


@pytest.mark.parametrize("n", [0, -1, 2.5, True])
def test_initial_belief_bad_n(light_dark, n):
    with pytest.raises(ValueError, match="n_particles"):
        light_dark.initial_belief(n)


@pytest.mark.parametrize("seed", [-1, 1.5])
def test_initial_belief_bad_seed(light_dark, seed):
    with pytest.raises(ValueError, match="seed"):
        light_dark.initial_belief(10, seed=seed)


# ------------------------------------------------------------ extends / merge


def test_extends_override_merges(tmp_path, light_dark):
    p = write_override(
        tmp_path,
        """
        [planner]
        horizon = 7
        """,
        name="ok.toml",
    )
    sc = load_scenario(p)
    assert sc.name == "override"
    assert sc.horizon == 7
    # Other keys of the merged [planner] table stay those of light-dark.
    assert sc.u_max == light_dark.u_max
    np.testing.assert_array_equal(sc.control_weight, light_dark.control_weight)
    np.testing.assert_array_equal(sc.goal, light_dark.goal)


def test_extends_cycle(tmp_path):
    write(tmp_path, "a.toml", 'extends = "b.toml"\nname = "a"\n')
    write(tmp_path, "b.toml", 'extends = "a.toml"\nname = "b"\n')
    with pytest.raises(ScenarioError, match="cycle"):
        load_scenario(tmp_path / "a.toml")


def test_extends_self_cycle(tmp_path):
    write(tmp_path, "self.toml", 'extends = "self.toml"\nname = "s"\n')
    with pytest.raises(ScenarioError, match="cycle"):
        load_scenario(tmp_path / "self.toml")


def test_extends_unknown(tmp_path):
    p = write(tmp_path, "x.toml", 'extends = "no-such-scenario-xyz"\nname = "x"\n')
    with pytest.raises(ScenarioError, match="no-such-scenario-xyz"):
        load_scenario(p)


# ------------------------------------------------------------ loader errors


def test_unknown_key_names_key_and_file(tmp_path):
    p = write_override(
        tmp_path,
        """
        [goal]
        radiuss = 0.5
        """,
    )
    with pytest.raises(ScenarioError, match="radiuss") as e:
        load_scenario(p)
    assert str(p) in str(e.value)
    assert "unknown" in str(e.value)


def test_unknown_top_level_key(tmp_path):
    p = write_override(tmp_path, 'colour = "red"\n')
    with pytest.raises(ScenarioError, match="colour") as e:
        load_scenario(p)
    assert str(p) in str(e.value)


def test_wrong_type(tmp_path):
    p = write_override(
        tmp_path,
        """
        [planner]
        horizon = "twenty"
        """,
    )
    with pytest.raises(ScenarioError, match=r"horizon.*must be int") as e:
        load_scenario(p)
    assert str(p) in str(e.value)


def test_bool_is_not_a_number(tmp_path):
    p = write_override(
        tmp_path,
        """
        [goal]
        radius = true
        """,
    )
    with pytest.raises(ScenarioError, match="radius"):
        load_scenario(p)


@pytest.mark.parametrize("radius", ["0", "-0.5", "0.0", "nan", "inf"])
def test_non_positive_radius(tmp_path, radius):
    p = write_override(
        tmp_path,
        f"""
        [goal]
        radius = {radius}
        """,
    )
    with pytest.raises(ScenarioError, match="radius"):
        load_scenario(p)


@pytest.mark.parametrize("threshold", ["0", "1", "0.0", "1.0", "1.5", "-0.1"])
def test_threshold_outside_unit_interval(tmp_path, threshold):
    p = write_override(
        tmp_path,
        f"""
        [goal]
        threshold = {threshold}
        """,
    )
    with pytest.raises(ScenarioError, match="threshold"):
        load_scenario(p)


@pytest.mark.parametrize("state", ["[0.0]", "[0.0, 0.0, 0.0]"])
def test_wrong_goal_length(tmp_path, state):
    p = write_override(
        tmp_path,
        f"""
        [goal]
        state = {state}
        """,
    )
    with pytest.raises(ScenarioError, match=r"goal\.state"):
        load_scenario(p)


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError, match=r"unknown scenario.*light-dark"):
        load_scenario("no-such-scenario-xyz")


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")


def test_invalid_toml(tmp_path):
    p = write(tmp_path, "broken.toml", "name = \n[[[\n")
    with pytest.raises(ScenarioError, match="TOML"):
        load_scenario(p)


def test_non_psd_covariance(tmp_path):
    p = write_override(
        tmp_path,
        """
        [[initial_belief.components]]
        weight = 1.0
        mean = [1.0, 0.0]
        covariance = [[1.0, 2.0], [2.0, 1.0]]
        """,
    )
    with pytest.raises(ScenarioError, match="positive semi-definite"):
        load_scenario(p)


def test_asymmetric_covariance(tmp_path):
    p = write_override(
        tmp_path,
        """
        [[initial_belief.components]]
        weight = 1.0
        mean = [1.0, 0.0]
        covariance = [[1.0, 0.5], [0.0, 1.0]]
        """,
    )
    with pytest.raises(ScenarioError, match="covariance"):
        load_scenario(p)


@pytest.mark.parametrize("horizon", [0, -3])
def test_horizon_zero(tmp_path, horizon):
    p = write_override(
        tmp_path,
        f"""
        [planner]
        horizon = {horizon}
        """,
    )
    with pytest.raises(ScenarioError, match="horizon"):
        load_scenario(p)


def test_non_positive_u_max(tmp_path):
    p = write_override(
        tmp_path,
        """
        [planner]
        u_max = 0
        """,
    )
    with pytest.raises(ScenarioError, match="u_max"):
        load_scenario(p)


def test_missing_required_key(tmp_path):
    text = CUSTOM.format(horizon=10, u_max=3.0).replace("threshold = 0.8\n", "")
    p = write(tmp_path, "missing.toml", text)
    with pytest.raises(ScenarioError, match="threshold"):
        load_scenario(p)


def test_unsupported_dynamics_kind(tmp_path):
    p = write_override(
        tmp_path,
        """
        [dynamics]
        kind = "unicycle"
        """,
    )
    with pytest.raises(ScenarioError, match="unicycle"):
        load_scenario(p)


def test_negative_component_weight(tmp_path):
    p = write_override(
        tmp_path,
        """
        [[initial_belief.components]]
        weight = -1.0
        mean = [1.0, 0.0]
        covariance = 0.1
        """,
    )
    with pytest.raises(ScenarioError, match="weight"):
        load_scenario(p)


# ------------------------------------------------------------ custom scenario


def test_custom_scenario_loads_and_plans(tmp_path):
    p = write(tmp_path, "custom.toml", CUSTOM.format(horizon=12, u_max=2.0))
    sc = load_scenario(p)
    assert sc.name == "custom"
    np.testing.assert_array_equal(sc.goal, [1.0, -1.0])
    assert sc.goal_radius == 0.25 and sc.goal_threshold == 0.8
    assert sc.horizon == 12
    assert sc.u_max == 2.0
    np.testing.assert_array_equal(sc.control_weight, np.diag([0.1, 0.2]))
    assert sc.default_particles == 300
    belief = sc.initial_belief(seed=1)
    assert belief.n_particles == 300
    np.testing.assert_allclose(belief.mean(), [2.0, 0.5], atol=0.05)
    res = bp.plan(sc, belief)
    assert res.success, res
    assert res.controls.shape == (12, 2)
    assert np.max(np.abs(res.states[-1] - sc.goal)) <= 1e-8
    assert np.all(np.linalg.norm(res.controls, axis=1) <= 2.0 + 1e-9)


# ------------------------------------------------------------ typed parts


def test_typed_parts_of_a_light_dark_scenario():
    sc = load_scenario("light-dark")
    spec = sc.sensor_spec
    assert spec.kind == "light-dark" and spec.model is sc.sensor and spec.landmarks is None
    ld = spec.light_dark
    sen = sc.data["sensor"]
    assert (ld.axis, ld.gain, ld.offset) == (sen.get("axis", 0), sen.get("gain", 2.0), sen.get("offset", 0.0))
    assert ld.dark_extension == sen.get("dark_extension", "clamp")
    dyn = sc.dynamics_spec
    np.testing.assert_array_equal(dyn.a, np.array(sc.data["dynamics"]["A"], dtype=float))
    np.testing.assert_array_equal(dyn.b, np.array(sc.data["dynamics"]["B"], dtype=float))
    assert dyn.model is sc.dynamics
    assert (dyn.state_dim, dyn.control_dim) == (sc.state_dim, sc.control_dim)
    assert dyn.g.shape[0] == sc.state_dim and dyn.q.shape == (dyn.g.shape[1], dyn.g.shape[1])
    assert sc.obstacle_max_aspect == 2.0 and sc.penalty is None


def test_typed_parts_of_a_range_scenario_with_obstacles():
    sc = load_scenario("two-walls")
    spec = sc.sensor_spec
    assert spec.kind == "range" and spec.light_dark is None
    np.testing.assert_array_equal(spec.landmarks, np.array(sc.data["sensor"]["landmarks"], dtype=float))
    assert sc.obstacle_max_aspect == float(sc.data["obstacles"].get("max_aspect", 2.0))
    assert sc.penalty is not None and len(sc.penalty) >= len(sc.obstacles) >= 1


def test_load_scenario_returns_a_loaded_scenario_as_is():
    sc = load_scenario("light-dark")
    assert load_scenario(sc) is sc


def test_generated_maps_load_by_name():
    """random-map-SEED and random-unicycle-map-SEED are random_map(SEED) and its unicycle."""
    from beliefplan.scenarios import random_map

    sc = bp.load_scenario("random-map-3")
    assert sc.name == "random-map-3" and sc.state_dim == 2
    assert sc.data == random_map(3).data
    uni = bp.load_scenario("random-unicycle-map-3")
    assert uni.state_dim == 3 and uni.data == random_map(3, robot="unicycle").data
    for bad in ("random-map-", "random-map--1", "random-map-3x", "random-tank-map-3"):
        with pytest.raises(ValueError, match="random-map-SEED"):
            bp.load_scenario(bad)


def test_a_generated_map_file_is_written_whole_by_concurrent_threads(tmp_path):
    """map_file from many threads on one path: no error, the file whole."""
    from concurrent.futures import ThreadPoolExecutor

    from beliefplan.random_map import map_file, random_map_toml

    texts = (random_map_toml(5), random_map_toml(6))
    path = tmp_path / "m.toml"

    def write(i):
        # Alternate texts, so that most calls rewrite the file.
        return map_file(texts[i % 2], path)

    with ThreadPoolExecutor(8) as ex:
        assert all(p == path for p in ex.map(write, range(400)))
    assert path.read_text() in texts
    assert not list(tmp_path.glob(".*.tmp")), "no temporary file left behind"
