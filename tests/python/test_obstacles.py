"""Obstacles: geometry, covering, collision tests, the loader's checks, and the
paper's two-phase solve on the built-in light-dark-obstacle scenario."""

import itertools

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.geometry import ConvexPolygon, covering_ellipses, path_collisions, rectangle


def inside_some_ellipse(points, ellipses):
    ok = np.zeros(len(points), dtype=bool)
    for c, semi, axes in ellipses:
        q = (points - c) @ axes / semi
        ok |= (q**2).sum(axis=1) <= 1 + 1e-9
    return ok


@pytest.mark.parametrize(
    "shape",
    [
        rectangle([0, 0], [4, 0.3]),  # a long wall: several ellipses
        rectangle([-1, -1], [1, 1]),
        ConvexPolygon([[0, 0], [2, 1], [1, 3], [-1, 2]]),  # rotated, not a rectangle
        ConvexPolygon([[0, 0], [3, 0], [0, 1]]),
    ],
)
def test_covering_contains_every_sampled_point(shape):
    rng = np.random.default_rng(0)
    v = shape.vertices
    lo, hi = v.min(axis=0), v.max(axis=0)
    pts = rng.uniform(lo, hi, size=(20000, 2))
    pts = np.vstack([pts[shape.contains(pts)], v])  # interior samples and the corners
    ell = covering_ellipses(shape)
    assert inside_some_ellipse(pts, ell).all()


def test_collision_tests_on_hand_made_cases():
    box = rectangle([1, 1], [2, 2])
    assert box.contains([1.5, 1.5])[0] and box.contains([1, 1.5])[0] and not box.contains([0.9, 1.5])[0]
    assert box.segment_intersects([0, 1.5], [3, 1.5])  # straight through
    assert box.segment_intersects([0, 0], [3, 3])  # through the corners
    assert not box.segment_intersects([0, 0], [3, 0.9])  # below
    assert box.segment_intersects([1.5, 1.5], [1.6, 1.6])  # wholly inside
    assert not box.segment_intersects([0, 2.5], [2.5, 2.1])  # passes above
    assert path_collisions([[0, 0], [0, 3], [3, 3]], [box]) == []
    assert path_collisions([[0, 0], [1.5, 1.5], [3, 3]], [box]) == [(0, 0), (1, 0)]
    with pytest.raises(ValueError, match="convex"):
        ConvexPolygon([[0, 0], [2, 0], [1, 0.2], [1, 2]])
    with pytest.raises(ValueError, match="min < max"):
        rectangle([0, 0], [0, 1])


def test_two_phase_solve_goes_around_the_box():
    sc = bp.load_scenario("light-dark-obstacle")
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b)
    assert r.success and r.phase == "obstacle"
    assert path_collisions(r.convex_states, sc.obstacles), "the convex plan crosses the box"
    assert r.collision_free and not path_collisions(r.states, sc.obstacles)
    assert np.abs(r.states[-1] - sc.goal).max() <= 1e-8


def test_closed_loop_with_the_box_counts_collisions():
    r = bp.run("light-dark-obstacle", seed=0)
    assert r.reached
    assert r.collisions == 0 and r.success


def write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text('extends = "light-dark-obstacle"\n' + text)
    return p


@pytest.mark.parametrize(
    "text, match",
    [
        ("[obstacles]\nthickness = 1\n", "unknown key 'thickness'"),
        ("[[obstacles.rectangles]]\nmin = [5.0, 5.0]\nmax = [5.0, 6.0]\n", "min < max"),
        ("[[obstacles.rectangles]]\nmin = [-0.2, -0.2]\nmax = [0.2, 0.2]\n", "goal .* inside obstacle"),
        ("[[obstacles.rectangles]]\nmin = [1.5, -0.2]\nmax = [2.0, 0.2]\n", "start .* inside obstacle"),
        ("[[obstacles.polygons]]\nvertices = [[5, 5], [7, 5], [6, 5.1], [6, 7]]\n", "convex"),
        ("[obstacles]\nmargin = 0.0\n", "margin"),
        ("[[obstacles.rectangles]]\nmin = [5.0]\nmax = [6.0, 6.0]\n", "2 entries"),
    ],
)
def test_loader_errors_name_the_problem(tmp_path, text, match):
    with pytest.raises(bp.ScenarioError, match=match):
        bp.load_scenario(write(tmp_path, text))


def test_range_and_bearing_sensors_from_toml(tmp_path):
    for kind in ("range", "bearing"):
        p = tmp_path / f"{kind}.toml"
        p.write_text(f'''extends = "light-dark"
[sensor]
kind = "{kind}"
landmarks = [[2.0, 2.0], [3.0, -1.0]]
sigma0 = 0.05
sigma1 = [0.1, 0.2]
weight = 0.1
''')
        sc = bp.load_scenario(p)
        r = bp.plan(sc, sc.initial_belief(500, seed=1))
        assert r.success, r.message
        assert np.abs(r.states[-1] - sc.goal).max() <= 1e-8
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "light-dark"\n[sensor]\nkind = "range"\n')
    with pytest.raises(bp.ScenarioError, match="landmarks"):
        bp.load_scenario(bad)


def test_two_walls_convex_plan_collides_and_obstacle_plan_does_not():
    sc = bp.load_scenario("two-walls")
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b)
    assert r.success, r.message
    hits = path_collisions(r.convex_states, sc.obstacles)
    assert {i for _, i in hits} == {0, 1}, "the convex plan runs through both walls"
    assert r.collision_free
    assert np.abs(r.states[-1] - sc.goal).max() <= 1e-8


def test_house_plans_through_the_doors_near_the_beacons():
    sc = bp.load_scenario("house")
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b)
    assert r.success, r.message
    assert r.collision_free, "the plan stays off every wall"
    assert np.abs(r.states[-1] - sc.goal).max() <= 1e-8
    beacons = np.array(sc.data["sensor"]["landmarks"])
    closest = np.linalg.norm(r.states[:, None, :] - beacons[None], axis=2).min(axis=0)
    # Rooms 1 and 2's beacons stand 0.85 from the wall beside their exit door;
    # the plan keeps its clearance from the wall (measured 0.63, 0.66, 0.14).
    assert np.all(closest < 0.75), f"passes near every room's beacon: {closest}"
    room = bp.load_scenario("house-room")
    rr = bp.plan(room, room.initial_belief(1000, seed=0))
    assert rr.success and rr.collision_free and rr.horizon == 30


def test_full_steps_that_fall_more_than_the_model_predicts_are_extended():
    # Two particles of the house's belief: the plan slides along a wall by
    # full steps of about 0.01 whose merit falls more than the QP model
    # predicts; without extending them it took 142 iterations (max_iterations
    # at the default 100), with them 61. The plain backtracking still crawls.
    sc = bp.load_scenario("house")
    b = bp.ParticleBelief(sc.initial_belief(200, seed=1).particles[:2])
    extended = bp.plan(sc, b)
    assert extended.status == "solved" and extended.iterations < 100
    plain = bp.plan(sc, b, settings={"projected_search": False, "max_iterations": 400})
    assert plain.status == "solved" and plain.iterations > extended.iterations
    assert extended.cost == pytest.approx(plain.cost, rel=1e-6)


def test_exact_curvature_gives_the_same_optimum_in_fewer_iterations():
    # The penalty's PSD-projected Hessian alone converges linearly on the house
    # (hundreds of iterations); the exact curvature, when the step's QP stays convex, does not.
    sc = bp.load_scenario("house")
    b = sc.initial_belief(1000, seed=0)
    fast = bp.plan(sc, b)
    slow = bp.plan(sc, b, settings={"exact_curvature": False, "max_iterations": 2000})
    assert fast.success and slow.success, (fast.message, slow.message)
    assert fast.exact_curvature_steps > 0 and slow.exact_curvature_steps == 0
    assert fast.iterations * 5 < slow.iterations, (fast.iterations, slow.iterations)
    assert abs(fast.cost - slow.cost) <= 1e-6 * abs(slow.cost)
    assert np.abs(fast.controls - slow.controls).max() < 1e-3


def test_two_walls_phase_two_continues_the_penalty_and_closed_loop_plans_never_fail():
    sc = bp.load_scenario("two-walls")
    b = sc.initial_belief(1000, seed=0)
    # The paper's start: the convex plan runs through both walls, and phase 2
    # raises beta to 1 in steps from it.
    r = bp.plan(sc, b, settings={"global_routes": 0})
    assert r.success, r.message
    assert len(r.penalty_weights) > 1 and r.penalty_weights[-1] == 1.0
    assert all(a < b for a, b in itertools.pairwise(r.penalty_weights))
    assert len(r.stage_iterations) == len(r.penalty_weights)
    # By default a convex plan that crosses an obstacle goes last: a route
    # starts first, clear of the walls, and needs no continuation.
    d = bp.plan(sc, b)
    assert d.success, d.message
    assert d.candidates[0]["start"] == "route"
    assert d.penalty_weights[-1] == 1.0
    # Without the continuation the first QPs are too badly scaled for some
    # starts (Clarabel: InsufficientProgress); with it no run's plan fails.
    for i in range(4):
        run = bp.run(sc, seed=bp.run_seed(0, i))
        assert run.status == "goal_reached", run.message


def test_covariance_scale_keeps_a_wider_berth(tmp_path):
    base = bp.load_scenario("two-walls")
    f = tmp_path / "wide.toml"
    f.write_text('extends = "two-walls"\n[obstacles]\ncovariance_scale = 0\n')
    narrow = bp.load_scenario(f)
    wide = base
    assert wide.penalty.covariance_scale == 9.0 and narrow.penalty.covariance_scale == 0.0
    b = base.initial_belief(1000, seed=0)
    r0 = bp.plan(narrow, b)
    r1 = bp.plan(wide, b)
    assert r0.collision_free and r1.collision_free
    # Measured with the MAP penalty (zero spread), the wider plan sits lower on the walls' penalty.
    map_pen = base.penalty.expected_under(np.zeros((2, 2)))
    p0 = max(map_pen.value(x) for x in r0.states)
    p1 = max(map_pen.value(x) for x in r1.states)
    assert p1 < p0, (p0, p1)
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "two-walls"\n[obstacles]\ncovariance_scale = -1\n')
    with pytest.raises(bp.ScenarioError, match="covariance_scale"):
        bp.load_scenario(bad)
