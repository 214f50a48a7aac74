"""Random maps: a 10 x 10 world with 5-8 rectangles and one convex polygon,
range beacons, the start belief on the left, the goal on the right behind the
obstacles, and a guaranteed free route (checked with the global routes at the
scenario's margin). Deterministic per seed. ``robot="unicycle"`` puts a
unicycle on the same map: state (x, y, heading), controls v in [-1, 1] m/s and
omega in [-1.5, 1.5] rad/s with dt = 0.5 (0.5 m a step, the point robot's
reach), the beacons measured by range and bearing, the goal on the position,
each belief mode given a heading drawn from the seed.

>>> from beliefplan.scenarios import random_map
>>> sc = random_map(3)
>>> sc.name
'random-map-3'
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from .geometry import ConvexPolygon, global_routes, path_collisions, point_inside, rectangle
from .scenario import Scenario, load_scenario

__all__ = ["random_map", "random_map_toml"]

WORLD = 10.0
ROBOTS = ("point", "unicycle")
_ATTEMPTS = 200


def _fmt(v) -> str:
    return "[" + ", ".join(_fmt(x) if isinstance(x, (list, tuple, np.ndarray)) else f"{float(x):.4f}" for x in v) + "]"


def _layout(rng: np.random.Generator, n_rect: int, margin: float):
    """One candidate: (start, goal, rectangles as (lo, hi), polygon vertices, beacons)."""
    start = np.array([rng.uniform(0.8, 1.5), rng.uniform(2.0, 8.0)])
    goal = np.array([rng.uniform(8.5, 9.2), rng.uniform(2.0, 8.0)])
    rects = []
    # The first blocks the straight line: the goal is behind it.
    mid = start + rng.uniform(0.4, 0.6) * (goal - start)
    w, h = rng.uniform(0.3, 1.0), rng.uniform(1.0, 3.0)
    half = np.array([w / 2, h / 2])
    rects.append((mid - half, mid + half))
    for _ in range(n_rect - 1):
        c = np.array([rng.uniform(2.5, 7.5), rng.uniform(0.5, 9.5)])
        w, h = rng.uniform(0.3, 2.0), rng.uniform(0.3, 2.5)
        half = np.array([w / 2, h / 2])
        rects.append((np.clip(c - half, 0.0, WORLD), np.clip(c + half, 0.0, WORLD)))
    center = np.array([rng.uniform(3.0, 7.0), rng.uniform(1.0, 9.0)])
    angles = np.sort(rng.uniform(0.0, 2 * np.pi, size=rng.integers(3, 7)))
    radius = rng.uniform(0.5, 1.2)
    poly = center + radius * np.column_stack([np.cos(angles), np.sin(angles)])
    beacons = np.column_stack([rng.uniform(1.5, 9.0, size=3), rng.uniform(0.5, 9.5, size=3)])
    return start, goal, rects, poly, beacons


def _valid(start, goal, rects, poly, beacons, margin: float, spread: float) -> bool:
    try:
        shapes = [rectangle(lo, hi) for lo, hi in rects] + [ConvexPolygon(poly)]
    except ValueError:
        return False
    if any(s.vertices.min() < 0 or s.vertices.max() > WORLD for s in shapes):
        return False
    grown = [s.inflate(margin + spread) for s in shapes]
    dy = np.array([0.0, 0.3])
    ends = [start + dy, start - dy, start, goal]
    if any(point_inside(p, grown) is not None for p in ends):
        return False
    if any(point_inside(b, shapes) is not None for b in beacons):
        return False
    if not path_collisions([start, goal], shapes):
        return False  # the goal must be behind the obstacles
    try:
        global_routes(start, goal, shapes, margin=margin, k=1)
    except ValueError:
        return False
    return True


def random_map_toml(
    seed: int,
    n_rectangles: int | None = None,
    *,
    margin: float = 0.2,
    horizon: int = 40,
    u_max: float = 0.5,
    covariance_scale: float = 16.0,
    robot: str = "point",
) -> str:
    """A random scenario as TOML text (see the module docs); ``n_rectangles``
    (5-8) is drawn from the seed when omitted. ``covariance_scale`` is the
    berth (``obstacles.covariance_scale``: the obstacles' coverings grown by
    sqrt(s) standard deviations of the filter's predicted spread, 4 by
    default; 0 is the paper's penalty at the MAP, whose closed loop collided
    in 39 of 200 runs on 20 of these maps, 2026-12-16; with 3, s = 9, 1 of
    200 runs touched an obstacle, its estimate 2.5 filter standard deviations
    off toward a corner the plan passed at 0.1-0.2; with 4, none, 2026-12-24).
    A candidate that fails a check
    (an end within the margin of an obstacle, a beacon inside one, a goal not
    behind an obstacle, no free route) is redrawn from a seed derived from
    ``seed`` and the attempt number, so the result depends only on the arguments.
    ``robot``: ``"point"`` (the default; x' = x + u, |u| <= ``u_max``) or
    ``"unicycle"`` (the module docs), on the same map."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if n_rectangles is not None and not 1 <= n_rectangles <= 12:
        raise ValueError(f"n_rectangles must be in 1..12, got {n_rectangles!r}")
    if not (margin > 0 and horizon >= 1 and u_max > 0):
        raise ValueError("need margin > 0, horizon >= 1 and u_max > 0")
    if not (covariance_scale >= 0 and np.isfinite(covariance_scale)):
        raise ValueError(f"covariance_scale must be finite and >= 0, got {covariance_scale!r}")
    if robot not in ROBOTS:
        raise ValueError(f"robot must be one of {ROBOTS}, got {robot!r}")
    for attempt in range(_ATTEMPTS):
        rng = np.random.default_rng([int(seed), attempt])
        n = int(rng.integers(5, 9)) if n_rectangles is None else int(n_rectangles)
        start, goal, rects, poly, beacons = _layout(rng, n, margin)
        if _valid(start, goal, rects, poly, beacons, margin=margin, spread=0.1):
            return _toml(
                seed,
                start,
                goal,
                rects,
                poly,
                beacons,
                margin=margin,
                horizon=horizon,
                u_max=u_max,
                scale=covariance_scale,
                robot=robot,
            )
    raise ValueError(f"no valid map for seed {seed} in {_ATTEMPTS} attempts")


def _toml(seed, start, goal, rects, poly, beacons, *, margin, horizon, u_max, scale, robot="point") -> str:
    unicycle = robot == "unicycle"
    lines = [
        f"# A random map (beliefplan.scenarios.random_map, seed {seed}{', a unicycle' if unicycle else ''}).",
        f'name = "random-{"unicycle-" if unicycle else ""}map-{seed}"',
        'description = "A random 10 x 10 map: rectangles, a convex polygon, range beacons, the goal behind the obstacles."',
        "[dynamics]",
    ]
    if unicycle:
        lines += [
            'kind = "unicycle"',
            "dt = 0.5",
            "process_noise = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 2e-4]]",
            "[sensor]",
            'kind = "range-bearing"',
            f"landmarks = {_fmt(beacons)}",
            "sigma0 = 0.05",
            "sigma1 = 0.15",
            "range_weight = 0.05",
            "bearing_weight = 0.01",
            "heading = 2",
        ]
    else:
        lines += [
            'kind = "linear"',
            "A = [[1.0, 0.0], [0.0, 1.0]]",
            "B = [[1.0, 0.0], [0.0, 1.0]]",
            "G = [[1.0, 0.0], [0.0, 1.0]]",
            "process_noise = 1e-4",
            "[sensor]",
            'kind = "range"',
            f"landmarks = {_fmt(beacons)}",
            "sigma0 = 0.05",
            "sigma1 = 0.15",
            "weight = 0.05",
        ]
    lines += ["[goal]", f"state = {_fmt(goal)}"] + (["indices = [0, 1]"] if unicycle else [])
    lines += ["radius = 0.5", "threshold = 0.9", "[planner]", f"horizon = {int(horizon)}"]
    if unicycle:
        v_max = 2.0 * float(u_max)  # dt = 0.5: the point robot's u_max a step
        lines += [
            "control_weight = [[0.5, 0.0], [0.0, 0.05]]",
            f"control_lower = [{-v_max}, -1.5]",
            f"control_upper = [{v_max}, 1.5]",
        ]
    else:
        lines += ["control_weight = 0.5", f"u_max = {float(u_max)}"]
    lines += [
        "[obstacles]",
        f"margin = {float(margin)}",
        f"covariance_scale = {float(scale)}",
        "boundary_value = 100.0",
        "margin_value = 1e-6",
        "max_aspect = 1.0",
    ]
    for lo, hi in rects:
        lines += ["[[obstacles.rectangles]]", f"min = {_fmt(lo)}", f"max = {_fmt(hi)}"]
    lines += ["[[obstacles.polygons]]", f"vertices = {_fmt(poly)}"]
    lines += ["[initial_belief]", 'kind = "gaussian-mixture"', "particles = 1000"]
    # The unicycle's heading, from its own stream (the map is the point robot's).
    heading = float(np.random.default_rng([int(seed), 99]).uniform(-np.pi, np.pi))
    for dy in (0.3, -0.3):
        mean = start + np.array([0.0, dy])
        lines += ["[[initial_belief.components]]", "weight = 0.5"]
        if unicycle:
            lines += [
                f"mean = {_fmt([*mean, heading])}",
                "covariance = [[0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]]",
            ]
        else:
            lines += [f"mean = {_fmt(mean)}", "covariance = 0.02"]
    return "\n".join(lines) + "\n"


def map_file(text: str, path=None) -> Path:
    """``text`` (a generated map's TOML) written to ``path``, by default a file
    named by the map's name and the text's hash in the temporary directory
    (rewritten only when its text differs)."""
    if path is None:
        root = Path(tempfile.gettempdir()) / "beliefplan-maps"
        root.mkdir(parents=True, exist_ok=True)
        if 'name = "' not in text:
            raise ValueError("map_file: the text has no name line (give a path, or a generated map's TOML)")
        name = text.split('name = "', 1)[1].split('"', 1)[0]
        path = root / f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:10]}.toml"
    path = Path(path)
    try:
        current = path.read_text()
    except FileNotFoundError:
        current = None
    if current != text:
        # Whole or not at all (another process or thread may be reading or
        # writing it): a temporary file of this call's own, then one rename.
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return path


def random_map(
    seed: int,
    n_rectangles: int | None = None,
    *,
    margin: float = 0.2,
    horizon: int = 40,
    u_max: float = 0.5,
    covariance_scale: float = 16.0,
    robot: str = "point",
    path=None,
) -> Scenario:
    """:func:`random_map_toml` written to ``path`` (default: a file named by the
    seed and the text's hash in the temporary directory) and loaded."""
    text = random_map_toml(
        seed,
        n_rectangles,
        margin=margin,
        horizon=horizon,
        u_max=u_max,
        covariance_scale=covariance_scale,
        robot=robot,
    )
    path = map_file(text, path)
    return load_scenario(path)
