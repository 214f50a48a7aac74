"""The unicycle scenarios: a nonlinear robot with a heading, range-bearing
landmarks and a goal on the position (issue 12)."""

from __future__ import annotations

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.scenario import ScenarioError


@pytest.fixture(scope="module")
def landmarks():
    return bp.load_scenario("unicycle-landmarks")


def test_the_scenarios_declare_the_heading_and_a_position_goal(landmarks):
    assert landmarks.angles == (2,)
    assert landmarks.goal_indices == (0, 1)
    assert landmarks.dt == 0.5
    assert landmarks.process_noise.shape == (3, 3)
    assert landmarks.control_lower.tolist() == [-1.0, -1.0]
    walls = bp.load_scenario("unicycle-two-walls")
    assert walls.angles == (2,) and walls.goal_indices == (0, 1) and len(walls.obstacles) == 2


@pytest.mark.parametrize("seed", [0, 3])
def test_first_plans_reach_the_position_and_keep_the_bounds(landmarks, seed):
    b = landmarks.initial_belief(seed=seed)
    p = bp.plan(landmarks, b)
    assert p.status == "solved", p.message
    assert np.abs(p.states[-1, :2] - [6.0, 0.0]).max() <= 1e-6
    assert np.all(np.abs(p.controls) <= 1.0 + 1e-9)
    # The heading is free: no terminal multiplier on it.
    assert p.terminal_multiplier[2] == 0.0


def test_the_two_walls_plan_is_clear_of_the_walls():
    sc = bp.load_scenario("unicycle-two-walls")
    p = bp.plan(sc, sc.initial_belief(seed=1))
    assert p.status == "solved", p.message
    assert p.collision_free
    assert np.abs(p.states[-1, :2] - [6.0, 0.0]).max() <= 1e-6


def test_the_map_of_a_belief_straddling_pi_lands_near_pi():
    rng = np.random.default_rng(4)
    th = np.pi - 0.05 + 0.2 * rng.standard_normal(3000)
    th = (th + np.pi) % (2 * np.pi) - np.pi
    pts = np.column_stack([rng.normal(1, 0.1, 3000), rng.normal(2, 0.1, 3000), th])
    b = bp.ParticleBelief(pts)
    m = b.map_estimate(angles=[2])
    assert abs(((m[2] - (np.pi - 0.05)) + np.pi) % (2 * np.pi) - np.pi) < 0.1
    # The same belief on the line would put the mode at one of the cut's sides.
    s = b.scatter_about(m, angles=[2])
    assert s[2, 2] < 0.1
    assert b.goal_probability([1, 2, -np.pi + 0.01], 0.5, angles=[2]) > 0.8
    assert b.goal_probability([1, 2, 0.0], 0.5, indices=[0, 1], angles=[2]) > 0.99
    with pytest.raises(ValueError, match="angles"):
        b.map_estimate(angles=[-1])


def test_the_filter_keeps_the_heading_wrapped(landmarks):
    b = landmarks.initial_belief(500, seed=2)
    pf = bp.ParticleFilter(landmarks, seed=3)
    truth = bp.TrueSystem(landmarks, seed=4)
    for _ in range(40):
        u = np.array([0.5, 1.0])  # turning: the heading crosses pi
        truth.step(u)
        pf.step(b, u, truth.observe())
        assert np.all(np.abs(b.particles[:, 2]) <= np.pi)
        assert abs(truth.state[2]) <= np.pi


def test_a_closed_loop_run_reports_the_position_error(landmarks):
    r = bp.run(landmarks, seed=0, max_steps=40)
    assert r.goal_indices == (0, 1) and r.angles == (2,)
    assert r.final_true_error == pytest.approx(np.linalg.norm(r.true_states[-1, :2] - [6.0, 0.0]))
    assert np.all(np.abs(r.true_states[:, 2]) <= np.pi)


def _write(tmp_path, text: str):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


BASE = bp.scenario._resolve("unicycle-landmarks").read_text()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (("dt = 0.5", "dt = 0.0"), "dynamics.dt"),
        (("dt = 0.5", "A = [[1.0]]"), "dynamics.A"),
        (("indices = [0, 1]", "indices = [0, 5]"), "goal.indices"),
        (("indices = [0, 1]", "indices = [0, 0]"), "goal.indices"),
        (("state = [6.0, 0.0]", "state = [6.0, 0.0, 1.0]"), "goal.state"),
        (("heading = 2 ", "weight = 2 "), "sensor.weight"),
        (('kind = "unicycle"', 'kind = "bicycle"'), "bicycle"),
    ],
)
def test_loader_errors_name_the_key(tmp_path, change, match):
    old, new = change
    assert old in BASE
    with pytest.raises(ScenarioError, match=match):
        bp.load_scenario(_write(tmp_path, BASE.replace(old, new, 1)))


def test_generated_first_plans_whose_steps_are_all_cut_short_are_solved():
    # From benches/unicycle_generated.py (beliefs/11 and forward/7 at seed 0):
    # the projected model's steps and the exact model's were both cut to a
    # few percent by the line search, and the exact one was paused for ever
    # longer after each, so the plans crept to max_iterations at 100.
    two_modes = {
        "extends_replace": ["initial_belief.components"],
        "initial_belief": {
            "components": [
                {
                    "weight": 0.7008,
                    "mean": [-1.6573, -0.0529, 2.57],
                    "covariance": [
                        [0.004153, -0.003385, -0.002955],
                        [-0.003385, 0.004441, -0.00132],
                        [-0.002955, -0.00132, 0.367814],
                    ],
                },
                {
                    "weight": 0.2992,
                    "mean": [1.1154, -2.1169, 0.2914],
                    "covariance": [
                        [0.171137, 0.135174, 0.075479],
                        [0.135174, 0.34063, 0.318106],
                        [0.075479, 0.318106, 0.534451],
                    ],
                },
            ]
        },
    }
    sc = bp.load_scenario("unicycle-landmarks").replace(toml=two_modes)
    plan = bp.Planner(sc).plan(sc.initial_belief(1000, seed=1173538092), 30)
    assert plan.status == "solved", plan.message
    assert np.abs(plan.states[-1, :2] - [6.0, 0.0]).max() <= 1e-6


def test_a_goal_beyond_the_box_bounds_reach_is_a_value_error_naming_it():
    # K dt max|v| = 30 * 0.5 * 1 = 15 m; no u_max is set, only the box.
    sc = bp.load_scenario("unicycle-landmarks").replace(toml={"goal": {"state": [15.5, 0.0]}})
    belief = sc.initial_belief(300, seed=0)
    with pytest.raises(
        ValueError,
        match=r"goal unreachable: .* 30 steps with the controls in \[\[-1\.0, -1\.0\], \[1\.0, 1\.0\]\] can move at most 15\.0",
    ):
        bp.plan(sc, belief)
    # Within reach (a detour allowed), the same scenario plans.
    near = bp.load_scenario("unicycle-landmarks").replace(toml={"goal": {"state": [12.0, 0.0]}})
    assert bp.plan(near, belief).status == "solved"


def test_closed_loop_trials_solve_a_far_goal_the_open_loop_ones_crept_on():
    # benches/unicycle_generated.py far/15 (seed 0), K = 100: the open-loop
    # trials u + a (v - u) turn the early headings and swing the whole later
    # path, so every step was cut to 1/32 and the plan crept to
    # max_iterations; the closed-loop trials follow the QP's predicted path.
    # The trials compared without the damping (which lets the open-loop ones
    # solve too, in 56 iterations: it shortens the steps they overshoot).
    sc = bp.load_scenario("unicycle-landmarks").replace(toml={"goal": {"state": [4.4354, -2.7161]}})
    belief = sc.initial_belief(1000, seed=137889124)
    plan = bp.Planner(sc).plan(belief, 100)
    assert plan.status == "solved" and plan.iterations <= 40, plan.message
    assert np.abs(plan.states[-1, :2] - [4.4354, -2.7161]).max() <= 1e-6
    assert np.all(plan.controls >= sc.control_lower - 1e-12) and np.all(plan.controls <= sc.control_upper + 1e-12)
    closed = bp.Planner(sc, {"damping": 0.0}).plan(belief, 100)
    assert closed.status == "solved" and closed.iterations <= 30, closed.message
    open_loop = bp.Planner(sc, {"closed_loop_search": False, "damping": 0.0}).plan(belief, 100)
    assert open_loop.status == "max_iterations"
    assert closed.cost < open_loop.cost


def test_the_damping_solves_long_plans_the_undamped_steps_crept_on():
    # benches/unicycle_generated.py far/7 and far/27 (seed 0), K = 100: without
    # the Levenberg-Marquardt damping the Gauss-Newton steps were cut to
    # 1/16-1/4 for 90 iterations (far/7: the cost falling 0.05 an iteration;
    # far/27: stationarity creeping at 2.6e-4); damped, both are solved.
    sc = bp.load_scenario("unicycle-landmarks")
    for goal, seed, iterations in (([-8.5024, 5.4765], 1510020791, 100), ([0.5989, -11.46], 1266625044, 40)):
        case = sc.replace(toml={"goal": {"state": goal}})
        belief = case.initial_belief(1000, seed=seed)
        damped = bp.Planner(case).plan(belief, 100)
        assert damped.status == "solved" and damped.iterations <= iterations, damped.message
        assert np.abs(damped.states[-1, :2] - goal).max() <= 1e-6
        undamped = bp.Planner(case, {"damping": 0.0}).plan(belief, 100)
        assert undamped.status == "max_iterations"
        assert damped.cost < undamped.cost


def _mixture(*components):
    return {
        "extends_replace": ["initial_belief.components"],
        "initial_belief": {"components": [{"weight": w, "mean": m, "covariance": c} for w, m, c in components]},
    }


WALLS_1 = _mixture(
    (
        0.3234,
        [-1.8246, -0.2008, -2.7818],
        [[0.006525, 0.004049, 0.004062], [0.004049, 0.028211, 0.023853], [0.004062, 0.023853, 0.028176]],
    ),
    (
        0.5639,
        [-2.3887, 0.5926, -1.2214],
        [[0.010932, -0.014635, -0.010953], [-0.014635, 0.041315, 0.061892], [-0.010953, 0.061892, 0.567816]],
    ),
    (
        0.1127,
        [-1.6446, -2.0181, -0.0957],
        [[0.048227, -0.009407, -0.028325], [-0.009407, 0.011398, 0.029726], [-0.028325, 0.029726, 0.411443]],
    ),
)
WALLS_34 = _mixture(
    (
        0.1154,
        [-1.2161, 0.402, 0.02],
        [[0.067044, 0.010077, -0.06104], [0.010077, 0.042965, 0.023447], [-0.06104, 0.023447, 0.10522]],
    ),
    (
        0.5666,
        [-2.2834, -0.9512, 2.846],
        [[0.030863, 0.003238, 0.008202], [0.003238, 0.0347, -0.005577], [0.008202, -0.005577, 0.043503]],
    ),
    (
        0.318,
        [-1.418, -1.5775, -2.5877],
        [[0.00298, -0.002948, -0.028681], [-0.002948, 0.00922, 0.035798], [-0.028681, 0.035798, 0.448052]],
    ),
)
WALLS_14 = _mixture(
    (
        0.3604,
        [-2.0032, -1.118, 0.9313],
        [[0.022945, -0.01463, 0.011417], [-0.01463, 0.087321, 0.003907], [0.011417, 0.003907, 0.009292]],
    ),
    (
        0.4773,
        [0.524, 0.8075, -1.6225],
        [[0.003705, 0.001355, 0.003714], [0.001355, 0.037172, 0.021292], [0.003714, 0.021292, 0.031142]],
    ),
    (
        0.1624,
        [-1.2946, 2.1668, 0.735],
        [[0.015045, 0.000924, 0.015398], [0.000924, 0.0108, 0.011618], [0.015398, 0.011618, 0.119805]],
    ),
)


@pytest.mark.parametrize(
    "goal, belief, seed",
    [([6.1703, 1.7357], WALLS_1, 1421543174), ([7.2838, 1.7518], WALLS_34, 1332057150)],
    ids=["walls-1", "walls-34"],
)
def test_generated_plans_through_the_walls_are_solved_by_closed_loop_trials(goal, belief, seed):
    # benches/unicycle_generated.py walls/1 and walls/34 (seed 0), K = 60:
    # three-mode beliefs left of the walls facing every way, goals right of
    # them; with open-loop trials every start ends max_iterations (the trials
    # compared without the damping, which changes which steps overshoot).
    sc = bp.load_scenario("unicycle-two-walls").replace(toml={"goal": {"state": goal}, **belief})
    b = sc.initial_belief(1000, seed=seed)
    for settings in ({}, {"damping": 0.0}):
        plan = bp.Planner(sc, settings).plan(b, 60)
        assert plan.status == "solved" and plan.success and plan.collision_free, plan.message
        assert np.abs(plan.states[-1, :2] - goal).max() <= 1e-6
    assert bp.Planner(sc, {"closed_loop_search": False, "damping": 0.0}).plan(b, 60).status == "max_iterations"


def test_a_terminal_correction_that_raises_the_merit_is_refused():
    # unicycle-two-walls, belief seed 6: a step the merit accepted for its cost
    # left a terminal residual of 3; its minimum-norm correction through the
    # unicycle threw the cost from 38 to 1.6e5 (into a wall), and the convex
    # start then crept for 108 iterations. The correction is kept only when it
    # lowers the merit too.
    sc = bp.load_scenario("unicycle-two-walls")
    plan = bp.Planner(sc).plan(sc.initial_belief(1000, seed=6))
    assert plan.status == "solved" and plan.success, plan.message
    assert plan.iterations <= 50


def test_a_unicycle_on_a_generated_map():
    """random_map(robot="unicycle"): the point robot's map, a unicycle on it."""
    from beliefplan.scenarios import random_map

    point, uni = random_map(11), random_map(11, robot="unicycle")
    assert uni.name == "random-unicycle-map-11"
    belief = uni.initial_belief(200, seed=0)
    assert belief.particles.shape == (200, 3)
    assert np.array_equal(uni.goal[:2], point.goal)
    assert uni.goal_indices == (0, 1) and uni.angles == (2,)
    assert uni.data["obstacles"] == point.data["obstacles"]
    with pytest.raises(ValueError, match="robot"):
        random_map(11, robot="tank")


def test_the_berth_never_raises_the_penalty_at_the_goal():
    """Map 11's goal is 0.2 from a box, inside its 4-sd berth for the unicycle's
    spread: the berth was cut nowhere, and every start ended max_iterations
    (stationarity 5e8, 0.65 s; the closed loop's plans all unconverged). A
    covering is now grown only as far as keeps the goal's penalty at the
    margin value: solved, within the berth, clear."""
    from beliefplan.scenarios import random_map

    sc = random_map(11, robot="unicycle")
    for seed in (0, 1):
        r = bp.Planner(sc).plan(sc.initial_belief(1000, seed=seed), 40)
        assert r.status == "solved", r.message
        assert r.collision_free
        assert r.candidates[r.chosen]["within_berth"]


def test_a_max_iterations_message_says_whether_the_objective_was_still_falling():
    """Two generated inputs end max_iterations at 100 (benches/unicycle_generated.py
    --seed 1, far/55 and walls/14, K = 100): one still descending (it solves
    with more iterations), one settled (its stationarity creeps at 2.5e-4)."""
    falling = bp.load_scenario("unicycle-landmarks").replace(toml={"goal": {"state": [-10.2317, 4.2029]}})
    b = falling.initial_belief(1000, seed=391653219)
    r = bp.Planner(falling).plan(b, 100)
    assert r.status == "max_iterations"
    assert "still falling" in r.message and "a higher max_iterations may meet them" in r.message
    more = bp.Planner(falling, settings={"max_iterations": 400}).plan(b, 100)
    assert more.status == "solved", more.message
    settled = bp.load_scenario("unicycle-two-walls").replace(
        toml={"goal": {"state": [6.2101, 1.9258]}, **WALLS_14},
    )
    r = bp.Planner(settled).plan(settled.initial_belief(1000, seed=1580903206), 100)
    assert r.status == "max_iterations"
    assert "the objective had settled" in r.message
