"""The paper's three figures, regenerated (``beliefplan figures``).

- ``fig2_light_dark.png``: light-dark, shaded by the information weight
  (lighter = more information), our plan and Platt's (its hypothesis path)
  from the same two-mode belief.
- ``fig3_two_walls.png``: two walls, three beacons; the convex plan (phase 1)
  through the walls and the obstacle plan (phase 2) around them, over the
  information field and over the obstacle penalty.
- ``fig4_house.png``: the house, across it at K = 100 and within room 1 at K = 30.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["figure_house", "figure_light_dark", "figure_two_walls", "paper_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_light_dark(particles: int = 1000, seed: int = 0, horizon: int = 20):
    """Fig. 2: ours and Platt's plan over the light-dark shading. Returns the figure.

    Ours is drawn on top (solid), Platt's beneath it (thinner, dashed, half
    transparent), so that our return leg along x2 = 0 stays visible where the
    two paths share it."""
    from . import _core
    from .planning import plan
    from .plots import legend_outside, plan_summary, plot_plan, plot_scenario
    from .scenario import load_scenario

    plt = _plt()
    sc = load_scenario("light-dark")
    b = sc.initial_belief(particles, seed=seed)
    ours = plan(sc, b, horizon)
    theirs = _core.PlattPlanner(goal=sc.goal, u_max=sc.u_max).plan(b._core, horizon)
    fig, ax = plt.subplots(figsize=(10, 5))
    far = float(theirs.states[:, 0].max())
    plot_scenario(sc, ax, xlim=(-1.0, 7.0), ylim=(-1.5, 2.0), title="")
    drawn = plot_plan(ours, ax, belief=b, label=f"ours (SQP, {ours.solve_time * 1e3:.2f} ms)", title="", legend=False)
    drawn["plan"].set_linestyle("-")
    drawn["plan"].set_zorder(9)
    ax.plot(
        theirs.states[:, 0],
        theirs.states[:, 1],
        "--",
        color="tab:red",
        lw=1.2,
        alpha=0.75,
        marker="s",
        ms=2.5,
        zorder=7,
        label=f"Platt Problem 1 ({(theirs.setup_time + theirs.solve_time) * 1e3:.0f} ms)",
    )
    if far > 7.0:
        ax.annotate(
            f"Platt's plan runs on to x = {far:.1f} m\n(its reward grows without bound in the light)",
            xy=(6.9, float(theirs.states[np.argmax(theirs.states[:, 0] > 6.9), 1])),
            xytext=(3.6, 1.4),
            fontsize=8,
            color="black",
            arrowprops={"arrowstyle": "->", "color": "black"},
        )
    ax.set_title(f"Light-dark: N = {particles}, K = {horizon}; ours: {plan_summary(ours)}", fontsize=10)
    legend_outside(ax, fontsize=8)
    fig.tight_layout()
    return fig


def figure_two_walls(particles: int = 1000, seed: int = 0):
    """Fig. 3: the two phases over the information field and over the penalty. Returns the figure."""
    from .planning import plan
    from .plots import legend_outside, plan_summary, plot_plan, plot_scenario
    from .scenario import load_scenario

    plt = _plt()
    sc = load_scenario("two-walls")
    b = sc.initial_belief(particles, seed=seed)
    r = plan(sc, b)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.5))
    for ax, field, title in [
        (axes[0], "information", "over the information (lighter = more)"),
        (axes[1], "penalty", "over the obstacle penalty (log10)"),
    ]:
        plot_scenario(sc, ax, field=field, extra_points=[r.states, r.convex_states], title="")
        plot_plan(r, ax, belief=b, label="obstacle plan (phase 2, beta = 1)", title="", legend=False)
        ax.set_title(f"Two walls, {title}\n{plan_summary(r)}", fontsize=10)
    legend_outside(axes[1])
    fig.tight_layout()
    return fig


def figure_house(particles: int = 1000, seed: int = 0):
    """Fig. 4: across the house at K = 100 and within room 1 at K = 30. Returns the figure."""
    from .planning import plan
    from .plots import legend_outside, plan_summary, plot_plan, plot_scenario
    from .scenario import load_scenario

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.5))
    for ax, name in zip(axes, ["house", "house-room"], strict=True):
        sc = load_scenario(name)
        b = sc.initial_belief(particles, seed=seed)
        r = plan(sc, b)
        plot_scenario(sc, ax, ellipses=False, extra_points=[r.states], title="")
        plot_plan(r, ax, belief=b, label="plan (MAP)", title="", legend=False)
        ax.set_title(f"{name}, K = {r.horizon}\n{plan_summary(r)}", fontsize=10)
    legend_outside(axes[1])
    fig.tight_layout()
    return fig


def figure_unicycle(particles: int = 1000, seed: int = 0):
    """Beyond the paper: a unicycle (heading drawn as arrows) among range-bearing
    landmarks, and through the two walls. Returns the figure."""
    from .planning import plan
    from .plots import legend_outside, plan_summary, plot_plan, plot_scenario
    from .scenario import load_scenario

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(15, 5.5))
    for ax, name in zip(axes, ["unicycle-landmarks", "unicycle-two-walls"], strict=True):
        sc = load_scenario(name)
        b = sc.initial_belief(particles, seed=seed)
        r = plan(sc, b)
        plot_scenario(sc, ax, extra_points=[r.states], title="")
        plot_plan(r, ax, belief=b, heading=sc.angles[0], label="plan (MAP), heading arrows", title="", legend=False)
        ax.set_title(f"{name}: a unicycle, K = {r.horizon}, the goal its position\n{plan_summary(r)}", fontsize=10)
    legend_outside(axes[1])
    fig.tight_layout()
    return fig


def paper_figures(out_dir=".", particles: int = 1000, seed: int = 0) -> list[Path]:
    """Writes the paper's three figures and the unicycle figure as PNG into ``out_dir``; returns their paths."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in [
        ("fig2_light_dark.png", figure_light_dark),
        ("fig3_two_walls.png", figure_two_walls),
        ("fig4_house.png", figure_house),
        ("fig5_unicycle.png", figure_unicycle),
    ]:
        fig = make(particles=particles, seed=seed)
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
