"""Issue 15, item 6: the plots a robotics reader reads. Titles that say the
outcome in words, axes in metres, a labelled colour bar for the heat map,
labelled replans, legends off the data, distinct colours for a plan and a run
on one axes, frames that later plots extend, the goal radius on the
evaluation histogram, Fig. 2's return leg on top, plain tick labels and a
marked lower bound in the table plot, an animation that shows the belief."""

import dataclasses
import types

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.colors import to_rgba

import beliefplan as bp
from beliefplan import plots
from beliefplan.evaluation import Evaluation
from beliefplan.planning import Planner
from beliefplan.table import plot_table


@pytest.fixture()
def ax():
    fig, ax = plt.subplots()
    yield ax
    plt.close(fig)


@pytest.fixture(scope="module")
def light_dark():
    sc = bp.load_scenario("light-dark")
    return sc, sc.initial_belief(300, seed=0)


@pytest.fixture(scope="module")
def ld_run():
    return bp.run("light-dark", seed=0, n_particles=200, record_particles=range(201))


def test_plan_title_says_solved_and_axes_are_in_metres(ax, light_dark):
    sc, b = light_dark
    r = bp.plan(sc, b)
    assert plots.plot_scenario(sc, ax, resolution=20)["title"].get_text() == "light-dark"
    out = plots.plot_plan(r, ax, belief=b)
    title = ax.get_title()
    assert out["title"] is not None and title == out["title"].get_text()
    assert title.startswith("light-dark") and "plan solved in" in title and f"{r.iterations} iteration" in title
    assert "(m)" in ax.get_xlabel() and "(m)" in ax.get_ylabel()
    assert not out["failed"] and out["plan"].get_label() == "plan (MAP)"


def test_a_failed_plan_is_drawn_and_titled_as_failed(ax, light_dark):
    sc, b = light_dark
    r = Planner(sc, {"max_iterations": 2}).plan(b)
    assert not r.success and r.status == "max_iterations"
    out = plots.plot_plan(r, ax, scenario=sc)
    assert out["failed"]
    assert "FAILED" in out["plan"].get_label() and "max_iterations" in out["plan"].get_label()
    assert out["plan"].get_linestyle() == ":"
    assert to_rgba(out["plan"].get_color()) == to_rgba("tab:red")
    assert ax.get_title().startswith("light-dark") and "plan FAILED: max_iterations" in ax.get_title()
    assert plots.plan_summary(r).startswith("plan FAILED")


def test_title_keyword_none_automatic_empty_none_string_given(ax, light_dark):
    sc, b = light_dark
    r = bp.plan(sc, b)
    assert plots.plot_plan(r, ax, title="")["title"] is None and ax.get_title() == ""
    assert plots.plot_plan(r, ax, title="mine")["title"].get_text() == "mine"


def test_the_heat_map_has_a_labelled_colorbar(ax):
    sc = bp.load_scenario("two-walls")
    out = plots.plot_scenario(sc, ax, resolution=20)
    assert out["colorbar"] is not None and "information" in out["colorbar"].ax.get_xlabel()
    fig2, (a2, a3, a4) = plt.subplots(1, 3)
    pen = plots.plot_scenario(sc, a2, field="penalty", resolution=20)
    assert pen["colorbar"] is not None and "penalty" in pen["colorbar"].ax.get_xlabel()
    assert plots.plot_scenario(sc, a3, field=None)["colorbar"] is None
    assert plots.plot_scenario(sc, a4, resolution=20, colorbar=False)["colorbar"] is None
    plt.close(fig2)


def test_run_title_in_words_and_replans_have_one_legend_entry(ax):
    run = bp.run("two-walls", seed=0, n_particles=200)
    out = plots.plot_run(run, ax, plans=True)
    title = ax.get_title()
    assert title.startswith("two-walls, belief policy")
    assert run.reached and "reached the goal" in title and "no collision" in title
    assert "True" not in title and "False" not in title
    labels = [t.get_text() for t in out["legend"].get_texts()]
    assert sum("replans" in lab for lab in labels) == 1, labels
    assert len(out["plans"]) == len(run.plans) > 1


def test_the_legend_is_outside_the_data(ax, light_dark):
    sc, b = light_dark
    plots.plot_scenario(sc, ax, resolution=20, colorbar=False)
    out = plots.plot_plan(bp.plan(sc, b), ax, belief=b)
    ax.figure.canvas.draw()
    legend_box = out["legend"].get_window_extent()
    assert legend_box.x0 >= ax.get_window_extent().x1


def test_plan_and_run_composed_have_distinct_colours(ax, light_dark, ld_run):
    sc, b = light_dark
    p = plots.plot_plan(bp.plan(sc, b), ax)
    r = plots.plot_run(ld_run, ax)
    colours = [to_rgba(line.get_color()) for line in (p["plan"], r["true"], r["map"])]
    assert len(set(colours)) == 3, colours


def test_a_later_run_outside_the_scenario_frame_is_not_clipped(ax, ld_run):
    sc = bp.load_scenario("light-dark")
    plots.plot_scenario(sc, ax, resolution=20)
    x1 = ax.get_xlim()[1]
    far = dataclasses.replace(ld_run, true_states=ld_run.true_states + np.array([x1 + 5.0, 3.0]))
    assert far.true_states[:, 0].max() > x1
    plots.plot_run(far, ax)
    lo, hi = ax.get_xlim()
    yhi = ax.get_ylim()[1]
    assert lo <= far.true_states[:, 0].min() and hi >= far.true_states[:, 0].max()
    assert yhi >= far.true_states[:, 1].max()
    # Explicit limits stay fixed.
    fig2, ax2 = plt.subplots()
    plots.plot_scenario(sc, ax2, xlim=(-1, 5), ylim=(-1, 1), resolution=20)
    plots.plot_run(far, ax2)
    assert ax2.get_xlim() == (-1.0, 5.0)
    plt.close(fig2)


def _evaluation(errors, policy="belief", scenario="light-dark"):
    records = [{"final_true_error": e, "success": e < 0.5, "reached": True} for e in errors]
    return Evaluation(scenario, policy, len(errors), 0, records=records)


def test_the_evaluation_histogram_has_the_goal_radius_and_a_title(ax):
    evs = [_evaluation([0.1, 0.2, 0.6]), _evaluation([0.3, 0.7, 0.8], "baseline")]
    out = plots.plot_evaluation(evs, ax)
    radius = bp.load_scenario("light-dark").goal_radius
    assert out["goal_radius"] is not None and np.allclose(out["goal_radius"].get_xdata(), radius)
    assert "goal radius" in out["goal_radius"].get_label()
    assert "light-dark" in ax.get_title() and "(m)" in ax.get_xlabel()
    assert [sum(p.get_height() for p in h) for h in out["histograms"]] == [3, 3]
    fig2, ax2 = plt.subplots()
    given = plots.plot_evaluation(evs, ax2, goal_radius=0.3)
    assert np.allclose(given["goal_radius"].get_xdata(), 0.3)
    ax2.clear()
    # The radius the runs used (an evaluation's options) wins over the scenario file's.
    ev = _evaluation([0.1, 0.2], scenario="not-a-builtin")
    opts = types.SimpleNamespace(**{f.name: getattr(ev, f.name) for f in dataclasses.fields(ev)})
    opts.success_rate, opts.options = ev.success_rate, {"goal_radius": 0.25}
    assert np.allclose(plots.plot_evaluation(opts, ax2)["goal_radius"].get_xdata(), 0.25)
    assert plots.plot_evaluation(ev, ax2)["goal_radius"] is None, "no radius known: no line"
    plt.close(fig2)


def test_history_axes_and_title(ax, ld_run):
    out = plots.plot_run_history(ld_run, ax)
    assert ax.get_xlabel() == "step" and ax.get_ylabel() and "light-dark" in out["title"].get_text()


def test_animate_run_refuses_a_path_that_is_not_a_gif(tmp_path, ld_run):
    sc = bp.load_scenario("light-dark")
    for name in ["x.png", "x"]:
        with pytest.raises(ValueError, match=r"\.gif") as e:
            plots.animate_run(ld_run, sc, tmp_path / name)
        assert (".png" in str(e.value)) == (name == "x.png")
        assert not (tmp_path / name).exists()


def test_a_frame_shows_particles_the_current_plan_and_the_position(ax, ld_run):
    sc = bp.load_scenario("light-dark")
    plots.plot_scenario(sc, ax, field=None)
    step = 5
    out = plots.plot_run_frame(ld_run, step, ax)
    assert isinstance(out["particles"], PathCollection) and out["particles"] in ax.collections
    assert len(out["particles"].get_offsets()) > 0
    j = int(np.nonzero(ld_run.plan_steps <= step)[0][-1])
    assert np.allclose(out["plan"].get_xydata(), ld_run.plans[j][:, :2])
    assert np.allclose(out["position"].get_xydata(), ld_run.true_states[step : step + 1, :2])
    assert len(out["true"].get_xydata()) == step + 1 and out["note"] is None
    assert f"step {step} of {ld_run.steps}" in out["title"].get_text()
    # Updating the same artists moves them to another step.
    plots.plot_run_frame(ld_run, 0, ax, artists=out)
    assert len(out["true"].get_xydata()) == 1
    # A run without snapshots says so in the frame.
    bare = dataclasses.replace(ld_run, particle_snapshots={})
    fig2, ax2 = plt.subplots()
    assert plots.plot_run_frame(bare, 3, ax2)["note"] is not None
    plt.close(fig2)


def test_the_gif_frames_contain_the_particle_cloud(tmp_path):
    Image = pytest.importorskip("PIL.Image")
    sc = bp.load_scenario("light-dark")
    short = bp.run(sc, seed=0, n_particles=200, max_steps=6, record_particles=range(7))
    path = plots.animate_run(short, sc, tmp_path / "run.gif", field=None)
    im = Image.open(path)
    assert im.n_frames == len(short.true_states) == 7
    cyan = np.array([int(255 * c) for c in to_rgba("tab:cyan")[:3]])
    im.seek(im.n_frames // 2)
    rgb = np.asarray(im.convert("RGB"), dtype=int)
    assert (np.abs(rgb - cyan).sum(axis=2) < 60).sum() > 20, "particles drawn in the frame"


def test_figures_fig2_ours_on_top_and_fig4_titles_in_words():
    from beliefplan.figures import figure_house, figure_light_dark

    fig = figure_light_dark(particles=100)
    ax = fig.axes[0]
    ours = next(line for line in ax.lines if line.get_label().startswith("ours"))
    platt = next(line for line in ax.lines if line.get_label().startswith("Platt"))
    assert ours.get_zorder() > platt.get_zorder() and platt.get_linewidth() < ours.get_linewidth()
    assert platt.get_linestyle() == "--" and platt.get_alpha() < 1
    plt.close(fig)
    fig = figure_house(particles=200)
    titles = [a.get_title() for a in fig.axes if a.get_title()]
    assert len(titles) == 2
    for t in titles:
        assert "True" not in t and "False" not in t and ("solved" in t or "FAILED" in t)
    plt.close(fig)


def _table_rows():
    rows = []
    for (k, n), ours, platt, status in [
        ((20, 100), 2e-4, 0.8, "Solved"),
        ((20, 1000), 4e-4, 9.0, "Solved"),
        ((20, 10000), 2e-3, 120.0, "MaxTime"),
        ((10, 1000), 2e-4, 3.0, "Solved"),
        ((50, 1000), 1e-3, 40.0, "Solved"),
    ]:
        rows.append(
            {
                "K": k,
                "N": n,
                "ours": {"time": ours},
                "platt": {"time": platt, "solver_status": status},
                "paper": {"time": 0.3},
            }
        )
    return rows


def test_table_plot_plain_tick_labels_and_the_time_limited_point_marked():
    fig, axes = plot_table(_table_rows())
    fig.canvas.draw()
    for a in axes:
        labels = [t.get_text() for t in a.get_xticklabels() + a.get_yticklabels()]
        labels += [t.get_text() for t in a.get_xticklabels(minor=True) + a.get_yticklabels(minor=True)]
        assert labels and all("\\" not in s and "^" not in s and "times" not in s for s in labels), labels
    assert "20" in [t.get_text() for t in axes[1].get_xticklabels()]
    assert "1000" in [t.get_text() for t in axes[0].get_xticklabels()]
    marks = [t.get_text() for t in axes[0].texts if t.get_text().startswith("≥")]
    assert marks == ["≥ 120 s (time limit)"]
    assert not [t for t in axes[1].texts if t.get_text().startswith("≥")], "no limited point at N = 1000"
    bound = [line for line in axes[0].lines if "lower bound" in line.get_label()]
    assert len(bound) == 1 and bound[0].get_marker() == "^"
    assert np.allclose(bound[0].get_xydata(), [[10000, 120.0]])
    plt.close(fig)
