"""Regression tests for problems a review found: a forked process pool with a
running Rust thread pool, unpicklable settings, seeds out of range, and names
of built-in scenarios shadowed by files in the working directory."""

import pytest

import beliefplan as bp


def test_evaluate_with_many_particles_does_not_hang():
    # 30000 particles start rayon in the parent's check run; the default pool
    # must not fork that state into its workers.
    ev = bp.evaluate("light-dark", runs=2, seed=0, progress=False, n_particles=30_000, max_steps=3)
    assert len(ev.records) == 2
    assert all(r["steps"] == 3 for r in ev.records)


def test_evaluate_accepts_settings_objects():
    ev = bp.evaluate(
        "light-dark", runs=2, seed=0, progress=False, settings=bp.SqpSettings(max_iterations=50), max_steps=2
    )
    assert len(ev.records) == 2


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, True])
def test_seeds_out_of_range_are_value_errors(seed):
    with pytest.raises(ValueError, match="seed"):
        bp.ParticleFilter("light-dark", seed=seed)
    with pytest.raises(ValueError, match="seed"):
        bp.TrueSystem("light-dark", seed=seed)


def test_builtin_names_win_over_files_in_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "light-dark").mkdir()
    monkeypatch.chdir(tmp_path)
    sc = bp.load_scenario("light-dark")
    assert sc.name == "light-dark" and sc.horizon == 20


def test_huge_horizon_is_a_value_error():
    sc = bp.load_scenario("light-dark")
    b = sc.initial_belief(100, seed=0)
    with pytest.raises(ValueError, match="horizon"):
        bp.plan(sc, b, horizon=2**62)


def test_negative_sensor_axis_is_a_scenario_error(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('extends = "light-dark"\n[sensor]\naxis = -1\n')
    with pytest.raises(bp.ScenarioError, match="axis"):
        bp.load_scenario(p)


def test_infinite_control_box_side_in_toml(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('extends = "light-dark"\n[planner]\ncontrol_lower = [-inf, -5.0]\ncontrol_upper = [inf, 5.0]\n')
    sc = bp.load_scenario(p)
    r = bp.plan(sc, sc.initial_belief(300, seed=0))
    assert r.success and r.clarabel_solves == 0
