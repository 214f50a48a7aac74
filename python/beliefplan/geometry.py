"""Obstacle geometry in the plane: rectangles and convex polygons, their
conservative covering by ellipses (for the obstacle penalty), and exact
point and segment collision tests on the true shapes (for the simulator and
the evaluation)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ConvexPolygon", "covering_ellipses", "path_collisions", "point_inside", "rectangle"]


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


@dataclass(frozen=True)
class ConvexPolygon:
    """A convex polygon, vertices counter-clockwise (reordered if given clockwise)."""

    vertices: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ValueError(f"a polygon needs at least 3 vertices of shape (n, 2), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("polygon vertices must be finite")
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
        """True when the segment a-b touches the polygon (inside or on its boundary)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        if self.contains(a)[0] or self.contains(b)[0]:
            return True
        v = self.vertices
        for i in range(len(v)):
            c, d = v[i], v[(i + 1) % len(v)]
            d1, d2 = _cross(c, d, a), _cross(c, d, b)
            d3, d4 = _cross(a, b, c), _cross(a, b, d)
            if d1 * d2 <= 0 and d3 * d4 <= 0:
                return True
        return False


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


def covering_ellipses(shape: ConvexPolygon, max_aspect: float = 2.0):
    """Ellipses whose union contains ``shape``: its least-area edge-aligned
    bounding rectangle, cut along its long side into pieces with side ratio
    at most ``max_aspect``, each covered by the ellipse through its corners
    (semi-axes w / sqrt 2 and h / sqrt 2). Returns a list of
    ``(center, semi_axes, axes)`` with ``axes`` the ellipse's orthonormal frame."""
    axes, lo, hi = _min_area_frame(shape.vertices)
    size = hi - lo
    long_axis = int(np.argmax(size))
    short = size[1 - long_axis]
    pieces = max(1, int(np.ceil(size[long_axis] / (max_aspect * short))))
    out = []
    for k in range(pieces):
        plo, phi = lo.copy(), hi.copy()
        plo[long_axis] = lo[long_axis] + size[long_axis] * k / pieces
        phi[long_axis] = lo[long_axis] + size[long_axis] * (k + 1) / pieces
        center_local = 0.5 * (plo + phi)
        semi = (phi - plo) / np.sqrt(2.0)
        out.append((axes @ center_local, semi, axes))
    return out


def point_inside(point, shapes) -> int | None:
    """Index of the first shape containing ``point``, or None."""
    for i, s in enumerate(shapes):
        if s.contains(point)[0]:
            return i
    return None


def path_collisions(path, shapes) -> list[tuple[int, int]]:
    """(segment index t, shape index) for every segment path[t]-path[t+1]
    (or single point, for a path of one state) that touches a shape."""
    p = np.atleast_2d(np.asarray(path, dtype=float))[:, :2]
    hits = []
    if len(p) == 1:
        i = point_inside(p[0], shapes)
        return [] if i is None else [(0, i)]
    for t in range(len(p) - 1):
        for i, s in enumerate(shapes):
            if s.segment_intersects(p[t], p[t + 1]):
                hits.append((t, i))
    return hits
