"""The geometry in the Rust core against the former pure-Python versions (the
reference here), the global routes, and the random map generator."""

import pickle

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import _core
from beliefplan.geometry import (
    ConvexPolygon,
    global_routes,
    path_collisions,
    paths_collisions,
    point_inside,
    rectangle,
)
from beliefplan.scenarios import random_map, random_map_toml


def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def ref_contains(v, p):
    return all(_cross(v[i], v[(i + 1) % len(v)], p) >= -1e-12 for i in range(len(v)))


def ref_segment_intersects(v, a, b):
    """The former ConvexPolygon.segment_intersects."""
    if ref_contains(v, a) or ref_contains(v, b):
        return True
    for i in range(len(v)):
        c, d = v[i], v[(i + 1) % len(v)]
        if _cross(c, d, a) * _cross(c, d, b) <= 0 and _cross(a, b, c) * _cross(a, b, d) <= 0:
            return True
    return False


def ref_path_collisions(path, shapes):
    """The former geometry.path_collisions."""
    p = np.atleast_2d(np.asarray(path, dtype=float))[:, :2]
    if len(p) == 1:
        i = next((i for i, s in enumerate(shapes) if ref_contains(s.vertices, p[0])), None)
        return [] if i is None else [(0, i)]
    return [
        (t, i)
        for t in range(len(p) - 1)
        for i, s in enumerate(shapes)
        if ref_segment_intersects(s.vertices, p[t], p[t + 1])
    ]


def random_shapes(rng, n):
    out = []
    for _ in range(n):
        c, r = rng.uniform(0, 10, 2), rng.uniform(0.3, 1.5)
        a = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(3, 8)))
        try:
            out.append(ConvexPolygon(c + r * np.column_stack([np.cos(a), np.sin(a)])))
        except ValueError:
            out.append(rectangle(c, c + r))
    return out


def test_collisions_match_the_python_reference_on_random_paths():
    rng = np.random.default_rng(0)
    total = 0
    for _ in range(200):
        shapes = random_shapes(rng, 6)
        path = rng.uniform(0, 10, size=(rng.integers(1, 12), 3))  # a third column is ignored
        got = path_collisions(path, shapes)
        assert got == ref_path_collisions(path, shapes)
        total += len(got)
        p = rng.uniform(0, 10, 2)
        ref = next((i for i, s in enumerate(shapes) if ref_contains(s.vertices, p)), None)
        assert point_inside(p, shapes) == ref
    assert total > 50


def test_batched_paths_and_exact_touching_cases():
    box = rectangle([1, 1], [2, 2])
    assert path_collisions([[0, 0], [1.5, 1.5], [3, 3]], [box]) == [(0, 0), (1, 0)]
    assert paths_collisions([[[0, 0], [0, 3]], [[0, 1.5], [3, 1.5]], [[1.5, 1.5]]], [box]) == [[], [(0, 0)], [(0, 0)]]
    assert path_collisions([[0, 3], [1, 2]], [box]) == [(0, 0)], "touching a corner is a collision"
    # Collinear with an edge but beyond it: the former test called it a hit, the exact one does not.
    assert ref_segment_intersects(box.vertices, np.array([3.0, 1.0]), np.array([4.0, 1.0]))
    assert path_collisions([[3, 1], [4, 1]], [box]) == []
    with pytest.raises(ValueError, match="ConvexPolygon"):
        path_collisions([[0, 0], [1, 1]], [np.eye(2)])
    with pytest.raises(ValueError, match="non-finite"):
        path_collisions([[0, 0], [np.nan, 1]], [box])


def test_polygons_pickle_and_reject_a_twice_wound_boundary():
    box = rectangle([1, 1], [2, 2])
    again = pickle.loads(pickle.dumps(box))
    assert np.array_equal(again.vertices, box.vertices) and again.segment_intersects([0, 1.5], [3, 1.5])
    star = [[np.cos(a), np.sin(a)] for a in np.arange(5) * 4 * np.pi / 5]
    with pytest.raises(ValueError, match="convex"):
        ConvexPolygon(star)
    with pytest.raises(ValueError, match="winds"):
        ConvexPolygon([[0, 0], [1, 0], [0, 1], [0, 0], [1, 0], [0, 1]])
    grown = box.inflate(0.2)
    assert grown.contains([[0.81, 1.5], [2.14, 2.14]]).all() and not grown.contains([0.7, 1.5])[0]
    assert isinstance(box._rust, _core.ConvexPolygon)


def test_global_routes_are_free_distinct_and_followable():
    shapes = [rectangle([4, 2], [5, 8]), ConvexPolygon([[6.5, 4], [7.5, 5], [6.5, 6]])]
    r = global_routes([1, 5], [9, 5], shapes, margin=0.3, k=3, horizon=40, u_max=0.5)
    assert 2 <= len(r.routes) <= 3
    grown = [s.inflate(0.3) for s in shapes]
    sigs = {route.signature for route in r.routes}
    assert len(sigs) == len(r.routes)
    for route in r.routes:
        assert path_collisions(route.points, grown) == []
        assert route.waypoints.shape == (41, 2) and route.controls.shape == (40, 2)
        assert route.reachable and np.linalg.norm(route.controls, axis=1).max() <= 0.5 + 1e-12
        assert np.allclose(route.controls.sum(axis=0), [8, 0])
    assert r.routes[0].length <= r.routes[-1].length
    assert r.time > 0 and r.memory_bytes > 0 and r.graph_nodes > 2
    short = global_routes([1, 5], [9, 5], shapes, margin=0.3, k=1, horizon=10, u_max=0.5)
    assert not short.routes[0].reachable and short.routes[0].required_steps > 10
    wall = [rectangle([4, -20], [5, 20])]
    with pytest.raises(ValueError, match="no collision-free route"):
        global_routes(
            [1, 5],
            [9, 5],
            [*wall, rectangle([3.9, 19], [20, 21]), rectangle([3.9, -21], [20, -19]), rectangle([19, -21], [21, 21])],
            margin=0.1,
        )
    with pytest.raises(ValueError, match="inside"):
        global_routes([4.5, 5], [9, 5], wall, margin=0.1)
    with pytest.raises(ValueError, match="max_expansions"):
        global_routes([1, 5], [9, 5], shapes, max_expansions=0)


@pytest.mark.parametrize("seed", range(50))
def test_every_generated_map_loads_with_a_free_route(seed):
    sc = random_map(seed)
    assert isinstance(sc, bp.Scenario) and sc.name == f"random-map-{seed}"
    assert 6 <= len(sc.obstacles) <= 9
    margin = sc.data["obstacles"]["margin"]
    grown = [s.inflate(margin) for s in sc.obstacles]
    for p in [*sc.mixture_means, sc.goal]:
        assert point_inside(p[:2], grown) is None
    assert path_collisions([sc.mixture_means.mean(axis=0), sc.goal], sc.obstacles), "the goal is behind an obstacle"
    r = global_routes(sc.mixture_means.mean(axis=0), sc.goal, sc.obstacles, margin=margin, k=1)
    assert path_collisions(r.routes[0].points, grown) == []


def test_random_maps_are_deterministic_per_seed():
    assert random_map_toml(7) == random_map_toml(7)
    assert random_map_toml(7) != random_map_toml(8)
    assert random_map_toml(7, 5).count("[[obstacles.rectangles]]") == 5
    with pytest.raises(ValueError, match="seed"):
        random_map_toml(-1)
