"""Plot functions take ax=, draw only on it and return their artists; the
figures command writes the paper's three figures; --plot on plan and run."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

import beliefplan as bp
from beliefplan import plots
from beliefplan.cli import main


@pytest.fixture()
def ax():
    fig, ax = plt.subplots()
    yield ax
    plt.close(fig)


def test_information_field_is_lighter_where_the_sensor_localises():
    ld = bp.load_scenario("light-dark")
    X, Y, V = plots.information_field(ld, (-1, 4), (-1, 1), 20)
    assert V.shape == (20, 20)
    assert V[10, -1] > V[10, 0], "more information in the light (x1 large)"
    walls = bp.load_scenario("two-walls")
    X, Y, V = plots.information_field(walls, (-1, 7), (-3, 3), 40)
    near = np.unravel_index(np.argmax(V), V.shape)
    assert abs(X[near] - 3.0) < 1.0 and abs(Y[near]) < 1.0, "lightest near the beacons' centroid"


def test_plot_scenario_draws_obstacles_ellipses_landmarks_goal(ax):
    sc = bp.load_scenario("two-walls")
    out = plots.plot_scenario(sc, ax=ax, field="penalty", resolution=30)
    assert out["field"] is not None and len(out["obstacles"]) == 2 and len(out["ellipses"]) == sc.penalty.n_ellipsoids
    assert out["landmarks"] is not None and out["goal"] in ax.patches
    assert all(p in ax.patches for p in out["obstacles"])
    with pytest.raises(ValueError, match="field"):
        plots.plot_scenario(sc, ax=ax, field="heat")


def test_plot_plan_and_run_and_history(ax):
    sc = bp.load_scenario("two-walls")
    b = sc.initial_belief(300, seed=0)
    r = bp.plan(sc, b)
    out = plots.plot_plan(r, ax=ax, belief=b)
    assert out["plan"] in ax.lines and out["convex"] in ax.lines and out["particles"] is not None
    assert np.allclose(out["plan"].get_xydata(), r.states[:, :2])
    run = bp.run("light-dark", seed=0, n_particles=300, record_particles=[0, 10])
    assert set(run.particle_snapshots) == {0, 10} and run.particle_snapshots[0][0].shape == (300, 2)
    o2 = plots.plot_run(run, ax=ax, plans=True)
    assert o2["true"] in ax.lines and len(o2["plans"]) == len(run.plans) and set(o2["clouds"]) == {0, 10}
    # The cloud shrinks once the robot has been in the light.
    spread = {k: np.trace(np.cov(p.T)) for k, (p, _) in run.particle_snapshots.items()}
    assert spread[10] < 0.5 * spread[0]
    with pytest.raises(ValueError, match="record_particles"):
        bp.run("light-dark", record_particles=[-1])
    fig2, ax2 = plt.subplots()
    h = plots.plot_run_history(run, ax=ax2)
    assert np.allclose(h["goal_probability"].get_ydata(), run.goal_probability)
    plt.close(fig2)


def test_plot_evaluation(ax):
    ev = bp.evaluate(
        "light-dark",
        "belief",
        runs=3,
        seed=0,
        progress=False,
        executor=__import__("concurrent.futures").futures.ThreadPoolExecutor(1),
        n_particles=200,
    )
    out = plots.plot_evaluation([ev], ax=ax)
    assert len(out["histograms"]) == 1 and sum(p.get_height() for p in out["histograms"][0]) == 3


def test_animation_writes_a_gif(tmp_path):
    pytest.importorskip("PIL")
    sc = bp.load_scenario("light-dark")
    run = bp.run(sc, seed=0, n_particles=200)
    p = plots.animate_run(run, sc, tmp_path / "run.gif", field=None)
    assert p.stat().st_size > 1000


def test_figures_and_plot_options(tmp_path, capsys):
    assert main(["figures", "--out", str(tmp_path), "--particles", "300"]) == 0
    for name in ["fig2_light_dark.png", "fig3_two_walls.png", "fig4_house.png"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert main(["plan", "light-dark-obstacle", "--particles", "200", "--plot", str(tmp_path / "p.png")]) == 0
    assert main(["run", "light-dark", "--particles", "200", "--plot", str(tmp_path / "r.png")]) == 0
    assert (tmp_path / "p.png").exists() and (tmp_path / "r.png").exists()
    assert main(["figures", "--particles", "0"]) == 2


def test_every_subcommand_has_help_and_runs_on_every_builtin_scenario(tmp_path, capsys):
    from beliefplan.scenario import builtin_scenarios

    for cmd in ["scenarios", "plan", "run", "evaluate", "table", "figures"]:
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
        assert "usage" in capsys.readouterr().out
    for name in builtin_scenarios():
        assert main(["plan", name, "--particles", "200", "--json", str(tmp_path / f"{name}.json")]) in (0, 1)
        assert (tmp_path / f"{name}.json").exists()
        assert main(["run", name, "--particles", "200", "--max-steps", "5"]) in (0, 1)
        assert main(["evaluate", name, "--runs", "1", "--particles", "200", "--max-steps", "3", "--workers", "1"]) == 0
    assert (
        main(
            [
                "evaluate",
                "light-dark",
                "--runs",
                "2",
                "--particles",
                "200",
                "--workers",
                "1",
                "--plot",
                str(tmp_path / "e.png"),
            ]
        )
        == 0
    )
    assert (tmp_path / "e.png").stat().st_size > 1000
    # Bad arguments fail cleanly with exit code 2 and a message.
    assert main(["plan", "no-such-scenario"]) == 2
    assert main(["evaluate", "light-dark", "--runs", "0"]) == 2
    assert main(["evaluate", "light-dark", "--policy", "nope", "--runs", "1"]) == 2
    assert main(["run", "two-walls", "--policy", "platt"]) == 2
    err = capsys.readouterr().err
    assert "no-such-scenario" in err and "--runs" in err and "nope" in err and "light-dark" in err


def test_run_gif_and_public_docstrings(tmp_path):
    pytest.importorskip("PIL")
    assert main(["run", "light-dark", "--particles", "200", "--gif", str(tmp_path / "r.gif")]) == 0
    assert (tmp_path / "r.gif").stat().st_size > 1000
    import inspect

    for name in bp.__all__:
        obj = getattr(bp, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert (obj.__doc__ or "").strip(), f"beliefplan.{name} has no docstring"
    for name in plots.__all__:
        assert (getattr(plots, name).__doc__ or "").strip(), f"plots.{name} has no docstring"
