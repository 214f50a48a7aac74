"""Issue 10's cases that used to fail: a plan that tunnels through the box
between two steps (reported as a success), the far start at the control
bound (stalled on complementarity), and first plans on generated maps."""

from __future__ import annotations

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.scenarios import random_map


@pytest.mark.parametrize("horizon", [20, 40, 60])
def test_the_tunnelling_start_gives_a_clear_solved_plan(horizon):
    sc = bp.load_scenario("light-dark-obstacle")
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b, horizon, start=[2.7, 0.2])
    # Never a success with a collision; here a solved and clear plan.
    assert r.collision_free or not r.success
    assert r.status == "solved", r.message
    assert r.collision_free
    assert r.success


def test_the_far_start_at_the_bound_is_solved_within_20_iterations():
    sc = bp.load_scenario("light-dark")
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b, 50, start=[79, 0])
    assert r.status == "solved", r.message
    assert r.iterations <= 20
    assert np.linalg.norm(np.diff(r.states, axis=0), axis=1).max() <= sc.u_max + 1e-9


@pytest.mark.parametrize("seed", [0, 2, 3, 8])
def test_first_plans_on_generated_maps_are_solved_and_clear(seed):
    # Maps whose first plans ended max_iterations or numerical_error before
    # the exact segment Hessian, the start order and the QP accuracy fixes.
    sc = random_map(seed)
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b)
    assert r.status == "solved", r.message
    assert r.collision_free and r.success
    chosen = r.candidates[r.chosen]
    assert chosen["status"] == "solved" and chosen["collision_free"]


def test_the_riccati_ipm_and_clarabel_agree_on_a_generated_map():
    sc = random_map(1)
    b = sc.initial_belief(1000, seed=0)
    a = bp.plan(sc, b, settings=bp.SqpSettings(riccati_ipm=True))
    c = bp.plan(sc, b, settings=bp.SqpSettings(riccati_ipm=False))
    assert a.status == c.status == "solved"
    assert a.ipm_solves > 0 and a.clarabel_solves == 0
    assert c.ipm_solves == 0 and c.clarabel_solves > 0
    assert abs(a.cost - c.cost) <= 1e-7 * abs(c.cost)
    assert np.abs(a.controls - c.controls).max() < 1e-4


@pytest.mark.parametrize("belief_seed", [0, 1])
def test_the_routes_keep_the_berths_clearance_past_a_gap_narrower_than_the_spread(belief_seed):
    # Map 4: the shortest route around the obstacles inflated by the margin
    # passes a 0.53-wide gap between two rectangles where the berth's penalty
    # is 1e5-1e6 (a clear MAP path, yet 4 of 20 closed-loop runs touched the
    # wall there). The routes now keep the margin plus the berth's clearance
    # (3 sd of the predicted spread, 0.18 here), which that gap cannot give:
    # every route starts outside it and the plan kept is within the berth.
    sc = random_map(4)
    b = sc.initial_belief(1000, seed=belief_seed)
    r = bp.plan(sc, b)
    assert r.success, r.message
    margin = 0.2  # random_map's default margin
    routes = [c for c in r.candidates if c["start"] == "route"]
    assert routes and all(c["clearance"] > margin + 0.1 for c in routes)
    chosen = r.candidates[r.chosen]
    assert chosen["within_berth"] and chosen["penalty"] <= 1.0
    assert chosen["status"] == "solved" and chosen["collision_free"]
    # Without a berth the routes keep the margin alone.
    flat = random_map(4, covariance_scale=0.0)
    r0 = bp.plan(flat, flat.initial_belief(1000, seed=belief_seed))
    assert all(c["clearance"] == pytest.approx(margin) for c in r0.candidates if c["start"] == "route")


@pytest.mark.parametrize("belief_seed", [0, 1])
def test_a_solved_clear_plan_outside_the_berth_is_not_kept_when_a_later_start_is_within_it(belief_seed):
    # Map 23: the first route's plan is solved and its MAP path clear, but its
    # berth penalty is 2e3-2e4 (above P_b = 100); the second route's is within
    # (the 3-sd berth these cases were found with).
    sc = random_map(23, covariance_scale=9.0)
    r = bp.plan(sc, sc.initial_belief(1000, seed=belief_seed))
    assert r.success, r.message
    first, chosen = r.candidates[0], r.candidates[r.chosen]
    assert first["status"] == "solved" and first["collision_free"]
    assert not first["within_berth"] and first["penalty"] > 100
    assert r.chosen > 0 and chosen["within_berth"] and chosen["penalty"] <= 100
    assert chosen["status"] == "solved" and chosen["collision_free"]


def test_the_kept_plan_is_within_the_berth_whenever_some_start_is():
    for seed in (4, 16, 20, 21):
        sc = random_map(seed, covariance_scale=9.0)
        r = bp.plan(sc, sc.initial_belief(1000, seed=0))
        good = [c for c in r.candidates if c["status"] == "solved" and c["collision_free"] and c["within_berth"]]
        assert good, f"map {seed}: no start within the berth"
        assert r.candidates[r.chosen] in good
        # Only the last start run can be the first good one (the starts run in turn).
        assert r.candidates[-1] is good[0] or r.candidates[-1] == good[0]


def test_the_projected_search_stops_plans_creeping_along_their_bounds():
    # Plans pressed against |u| <= u_max whose cost falls along the bound: the
    # QP's full steps are cut short there, and without the projected search
    # beyond them (P(u + a d), a = 2, 4, 8) the starts crept for 100 iterations.
    # Maps 30-39, belief 0: 752 SQP iterations in all without, 400 with
    # (2026-12-22), every plan a success either way.
    its, longest = {}, {}
    for projected in (True, False):
        its[projected], longest[projected] = 0, 0
        for m in range(30, 40):
            sc = random_map(m, covariance_scale=9.0)  # the 3-sd berth of 2026-12-22
            r = bp.plan(sc, sc.initial_belief(1000, seed=0), settings=bp.SqpSettings(projected_search=projected))
            assert r.success, (m, projected, r.message)
            its[projected] += r.iterations
            longest[projected] = max(longest[projected], max(c["iterations"] for c in r.candidates))
    assert its[True] < 0.7 * its[False], its
    assert longest[False] >= 100 > longest[True], longest


@pytest.mark.parametrize("belief_seed", [0, 1])
def test_a_continuation_stuck_inside_a_wall_ends_stalled_not_in_a_numerical_error(belief_seed):
    # Map 3 from the paper's start (the convex path, across a wall): the
    # penalty cannot pull the path around the wall's end, and the
    # continuation raised beta 100-fold for 15 stages, its penalty ~1e40
    # throughout, until Clarabel failed at the problem's weight
    # (`numerical_error` after 41-56 iterations). Now it stops as `stalled`
    # once the weighted penalty exceeds 1 / tol_stationarity times the belief
    # cost with the path still inside, naming the way out; the global routes
    # solve it.
    sc = random_map(3)
    b = sc.initial_belief(1000, seed=belief_seed)
    r = bp.plan(sc, b, settings=bp.SqpSettings(global_routes=0))
    assert r.status == "stalled" and not r.success and r.collision_free is False
    assert "global_routes" in r.message and "inside an" in r.message
    assert r.iterations <= 25
    assert np.all(np.isfinite(r.controls)) and np.all(np.isfinite(r.states))
    # Its cost is the objective at the problem's weight (the penalty deep in a wall), not the stage's.
    assert r.cost > 1e6 and r.penalty_weights[-1] < 1.0
    good = bp.plan(sc, b)
    assert good.status == "solved" and good.success
