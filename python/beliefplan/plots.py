"""Plots of scenarios, plans, closed-loop runs and evaluations (matplotlib).

Every function takes ``ax=`` (a new figure when omitted), draws only on it
(no global state, no ``plt.show``) and returns a dict of what it drew, so a
caller can restyle or remove artists. matplotlib is an optional dependency
(``pip install beliefplan[plot]``).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "animate_run",
    "information_field",
    "penalty_field",
    "plot_evaluation",
    "plot_plan",
    "plot_run",
    "plot_run_history",
    "plot_scenario",
]


def _axes(ax):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=(6, 4.5))
    return ax


def _bounds(scenario, extra=()):
    """A frame around the start, goal, obstacles, landmarks and ``extra`` points."""
    pts = [np.atleast_2d(scenario.goal[:2])]
    pts.append(np.atleast_2d(np.asarray(scenario.mixture_means)[:, :2]))
    for o in scenario.obstacles:
        pts.append(o.vertices)
    lm = scenario.sensor_spec.landmarks
    if lm is not None:
        pts.append(lm)
    for e in extra:
        if e is not None and len(e):
            pts.append(np.atleast_2d(np.asarray(e, float))[:, :2])
    p = np.vstack(pts)
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = 0.08 * max(hi - lo) + 0.3
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def _grid_points(scenario, xlim, ylim, resolution: int):
    """The grid (X, Y) and its points as full states (M, n_x), the other coordinates 0."""
    xs = np.linspace(xlim[0], xlim[1], resolution)
    ys = np.linspace(ylim[0], ylim[1], resolution)
    X, Y = np.meshgrid(xs, ys)
    points = np.zeros((X.size, scenario.state_dim))
    points[:, 0], points[:, 1] = X.ravel(), Y.ravel()
    return X, Y, points


def information_field(scenario, xlim, ylim, resolution: int = 160):
    """-log10 trace W(x) on a grid of the first two state coordinates (the
    others 0): (X, Y, values). W is the cost's weight on the spread, small
    where the sensors localise, so larger values mean more information
    (lighter in :func:`plot_scenario`, as the paper shades it). One call
    into the core for the whole grid."""
    from . import _core

    X, Y, points = _grid_points(scenario, xlim, ylim, resolution)
    return X, Y, _core.information_field(scenario.sensor, points).reshape(X.shape)


def penalty_field(scenario, xlim, ylim, resolution: int = 160):
    """The obstacle penalty (as the planner sees it at the MAP) on a grid: (X, Y, values)."""
    X, Y, points = _grid_points(scenario, xlim, ylim, resolution)
    if scenario.penalty is None:
        return X, Y, np.zeros_like(X)
    return X, Y, scenario.penalty.values(points).reshape(X.shape)


def _draw_field(ax, scenario, field: str | None, xlim, ylim, resolution: int):
    """The heat map of :func:`plot_scenario` (None when ``field`` is None)."""
    if field == "information":
        X, Y, V = information_field(scenario, xlim, ylim, resolution)
        return ax.pcolormesh(X, Y, V, cmap="gray", shading="auto")
    if field == "penalty":
        X, Y, V = penalty_field(scenario, xlim, ylim, resolution)
        return ax.pcolormesh(X, Y, np.log10(np.maximum(V, 1e-6)), cmap="magma", shading="auto")
    if field is not None:
        raise ValueError(f"field must be 'information', 'penalty' or None, got {field!r}")
    return None


def _draw_obstacles(ax, scenario, ellipses: bool) -> tuple[list, list]:
    """The obstacles' true geometry and (``ellipses``) their covering ellipses: (polygons, ellipses)."""
    from matplotlib.patches import Ellipse, Polygon

    from .geometry import covering_ellipses

    polygons, covers = [], []
    for shape in scenario.obstacles:
        polygons.append(
            ax.add_patch(
                Polygon(
                    shape.vertices, closed=True, facecolor="#8b5a2b", edgecolor="black", lw=0.8, alpha=0.9, zorder=3
                )
            )
        )
        if ellipses:
            for c, semi, axes in covering_ellipses(shape, scenario.obstacle_max_aspect):
                ang = np.degrees(np.arctan2(axes[1, 0], axes[0, 0]))
                covers.append(
                    ax.add_patch(
                        Ellipse(
                            c,
                            2 * semi[0],
                            2 * semi[1],
                            angle=ang,
                            fill=False,
                            edgecolor="tab:orange",
                            lw=0.6,
                            ls="--",
                            zorder=4,
                        )
                    )
                )
    return polygons, covers


def _draw_markers(ax, scenario) -> dict:
    """Landmarks, the initial belief's component means and the goal region: their artists."""
    from matplotlib.patches import Circle

    out: dict = {"landmarks": None}
    lm = scenario.sensor_spec.landmarks
    if lm is not None:
        out["landmarks"] = ax.scatter(
            lm[:, 0], lm[:, 1], marker="*", s=160, c="gold", edgecolors="black", zorder=6, label="landmarks"
        )
    means = np.asarray(scenario.mixture_means)
    out["start"] = ax.scatter(
        means[:, 0], means[:, 1], marker="x", c="tab:blue", s=50, zorder=6, label="initial belief modes"
    )
    out["goal"] = ax.add_patch(
        Circle(
            scenario.goal[:2],
            scenario.goal_radius,
            fill=False,
            edgecolor="tab:green",
            lw=1.5,
            zorder=6,
            label="goal region",
        )
    )
    return out


def plot_scenario(
    scenario,
    ax=None,
    *,
    field: str | None = "information",
    xlim=None,
    ylim=None,
    ellipses: bool = True,
    resolution: int = 160,
    extra_points=(),
):
    """The map of a scenario.

    Parameters
    ----------
    scenario : Scenario
    ax : matplotlib Axes, optional
        Drawn on; a new figure's when omitted.
    field : {"information", "penalty", None}
        The heat map: the information (lighter = more, see
        :func:`information_field`), the obstacle penalty (log10), or none.
    xlim, ylim : (float, float), optional
        The frame; by default one around everything drawn and ``extra_points``.
    ellipses : bool
        Draw the covering ellipses of the obstacles too.
    resolution : int
        Grid points per side of the heat map.
    extra_points : sequence of arrays
        Points (paths) the default frame must contain.

    Returns
    -------
    dict
        ``field``, ``obstacles``, ``ellipses``, ``landmarks``, ``start``,
        ``goal``: the artists drawn.

    Notes
    -----
    The map shows a heat map of the information (``field="information"``,
    lighter = more, see :func:`information_field`)
    or of the obstacle penalty (``"penalty"``, log scale), obstacles as their
    true geometry and (``ellipses``) their covering ellipses, landmarks, the
    initial belief's component means, the goal region. Returns the artists."""
    ax = _axes(ax)
    if xlim is None or ylim is None:
        bx, by = _bounds(scenario, extra_points)
        xlim = bx if xlim is None else xlim
        ylim = by if ylim is None else ylim
    out: dict = {"field": None, "obstacles": [], "ellipses": [], "landmarks": None, "start": None, "goal": None}
    out["field"] = _draw_field(ax, scenario, field, xlim, ylim, resolution)
    out["obstacles"], out["ellipses"] = _draw_obstacles(ax, scenario, ellipses)
    out.update(_draw_markers(ax, scenario))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    return out


def _draw_headings(ax, states: np.ndarray, heading: int, color, max_arrows: int = 40):
    """Arrows along the heading component ``heading`` of ``states`` (at most ``max_arrows``)."""
    s = np.asarray(states, dtype=float)
    k = max(1, len(s) // max_arrows)
    pts = s[::k]
    span = np.ptp(s[:, :2], axis=0).max() if len(s) > 1 else 1.0
    length = 0.04 * max(span, 1e-9)
    th = pts[:, heading]
    return ax.quiver(
        pts[:, 0],
        pts[:, 1],
        length * np.cos(th),
        length * np.sin(th),
        angles="xy",
        scale_units="xy",
        scale=1.0,
        color=color,
        width=0.004,
        zorder=9,
    )


def plot_plan(
    result,
    ax=None,
    *,
    belief=None,
    label: str = "plan (MAP)",
    color="tab:red",
    convex: bool = True,
    max_particles: int = 400,
    heading: int | None = None,
):
    """A plan's MAP trajectory, phase 1's (convex) trajectory when there was
    one, and a sample of the initial particles.

    Parameters
    ----------
    result : PlanResult
    ax : matplotlib Axes, optional
    belief : ParticleBelief, optional
        Its particles are drawn (at most ``max_particles``).
    label, color : str
        Of the plan's line.
    convex : bool
        Draw phase 1's trajectory when the result has one.
    heading : int, optional
        The state index of a heading (a unicycle's 2, ``Scenario.angles``):
        arrows show it along the plan.

    Returns
    -------
    dict
        ``plan``, ``convex`` (Line2D or None), ``particles`` (PathCollection
        or None), ``headings`` (Quiver or None).
    """
    ax = _axes(ax)
    out: dict = {"plan": None, "convex": None, "particles": None, "headings": None}
    s = np.asarray(result.states)
    if belief is not None:
        p = belief.particles
        step = max(1, len(p) // max_particles)
        out["particles"] = ax.scatter(
            p[::step, 0], p[::step, 1], s=3, c="tab:cyan", alpha=0.5, zorder=5, label="initial particles"
        )
    conv = getattr(result, "convex_states", None)
    if convex and conv is not None:
        (out["convex"],) = ax.plot(
            conv[:, 0],
            conv[:, 1],
            "--",
            color="tab:purple",
            lw=1.5,
            marker=".",
            ms=4,
            zorder=7,
            label="convex plan (phase 1, beta = 0)",
        )
    (out["plan"],) = ax.plot(s[:, 0], s[:, 1], "-", color=color, lw=2, marker="o", ms=3, zorder=8, label=label)
    if heading is not None:
        out["headings"] = _draw_headings(ax, s, heading, color)
    return out


def plot_run(run, ax=None, *, plans: bool = False, clouds: bool = True, max_particles: int = 300):
    """A closed-loop run: the true path, the MAP path, every plan made and
    the particle clouds the run recorded.

    Parameters
    ----------
    run : RunResult
    ax : matplotlib Axes, optional
    plans : bool
        Draw every plan's MAP trajectory (thin grey).
    clouds : bool
        Draw the clouds of ``run.particle_snapshots`` (``run(...,
        record_particles=[...])``), coloured from early to late.
    max_particles : int
        At most this many particles per cloud.

    Returns
    -------
    dict
        ``true``, ``map`` (Line2D), ``plans`` (list), ``clouds`` ({step:
        PathCollection}), ``headings`` (the true headings' Quiver when the
        state has an angle, ``run.angles``, else None).
    """
    import matplotlib

    ax = _axes(ax)
    out: dict = {"true": None, "map": None, "plans": [], "clouds": {}, "headings": None}
    snaps = getattr(run, "particle_snapshots", {}) or {}
    if clouds and snaps:
        cmap = matplotlib.colormaps["viridis"]
        last = max(snaps) or 1
        for step in sorted(snaps):
            p, _ = snaps[step]
            k = max(1, len(p) // max_particles)
            out["clouds"][step] = ax.scatter(
                p[::k, 0], p[::k, 1], s=4, color=cmap(step / last), alpha=0.6, zorder=5, label=f"particles, step {step}"
            )
    if plans:
        for p in run.plans:
            (line,) = ax.plot(p[:, 0], p[:, 1], "-", color="tab:gray", lw=0.6, alpha=0.6, zorder=6)
            out["plans"].append(line)
    t, m = run.true_states, run.map_estimates
    (out["true"],) = ax.plot(t[:, 0], t[:, 1], "-", color="tab:red", lw=2, zorder=8, label="true path")
    (out["map"],) = ax.plot(m[:, 0], m[:, 1], "--", color="tab:blue", lw=1.5, zorder=8, label="MAP estimate")
    angles = tuple(getattr(run, "angles", ()) or ())
    if angles:
        out["headings"] = _draw_headings(ax, t, angles[0], "tab:red")
    return out


def plot_run_history(run, ax=None):
    """P(b, r, goal) and ESS / N against the step.

    Parameters
    ----------
    run : RunResult
    ax : matplotlib Axes, optional

    Returns
    -------
    dict
        ``goal_probability``, ``ess``: the two Line2D.
    """
    ax = _axes(ax)
    steps = np.arange(len(run.goal_probability))
    (gp,) = ax.plot(steps, run.goal_probability, "-", color="tab:green", label="P(b, r, goal)")
    (es,) = ax.plot(steps, run.ess, "-", color="tab:orange", label="ESS / N")
    ax.set_xlabel("step")
    ax.set_ylim(0, 1.05)
    ax.legend(loc="best", fontsize=8)
    return {"goal_probability": gp, "ess": es}


def plot_evaluation(evaluations, ax=None, bins: int = 20):
    """Distribution of the final true distance to the goal, one histogram per
    evaluation (policy), labelled with its success rate.

    Parameters
    ----------
    evaluations : Evaluation or list of Evaluation
        For example the belief and the baseline policy on one scenario.
    ax : matplotlib Axes, optional
    bins : int

    Returns
    -------
    dict
        ``histograms``: the bar containers, one per evaluation.
    """
    ax = _axes(ax)
    evs = list(evaluations) if isinstance(evaluations, (list, tuple)) else [evaluations]
    errs = [np.array([r["final_true_error"] for r in e.records]) for e in evs]
    hi = max((e.max() for e in errs if len(e)), default=1.0)
    edges = np.linspace(0, hi * 1.05 + 1e-9, bins + 1)
    out: dict[str, list] = {"histograms": []}
    for e, v in zip(evs, errs, strict=True):
        _, _, patches = ax.hist(v, bins=edges, alpha=0.55, label=f"{e.policy}: success {e.success_rate:.0%}")
        out["histograms"].append(patches)
    ax.set_xlabel("final true distance to the goal")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    return out


def animate_run(run, scenario, path, *, fps: int = 5, field: str | None = "information"):
    """A GIF of a run (true and MAP paths growing step by step) through
    matplotlib's Pillow writer.

    Parameters
    ----------
    run : RunResult
    scenario : Scenario
        The map drawn under the paths.
    path : str or Path
        The GIF to write.
    fps : int
    field : {"information", "penalty", None}
        The map's heat map (see :func:`plot_scenario`).

    Returns
    -------
    path
        The path written.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(6, 4.5))
    plot_scenario(scenario, ax, field=field, extra_points=[run.true_states, run.map_estimates])
    (true_line,) = ax.plot([], [], "-", color="tab:red", lw=2, zorder=8, label="true path")
    (map_line,) = ax.plot([], [], "--", color="tab:blue", lw=1.5, zorder=8, label="MAP estimate")
    ax.legend(loc="upper right", fontsize=7)

    def frame(i):
        true_line.set_data(run.true_states[: i + 1, 0], run.true_states[: i + 1, 1])
        map_line.set_data(run.map_estimates[: i + 1, 0], run.map_estimates[: i + 1, 1])
        ax.set_title(f"step {i}: P(goal) = {run.goal_probability[i]:.2f}")
        return true_line, map_line

    anim = FuncAnimation(fig, frame, frames=len(run.true_states), blit=False)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
