"""Plots of scenarios, plans, closed-loop runs and evaluations (matplotlib).

Every function takes ``ax=`` (a new figure when omitted), draws only on it
(no global state, no ``plt.show``) and returns a dict of what it drew, so a
caller can restyle or remove artists. matplotlib is an optional dependency
(``pip install beliefplan[plot]``).

Conventions: axes in metres; ``title=None`` gives a title saying the outcome
in words (the scenario, "plan solved in 12 iterations", "plan FAILED:
max_iterations", "reached the goal, no collision"), ``title=""`` none; the
heat map has a labelled colour bar; legends go outside the data
(:func:`legend_outside`); a plan is blue and dashed (red and dotted when it
failed), a run's true path black and its MAP path orange, so they can share
an axes; the default frame of :func:`plot_scenario` stays autoscaled, so
later paths extend it.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "animate_run",
    "information_field",
    "legend_outside",
    "penalty_field",
    "plan_failure",
    "plan_summary",
    "plot_evaluation",
    "plot_plan",
    "plot_run",
    "plot_run_frame",
    "plot_run_history",
    "plot_scenario",
    "run_summary",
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


#: Colour-bar labels of the two heat maps (what the shading means, in words).
FIELD_LABELS = {
    "information": "information: -log10 tr W(x)  (lighter = the sensors localise better)",
    "penalty": "obstacle penalty: log10 OPF(x)  (as the planner sees it)",
}


def _widen(lim, by: float = 0.5):
    """The interval ``lim`` widened by ``by`` times its length on each side."""
    d = by * (lim[1] - lim[0])
    return (lim[0] - d, lim[1] + d)


def _draw_field(ax, scenario, field: str | None, xlim, ylim, resolution: int, frame=None):
    """The heat map of :func:`plot_scenario` (None when ``field`` is None);
    its colour scale spans the values inside ``frame`` ((xlim, ylim), default all)."""
    if field == "information":
        gx, gy, v = information_field(scenario, xlim, ylim, resolution)
        mesh = ax.pcolormesh(gx, gy, v, cmap="gray", shading="auto")
    elif field == "penalty":
        gx, gy, v = penalty_field(scenario, xlim, ylim, resolution)
        v = np.log10(np.maximum(v, 1e-6))
        mesh = ax.pcolormesh(gx, gy, v, cmap="magma", shading="auto")
    elif field is not None:
        raise ValueError(f"field must be 'information', 'penalty' or None, got {field!r}")
    else:
        return None
    if frame is not None:
        (x0, x1), (y0, y1) = frame
        inside = v[(gx >= x0) & (gx <= x1) & (gy >= y0) & (gy <= y1)]
        if inside.size:
            mesh.set_clim(float(inside.min()), float(inside.max()))
    return mesh


def _draw_colorbar(ax, mesh, field: str):
    """A horizontal colour bar under the map's axis label, as wide as the map
    (an inset of the axes, so it follows their aspect), labelled with what
    the shading means."""
    from matplotlib.transforms import ScaledTranslation

    below = ax.transAxes + ScaledTranslation(0.0, -0.55, ax.figure.dpi_scale_trans)
    h = 0.035
    cax = ax.inset_axes([0.0, -h, 1.0, h], transform=below)
    cb = ax.figure.colorbar(mesh, cax=cax, orientation="horizontal")
    cb.set_label(FIELD_LABELS[field], fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return cb


def _draw_obstacles(ax, scenario, ellipses: bool) -> tuple[list, list]:
    """The obstacles' true geometry and (``ellipses``) their covering ellipses: (polygons, ellipses)."""
    from matplotlib.patches import Ellipse, Polygon

    from .geometry import covering_ellipses

    polygons: list = []
    covers: list = []
    for i, shape in enumerate(scenario.obstacles):
        polygons.append(
            ax.add_patch(
                Polygon(
                    shape.vertices,
                    closed=True,
                    facecolor="#8b5a2b",
                    edgecolor="black",
                    lw=0.8,
                    alpha=0.9,
                    zorder=3,
                    label="obstacles" if i == 0 else "_nolegend_",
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
                            label="covering ellipses (planner)" if not covers else "_nolegend_",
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
        means[:, 0],
        means[:, 1],
        marker="P",
        c="white",
        edgecolors="black",
        linewidths=0.8,
        s=70,
        zorder=10,
        label="initial belief modes",
    )
    out["goal"] = ax.add_patch(
        Circle(
            scenario.goal[:2],
            scenario.goal_radius,
            fill=False,
            edgecolor="tab:green",
            lw=1.5,
            zorder=6,
            label=f"goal region (r = {scenario.goal_radius:g} m)",
        )
    )
    return out


def _set_title(ax, title: str | None, automatic: str, fontsize: float = 10):
    """``title`` None: the automatic title; "": leave the axes' title alone; else ``title``. Returns the Text."""
    if title == "":
        return None
    return ax.set_title(automatic if title is None else title, fontsize=fontsize)


def legend_outside(ax, *, fontsize: float = 7):
    """The axes' legend placed to the right of the axes, off the data (None
    when nothing is labelled). The plot functions call it; call it again
    after adding labelled artists of your own."""
    handles, _ = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(
        loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=fontsize, framealpha=0.95
    )


def _scenario_name(ax, scenario) -> str | None:
    """The name of ``scenario`` (a Scenario or a name), else the one :func:`plot_scenario` drew on ``ax``."""
    if scenario is not None:
        return scenario if isinstance(scenario, str) else scenario.name
    return getattr(ax, "_beliefplan_scenario", None)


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
    colorbar: bool = True,
    title: str | None = None,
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
        A fixed frame. By default the frame is one around everything drawn
        and ``extra_points``, and stays autoscaled: paths drawn later (by
        :func:`plot_run`, :func:`plot_plan`) extend it instead of being clipped.
    ellipses : bool
        Draw the covering ellipses of the obstacles too.
    resolution : int
        Grid points per side of the heat map.
    extra_points : sequence of arrays
        Points (paths) the default frame must contain.
    colorbar : bool
        A colour bar under the map saying what the heat map's shading means.
    title : str, optional
        None: the scenario's name; "": no title.

    Returns
    -------
    dict
        ``field``, ``colorbar``, ``obstacles``, ``ellipses``, ``landmarks``,
        ``start``, ``goal``, ``title``: the artists drawn (None when not drawn).

    Notes
    -----
    The map shows a heat map of the information (``field="information"``,
    lighter = more, see :func:`information_field`)
    or of the obstacle penalty (``"penalty"``, log scale), obstacles as their
    true geometry and (``ellipses``) their covering ellipses, landmarks, the
    initial belief's component means, the goal region. Axes in metres."""
    ax = _axes(ax)
    fixed = xlim is not None and ylim is not None
    bx, by = _bounds(scenario, extra_points)
    xlim = bx if xlim is None else xlim
    ylim = by if ylim is None else ylim
    out: dict = {"field": None, "colorbar": None, "obstacles": [], "ellipses": [], "landmarks": None}
    if fixed:
        out["field"] = _draw_field(ax, scenario, field, xlim, ylim, resolution)
    else:
        # The heat map reaches past the frame, for paths drawn later outside it;
        # the data limits are the frame's (plus what is drawn after), autoscaled.
        fx, fy = _widen(xlim), _widen(ylim)
        out["field"] = _draw_field(ax, scenario, field, fx, fy, 2 * resolution, frame=(xlim, ylim))
        ax.ignore_existing_data_limits = True
        ax.update_datalim([(xlim[0], ylim[0]), (xlim[1], ylim[1])])
    if colorbar and out["field"] is not None and field is not None:
        out["colorbar"] = _draw_colorbar(ax, out["field"], field)
    out["obstacles"], out["ellipses"] = _draw_obstacles(ax, scenario, ellipses)
    out.update(_draw_markers(ax, scenario))
    if fixed:
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
    else:
        ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax._beliefplan_scenario = scenario.name
    out["title"] = _set_title(ax, title, scenario.name)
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


def _iterations(n: int) -> str:
    return f"{n} iteration" + ("" if n == 1 else "s")


def plan_failure(result) -> str | None:
    """Why a plan is no success, in words (None when it is one): its solver
    status (``max_iterations``, ``time_limit``, ...) or, for a solved plan,
    that its MAP path crosses an obstacle."""
    if result.success:
        return None
    if result.status == "solved" and result.collision_free is False:
        return "its MAP path crosses an obstacle"
    return str(result.status)


def plan_summary(result) -> str:
    """A plan's outcome in words: "plan solved in 12 iterations (0.31 ms),
    collision-free", or "plan FAILED: max_iterations after 100 iterations"."""
    why = plan_failure(result)
    ms = f"{result.solve_time * 1e3:.3g} ms"
    if why is None:
        free = "" if result.collision_free is None else ", collision-free"
        return f"plan solved in {_iterations(result.iterations)} ({ms}){free}"
    return f"plan FAILED: {why} after {_iterations(result.iterations)} ({ms})"


def plot_plan(
    result,
    ax=None,
    *,
    belief=None,
    label: str = "plan (MAP)",
    color="tab:blue",
    convex: bool = True,
    max_particles: int = 400,
    heading: int | None = None,
    scenario=None,
    title: str | None = None,
    legend: bool = True,
):
    """A plan's MAP trajectory, phase 1's (convex) trajectory when there was
    one, and a sample of the initial particles.

    A failed plan (``result.success`` False) is drawn dotted in red with
    crosses, labelled ``"<label> — FAILED: <status>"``.

    Parameters
    ----------
    result : PlanResult
    ax : matplotlib Axes, optional
    belief : ParticleBelief, optional
        Its particles are drawn (at most ``max_particles``).
    label, color : str
        Of the plan's line (dashed; ``color`` tab:blue, distinct from
        :func:`plot_run`'s black and orange).
    convex : bool
        Draw phase 1's trajectory when the result has one.
    heading : int, optional
        The state index of a heading (a unicycle's 2, ``Scenario.angles``):
        arrows show it along the plan.
    scenario : Scenario or str, optional
        Its name starts the title (by default the one :func:`plot_scenario`
        drew on ``ax``).
    title : str, optional
        None: "<scenario>: plan solved in 12 iterations (...)" or
        "<scenario>: plan FAILED: max_iterations ..."; "": no title.
    legend : bool
        Place the axes' legend outside the data (:func:`legend_outside`).

    Returns
    -------
    dict
        ``plan``, ``convex`` (Line2D or None), ``particles`` (PathCollection
        or None), ``headings`` (Quiver or None), ``failed`` (bool),
        ``title``, ``legend``.
    """
    ax = _axes(ax)
    out: dict = {"plan": None, "convex": None, "particles": None, "headings": None}
    s = np.asarray(result.states)
    why = plan_failure(result)
    out["failed"] = why is not None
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
            "-.",
            color="tab:purple",
            lw=1.3,
            marker=".",
            ms=4,
            zorder=7,
            label="convex plan (phase 1, beta = 0)",
        )
    if why is None:
        style = {"ls": "--", "color": color, "marker": "o", "ms": 3, "label": label}
    else:
        style = {"ls": ":", "color": "tab:red", "marker": "x", "ms": 5, "label": f"{label} — FAILED: {why}"}
    (out["plan"],) = ax.plot(s[:, 0], s[:, 1], lw=2, zorder=8, **style)
    if heading is not None:
        out["headings"] = _draw_headings(ax, s, heading, style["color"])
    name = _scenario_name(ax, scenario)
    out["title"] = _set_title(ax, title, (f"{name}\n" if name else "") + plan_summary(result))
    out["legend"] = legend_outside(ax) if legend else None
    return out


def run_summary(run) -> str:
    """A run's outcome in words: "reached the goal, no collision (37 steps,
    37 plans)", "step limit: ...", "FAILED: a plan failed ..."."""
    if run.status == "goal_reached":
        if run.final_true_error < run.goal_radius:
            s = "reached the goal"
        else:
            s = f"stopped believing it is at the goal, but {run.final_true_error:.2f} m from it"
    elif run.status == "step_limit":
        s = f"step limit: stopped short of the goal, {run.final_true_error:.2f} m from it"
    elif run.status == "plan_failed":
        s = "FAILED: a plan failed"
    elif run.status == "filter_failed":
        s = "FAILED: the particle filter failed"
    else:
        s = str(run.status)
    if run.obstacles:
        n = run.collisions
        s += ", no collision" if n == 0 else f", COLLIDED ({n} segment{'s' if n != 1 else ''})"
    extra = f", {run.unconverged_plans} unconverged" if run.unconverged_plans else ""
    return s + f" ({run.steps} steps, {len(run.plans)} plans{extra})"


def _draw_clouds(ax, snaps: dict, max_particles: int) -> dict:
    """The recorded particle clouds, coloured from early (dark) to late (yellow): {step: PathCollection}."""
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    last = max(snaps) or 1
    out = {}
    for step in sorted(snaps):
        p, _ = snaps[step]
        k = max(1, len(p) // max_particles)
        out[step] = ax.scatter(
            p[::k, 0], p[::k, 1], s=4, color=cmap(step / last), alpha=0.6, zorder=5, label=f"particles, step {step}"
        )
    return out


def _draw_replans(ax, run) -> list:
    """Every plan's MAP trajectory, thin grey (unconverged ones dotted red), one legend entry each kind."""
    lines = []
    statuses = list(getattr(run, "plan_statuses", []) or [])
    labelled: set = set()
    for i, p in enumerate(run.plans):
        ok = i >= len(statuses) or statuses[i] == "solved"
        kind = "ok" if ok else "unconverged"
        if kind in labelled:
            label = "_nolegend_"
        elif ok:
            label = f"replans ({len(run.plans)} MAP plans)"
        else:
            label = f"unconverged replans ({run.unconverged_plans})"
        labelled.add(kind)
        style = (
            {"color": "tab:gray", "ls": "-", "lw": 0.7, "alpha": 0.7}
            if ok
            else {"color": "tab:red", "ls": ":", "lw": 1.0, "alpha": 0.9}
        )
        (line,) = ax.plot(p[:, 0], p[:, 1], zorder=6, label=label, **style)
        lines.append(line)
    return lines


def plot_run(
    run,
    ax=None,
    *,
    plans: bool = False,
    clouds: bool = True,
    max_particles: int = 300,
    title: str | None = None,
    legend: bool = True,
):
    """A closed-loop run: the true path, the MAP path, every plan made and
    the particle clouds the run recorded.

    Parameters
    ----------
    run : RunResult
    ax : matplotlib Axes, optional
    plans : bool
        Draw every plan's MAP trajectory (thin grey, one legend entry
        "replans"; unconverged plans dotted red).
    clouds : bool
        Draw the clouds of ``run.particle_snapshots`` (``run(...,
        record_particles=[...])``), coloured from early to late.
    max_particles : int
        At most this many particles per cloud.
    title : str, optional
        None: "<scenario>, <policy> policy: reached the goal, no collision
        (...)" (see :func:`run_summary`); "": no title.
    legend : bool
        Place the axes' legend outside the data (:func:`legend_outside`).

    Returns
    -------
    dict
        ``true``, ``map`` (Line2D: black and tab:orange, distinct from
        :func:`plot_plan`'s blue), ``stop`` (the true position at the stop),
        ``plans`` (list), ``clouds`` ({step: PathCollection}), ``headings``
        (the true headings' Quiver when the state has an angle,
        ``run.angles``, else None), ``title``, ``legend``.
    """
    ax = _axes(ax)
    out: dict = {"true": None, "map": None, "plans": [], "clouds": {}, "headings": None}
    snaps = getattr(run, "particle_snapshots", {}) or {}
    if clouds and snaps:
        out["clouds"] = _draw_clouds(ax, snaps, max_particles)
    if plans:
        out["plans"] = _draw_replans(ax, run)
    t, m = run.true_states, run.map_estimates
    (out["true"],) = ax.plot(t[:, 0], t[:, 1], "-", color="black", lw=2, zorder=8, label="true path")
    (out["map"],) = ax.plot(m[:, 0], m[:, 1], "--", color="tab:orange", lw=1.5, zorder=8, label="MAP estimate")
    out["stop"] = ax.scatter(
        t[-1:, 0], t[-1:, 1], marker="s", s=30, c="black", zorder=9, label="true position at the stop"
    )
    angles = tuple(getattr(run, "angles", ()) or ())
    if angles:
        out["headings"] = _draw_headings(ax, t, angles[0], "black")
    out["title"] = _set_title(ax, title, f"{run.scenario}, {run.policy} policy\n{run_summary(run)}")
    out["legend"] = legend_outside(ax) if legend else None
    return out


def plot_run_history(run, ax=None, *, title: str | None = None):
    """P(b, r, goal) and ESS / N against the step.

    Parameters
    ----------
    run : RunResult
    ax : matplotlib Axes, optional
    title : str, optional
        None: "<scenario>: goal probability and ESS"; "": no title.

    Returns
    -------
    dict
        ``goal_probability``, ``ess``: the two Line2D; ``title``.
    """
    ax = _axes(ax)
    steps = np.arange(len(run.goal_probability))
    (gp,) = ax.plot(steps, run.goal_probability, "-", color="tab:green", label="P(b, r, goal)")
    (es,) = ax.plot(steps, run.ess, "-", color="tab:orange", label="ESS / N")
    ax.set_xlabel("step")
    ax.set_ylabel("probability, fraction of N")
    ax.set_ylim(0, 1.05)
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    t = _set_title(ax, title, f"{run.scenario}: goal probability and effective sample size")
    return {"goal_probability": gp, "ess": es, "title": t}


def _goal_radius(evs, goal_radius):
    """The goal radius of the histogram's line: given, else the records' or the
    evaluation's options', else the scenario's (reloaded by its name)."""
    if goal_radius is not None:
        return float(goal_radius)
    for e in evs:
        for r in e.records:
            if r.get("goal_radius") is not None:
                return float(r["goal_radius"])
        options = getattr(e, "options", None) or {}
        if options.get("goal_radius") is not None:
            return float(options["goal_radius"])
        if getattr(e, "goal_radius", None) is not None:
            return float(e.goal_radius)
    from .scenario import load_scenario

    try:
        return float(load_scenario(evs[0].scenario).goal_radius)
    except Exception:  # a scenario that cannot be reloaded by its name: no line
        return None


def plot_evaluation(
    evaluations, ax=None, bins: int = 20, *, goal_radius: float | None = None, title: str | None = None
):
    """Distribution of the final true distance to the goal, one histogram per
    evaluation (policy), labelled with its success rate, and a line at the
    goal radius (a success ends inside it).

    Parameters
    ----------
    evaluations : Evaluation or list of Evaluation
        For example the belief and the baseline policy on one scenario.
    ax : matplotlib Axes, optional
    bins : int
    goal_radius : float, optional
        The radius of the line; by default the records' ``goal_radius``,
        else the scenario's (reloaded by name; no line when that fails).
    title : str, optional
        None: "<scenario>: final true distance to the goal, N runs"; "": none.

    Returns
    -------
    dict
        ``histograms``: the bar containers, one per evaluation;
        ``goal_radius``: the line (None when no radius is known); ``title``, ``legend``.
    """
    from matplotlib.ticker import MaxNLocator

    ax = _axes(ax)
    evs = list(evaluations) if isinstance(evaluations, (list, tuple)) else [evaluations]
    errs = [np.array([r["final_true_error"] for r in e.records]) for e in evs]
    radius = _goal_radius(evs, goal_radius)
    hi = max([e.max() for e in errs if len(e)] + ([radius] if radius is not None else []), default=1.0)
    edges = np.linspace(0, hi * 1.05 + 1e-9, bins + 1)
    out: dict = {"histograms": [], "goal_radius": None}
    for e, v in zip(evs, errs, strict=True):
        _, _, patches = ax.hist(
            v, bins=edges, alpha=0.55, label=f"{e.policy}: success {e.success_rate:.0%} of {len(v)} runs"
        )
        out["histograms"].append(patches)
    if radius is not None:
        out["goal_radius"] = ax.axvline(
            radius, color="tab:green", ls="--", lw=1.8, label=f"goal radius r = {radius:g} m (success: distance < r)"
        )
    ax.set_xlabel("final true distance to the goal (m)")
    ax.set_ylabel("runs")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(left=0)
    runs = ", ".join(sorted({str(len(v)) for v in errs}))
    name = evs[0].scenario if evs else ""
    out["title"] = _set_title(ax, title, f"{name}\nfinal true distance to the goal, {runs} runs per policy")
    out["legend"] = ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return out


def _plan_at(run, step: int) -> int | None:
    """The index of the plan in force at ``step``: the last made at or before it."""
    made = np.nonzero(np.asarray(run.plan_steps) <= step)[0]
    return int(made[-1]) if len(made) and len(run.plans) else None


def _snapshot_at(run, step: int) -> int | None:
    """The latest recorded particle step at or before ``step``."""
    steps = [k for k in (getattr(run, "particle_snapshots", {}) or {}) if k <= step]
    return max(steps) if steps else None


def _frame_artists(ax, run) -> dict:
    """The empty artists of one animation frame (filled by :func:`plot_run_frame`)."""
    empty = np.empty((0, 2))
    out: dict = {
        "particles": ax.scatter(
            empty[:, 0], empty[:, 1], s=5, c="tab:cyan", alpha=0.6, zorder=5, label="particles (the belief now)"
        )
    }
    (out["plan"],) = ax.plot(
        [], [], "--", color="tab:blue", lw=1.8, marker="o", ms=2.5, zorder=7, label="current plan (MAP)"
    )
    (out["true"],) = ax.plot([], [], "-", color="black", lw=2, zorder=8, label="true path so far")
    (out["map"],) = ax.plot([], [], "--", color="tab:orange", lw=1.5, zorder=8, label="MAP estimate so far")
    (out["position"],) = ax.plot([], [], "o", color="black", mfc="white", mew=2, ms=8, zorder=11, label="true position")
    out["note"] = None
    if not getattr(run, "particle_snapshots", None):
        out["note"] = ax.text(
            0.01,
            0.01,
            "particles not recorded: run(..., record_particles=range(max_steps + 1))",
            transform=ax.transAxes,
            fontsize=7,
            color="tab:red",
            zorder=12,
            bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none", "pad": 2},
        )
    return out


def plot_run_frame(
    run,
    step: int,
    ax=None,
    *,
    artists: dict | None = None,
    max_particles: int = 300,
    title: str | None = None,
    legend: bool = True,
):
    """One frame of :func:`animate_run`: at ``step``, the particles (the
    latest cloud recorded at or before it, at most ``max_particles``), the
    plan in force (the MAP plan made at or before it; dotted red when
    unconverged), the true position and the true and MAP paths so far.

    Parameters
    ----------
    run : RunResult
        Its ``particle_snapshots`` give the particles: record every step with
        ``run(..., record_particles=range(max_steps + 1))``.
    step : int
    ax : matplotlib Axes, optional
    artists : dict, optional
        A previous frame's return value: its artists are updated instead of new ones drawn.
    max_particles : int
    title : str, optional
        None: "<scenario>: step i of T, P(b, r, goal) = ..."; "": none.
    legend : bool
        Place the legend outside the data (new artists only).

    Returns
    -------
    dict
        ``particles`` (PathCollection), ``plan``, ``true``, ``map``,
        ``position`` (Line2D), ``note`` (the Text saying no particles were
        recorded, else None), ``title``, ``legend``.
    """
    ax = _axes(ax)
    new = artists is None
    art = _frame_artists(ax, run) if artists is None else artists
    i = int(np.clip(step, 0, len(run.true_states) - 1))
    k = _snapshot_at(run, i)
    p = run.particle_snapshots[k][0] if k is not None else np.empty((0, 2))
    art["particles"].set_offsets(p[:: max(1, len(p) // max_particles), :2])
    j = _plan_at(run, i)
    plan = run.plans[j] if j is not None else np.empty((0, 2))
    statuses = list(getattr(run, "plan_statuses", []) or [])
    ok = j is None or j >= len(statuses) or statuses[j] == "solved"
    art["plan"].set_data(plan[:, 0], plan[:, 1])
    art["plan"].set_color("tab:blue" if ok else "tab:red")
    art["plan"].set_linestyle("--" if ok else ":")
    t, m = run.true_states[: i + 1], run.map_estimates[: i + 1]
    art["true"].set_data(t[:, 0], t[:, 1])
    art["map"].set_data(m[:, 0], m[:, 1])
    art["position"].set_data(t[-1:, 0], t[-1:, 1])
    last = len(run.true_states) - 1
    words = f"{run.scenario}, {run.policy} policy: step {i} of {last}, P(b, r, goal) = {run.goal_probability[i]:.2f}"
    if j is not None:
        words += f"\nplan made at step {int(run.plan_steps[j])}" + ("" if ok else f" ({statuses[j]}, unconverged)")
    if k is not None and k != i:
        words += f", particles of step {k}"
    art["title"] = _set_title(ax, title, words, fontsize=9)
    if new:
        art["legend"] = legend_outside(ax) if legend else None
    return art


def animate_run(run, scenario, path, *, fps: int = 5, field: str | None = "information", max_particles: int = 300):
    """A GIF of a run through matplotlib's Pillow writer: at each step the
    particles, the plan in force, the true position and the paths so far
    (see :func:`plot_run_frame`).

    Parameters
    ----------
    run : RunResult
        Record its particles at every step for a cloud in every frame:
        ``run(..., record_particles=range(max_steps + 1))``; without
        snapshots the frames say that no particles were recorded.
    scenario : Scenario
        The map drawn under the paths.
    path : str or Path
        The GIF to write; it must end in ``.gif`` (ValueError otherwise).
    fps : int
    field : {"information", "penalty", None}
        The map's heat map (see :func:`plot_scenario`).
    max_particles : int
        At most this many particles per frame.

    Returns
    -------
    path
        The path written.
    """
    from pathlib import Path

    suffix = Path(path).suffix
    if suffix.lower() != ".gif":
        raise ValueError(f"animate_run writes a GIF: the path must end in .gif, got {suffix or 'no suffix'!r} ({path})")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(8, 5.5))
    try:
        plot_scenario(
            scenario, ax, field=field, extra_points=[run.true_states, run.map_estimates, *run.plans], title=""
        )
        art = plot_run_frame(run, 0, ax, max_particles=max_particles)
        fig.tight_layout()

        def frame(i):
            plot_run_frame(run, i, ax, artists=art, max_particles=max_particles)
            return [a for a in art.values() if a is not None]

        anim = FuncAnimation(fig, frame, frames=len(run.true_states), blit=False)
        anim.save(str(path), writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return path
