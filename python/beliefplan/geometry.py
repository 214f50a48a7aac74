"""Obstacle geometry in the plane: rectangles and convex polygons, their
conservative covering by ellipses (for the obstacle penalty), exact point
and segment collision tests on the true shapes (for the simulator and the
evaluation; in the Rust core, batched), and the global routes: the k best
collision-free routes in distinct homotopy classes (a start for the planner)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core

__all__ = [
    "ConvexPolygon",
    "GlobalRoutes",
    "Route",
    "covering_count",
    "covering_ellipses",
    "global_routes",
    "path_collisions",
    "paths_collisions",
    "point_inside",
    "rectangle",
]


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _crossing_edges(v: np.ndarray) -> tuple[int, int] | None:
    """Two non-adjacent edges (i, j) of the closed polygon ``v`` that cross
    properly (each edge's ends strictly on both sides of the other), or None."""
    n = len(v)
    for i in range(n):
        a, b = v[i], v[(i + 1) % n]
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through vertex 0
            c, d = v[j], v[(j + 1) % n]
            if _cross(a, b, c) * _cross(a, b, d) < 0 and _cross(c, d, a) * _cross(c, d, b) < 0:
                return i, j
    return None


@dataclass(frozen=True)
class ConvexPolygon:
    """A convex polygon, vertices counter-clockwise (reordered if given clockwise)."""

    vertices: np.ndarray
    _rust: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ValueError(f"a polygon needs at least 3 vertices of shape (n, 2), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("polygon vertices must be finite")
        crossing = _crossing_edges(v)
        if crossing is not None:
            raise ValueError(
                f"polygon is not convex: its edges {crossing[0]} and {crossing[1]} cross (a bow-tie?): list the "
                "vertices in order around the boundary"
            )
        area2 = sum(_cross(v[0], v[i], v[i + 1]) for i in range(1, len(v) - 1))
        if abs(area2) < 1e-12:
            raise ValueError("polygon has zero area")
        if area2 < 0:
            v = v[::-1].copy()
        n = len(v)
        for i in range(n):
            if _cross(v[i], v[(i + 1) % n], v[(i + 2) % n]) < -1e-12:
                raise ValueError("polygon is not convex")
        object.__setattr__(self, "vertices", v)
        # The core's copy (exact predicates, batched checks); rejects a boundary wound twice.
        object.__setattr__(self, "_rust", _core.ConvexPolygon(v))

    def __reduce__(self):
        return (ConvexPolygon, (self.vertices,))

    def contains(self, points) -> np.ndarray:
        """True for points inside or on the boundary."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        v = self.vertices
        inside = np.ones(len(p), dtype=bool)
        for i in range(len(v)):
            a, b = v[i], v[(i + 1) % len(v)]
            inside &= (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0]) >= -1e-12
        return inside

    def segment_intersects(self, a, b) -> bool:
        """True when the segment a-b touches the polygon (inside or on its boundary; exact)."""
        return self._rust.segment_intersects(np.asarray(a, float), np.asarray(b, float))

    def inflate(self, margin: float, max_arc_angle: float = np.pi / 4) -> ConvexPolygon:
        """A convex polygon containing every point within ``margin`` of this one
        (edges offset by the margin, corner arcs by tangent edges of at most
        ``max_arc_angle`` each)."""
        return ConvexPolygon(np.array(self._rust.inflate(float(margin), float(max_arc_angle)).vertices))


def rectangle(lo, hi) -> ConvexPolygon:
    """The axis-aligned rectangle lo <= x <= hi (lo < hi in both axes)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (2,) or hi.shape != (2,):
        raise ValueError("rectangle corners must have 2 entries each")
    if not np.all(hi > lo):
        raise ValueError(f"rectangle needs min < max in both axes, got min {lo.tolist()} max {hi.tolist()}")
    return ConvexPolygon(np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]))


def _min_area_frame(v: np.ndarray):
    """The edge-aligned bounding rectangle of least area: (axes 2x2, lo, hi) in that frame."""
    best = None
    for i in range(len(v)):
        e = v[(i + 1) % len(v)] - v[i]
        u = e / np.linalg.norm(e)
        axes = np.column_stack([u, [-u[1], u[0]]])
        q = v @ axes
        lo, hi = q.min(axis=0), q.max(axis=0)
        area = np.prod(hi - lo)
        if best is None or area < best[0] - 1e-12:
            best = (area, axes, lo, hi)
    if best is None:
        raise ValueError("a polygon needs at least one edge")
    return best[1], best[2], best[3]


def covering_count(shape: ConvexPolygon, max_aspect: float = 2.0) -> int:
    """How many ellipses :func:`covering_ellipses` uses for ``shape``."""
    if not (max_aspect >= 1.0 and np.isfinite(max_aspect)):
        raise ValueError(f"max_aspect must be a finite number >= 1, got {max_aspect!r}")
    _, lo, hi = _min_area_frame(shape.vertices)
    size = hi - lo
    long_axis = int(np.argmax(size))
    short = size[1 - long_axis]
    ratio = size[long_axis] / (max_aspect * short) if short > 0 else np.inf
    if not ratio < 1e15:
        return 10**15  # "more than anything could hold": the caller's limit names the shape
    return max(1, int(np.ceil(ratio)))


def covering_ellipses(shape: ConvexPolygon, max_aspect: float = 2.0):
    """Ellipses whose union contains ``shape``: its least-area edge-aligned
    bounding rectangle, cut along its long side into pieces with side ratio
    at most ``max_aspect``, each covered by the ellipse through its corners
    (semi-axes w / sqrt 2 and h / sqrt 2). Returns a list of
    ``(center, semi_axes, axes)`` with ``axes`` the ellipse's orthonormal frame."""
    pieces = covering_count(shape, max_aspect)
    axes, lo, hi = _min_area_frame(shape.vertices)
    size = hi - lo
    long_axis = int(np.argmax(size))
    out = []
    for k in range(pieces):
        plo, phi = lo.copy(), hi.copy()
        plo[long_axis] = lo[long_axis] + size[long_axis] * k / pieces
        phi[long_axis] = lo[long_axis] + size[long_axis] * (k + 1) / pieces
        center_local = 0.5 * (plo + phi)
        semi = (phi - plo) / np.sqrt(2.0)
        out.append((axes @ center_local, semi, axes))
    return out


def _core_shapes(shapes) -> list:
    out = []
    for i, s in enumerate(shapes):
        if not isinstance(s, ConvexPolygon):
            raise ValueError(f"shapes[{i}] must be a ConvexPolygon, got {type(s).__name__}")
        out.append(s._rust)
    return out


def point_inside(point, shapes) -> int | None:
    """Index of the first shape containing ``point`` (boundary included), or None."""
    return _core.point_inside(np.asarray(point, dtype=float).ravel(), _core_shapes(shapes))


def path_collisions(path, shapes) -> list[tuple[int, int]]:
    """(segment index t, shape index) for every segment path[t]-path[t+1]
    (or single point, for a path of one state) that touches a shape; each
    segment checked exactly (in the core)."""
    p = np.atleast_2d(np.asarray(path, dtype=float))
    return _core.path_collisions(p, _core_shapes(shapes))


def paths_collisions(paths, shapes) -> list[list[tuple[int, int]]]:
    """:func:`path_collisions` of each path (batched, in parallel in the core)."""
    return _core.paths_collisions([np.atleast_2d(np.asarray(p, dtype=float)) for p in paths], _core_shapes(shapes))


@dataclass(frozen=True)
class Route:
    """One global route: ``points`` (start to goal), its ``length``, its class
    ``signature`` (signed crossings of each obstacle's upward ray); with a
    horizon K, ``waypoints`` (K + 1 points evenly by arc length), ``controls``
    (K x n_u, u_t = B^+ (p_{t+1} - p_t) clipped to u_max), ``reachable``
    (False when the route needs more than u_max per step: longer than K u_max
    for B = I), ``max_control_norm`` and ``required_steps``."""

    points: np.ndarray
    length: float
    signature: tuple
    waypoints: np.ndarray | None = None
    controls: np.ndarray | None = None
    reachable: bool | None = None
    max_control_norm: float | None = None
    required_steps: int | None = None


@dataclass(frozen=True)
class GlobalRoutes:
    """The result of :func:`global_routes`: ``routes`` (shortest first, distinct
    classes), ``start_exit`` / ``goal_exit`` (the nearest free point an end
    within the margin was joined to), the graph's size, the search's
    ``expansions`` and ``truncated`` flag, ``time`` (s) and ``memory_bytes``."""

    routes: list
    start_exit: np.ndarray | None
    goal_exit: np.ndarray | None
    graph_nodes: int
    graph_edges: int
    expansions: int
    truncated: bool
    time: float
    memory_bytes: int


def global_routes(start, goal, shapes, margin: float = 0.1, k: int = 3, horizon=None, u_max=None, B=None, **settings):
    """The ``k`` best collision-free routes from ``start`` to ``goal`` around
    ``shapes`` at clearance ``margin``, in distinct homotopy classes (a
    visibility graph over the shapes inflated by the margin, searched with the
    class in the state; the Rust docs of ``geometry::global_routes`` give the rule).

    Parameters
    ----------
    start, goal : array_like, shape (2,) (or longer: the first two entries)
    shapes : list of ConvexPolygon
    margin : float
    k : int
    horizon : int, optional
        Also resample each route into ``horizon + 1`` points and give its controls.
    u_max : float, optional
        The control bound the controls are clipped to.
    B : array_like, shape (2, n_u), optional
        The position rows of x' = x + B u (identity by default).
    **settings
        ``max_arc_angle`` (pi/4), ``clearance_slack`` (1e-3), ``max_length_ratio``
        (3), ``max_expansions`` (200000), ``endpoints`` ("nearest-free" or "error").

    Returns
    -------
    GlobalRoutes

    Raises
    ------
    ValueError
        No route (the message says so), an end inside an obstacle, bad settings.
    """
    b = None if B is None else np.atleast_2d(np.asarray(B, dtype=float))
    d = _core.global_routes(
        np.asarray(start, dtype=float).ravel(),
        np.asarray(goal, dtype=float).ravel(),
        _core_shapes(shapes),
        None if horizon is None else int(horizon),
        None if u_max is None else float(u_max),
        b,
        margin=float(margin),
        routes=int(k),
        **settings,
    )
    routes = []
    for r in d["routes"]:
        extra = {}
        if "controls" in r:
            extra = {
                "waypoints": np.array(r["waypoints"]),
                "controls": np.array(r["controls"]),
                "reachable": r["reachable"],
                "max_control_norm": r["max_control_norm"],
                "required_steps": r["required_steps"],
            }
        routes.append(Route(np.array(r["points"]), r["length"], tuple(r["signature"]), **extra))
    exits = {key: None if d[key] is None else np.array(d[key]) for key in ("start_exit", "goal_exit")}
    return GlobalRoutes(
        routes,
        exits["start_exit"],
        exits["goal_exit"],
        d["graph_nodes"],
        d["graph_edges"],
        d["expansions"],
        d["truncated"],
        d["time"],
        d["memory_bytes"],
    )
