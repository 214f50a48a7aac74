"""Models written in Python (issue 12 item 6): PythonDynamics and PythonSensor
in the planner, the filter, the true system and the closed loop, and the
errors of their callables."""

from __future__ import annotations

import copy
import pickle
import threading

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.scenario import ScenarioError


def unicycle(dt: float, q: np.ndarray, counts: dict | None = None, fail=None) -> bp.PythonDynamics:
    """The built-in unicycle in Python; ``counts`` tallies the calls, ``fail(name, n)``
    may raise or return a replacement output on call n of ``name``."""
    counts = {} if counts is None else counts

    def tick(name):
        counts[name] = counts.get(name, 0) + 1
        return fail(name, counts[name]) if fail else None

    def step(X, U):
        out = X + dt * np.column_stack([U[:, 0] * np.cos(X[:, 2]), U[:, 0] * np.sin(X[:, 2]), U[:, 1]])
        bad = tick("step")
        return out if bad is None else bad

    def jacobians(x, u):
        s, c = np.sin(x[2]), np.cos(x[2])
        a = np.array([[1.0, 0.0, -dt * u[0] * s], [0.0, 1.0, dt * u[0] * c], [0.0, 0.0, 1.0]])
        b = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        bad = tick("jacobians")
        return (a, b) if bad is None else bad

    return bp.PythonDynamics(3, 2, step, jacobians, q, angles=[2])


def range_bearing(landmarks, sigma0=0.05, sigma1=0.2, range_weight=0.05, bearing_weight=0.01, fail=None):
    """The built-in range-bearing sensor (bearings relative to the heading) in Python."""
    lm = np.asarray(landmarks, dtype=float)
    m = len(lm)
    calls = {"n": 0}

    def parts(x):
        d = x[:2] - lm
        return d, d[:, 0] ** 2 + d[:, 1] ** 2

    def observe(x):
        calls["n"] += 1
        if fail is not None and calls["n"] >= fail:
            return np.full(2 * m, np.nan)
        d, r2 = parts(x)
        # The bearing: the direction from the robot to the landmark (-d), relative to the heading.
        return np.concatenate([np.sqrt(r2), np.arctan2(-d[:, 1], -d[:, 0]) - x[2]])

    def jacobian(x):
        d, r2 = parts(x)
        r = np.sqrt(r2)
        return np.block(
            [
                [(d / r[:, None]), np.zeros((m, 1))],
                [np.column_stack([-d[:, 1], d[:, 0]]) / r2[:, None], -np.ones((m, 1))],
            ]
        )

    def noise_covariance(x):
        return np.diag(np.tile(sigma0**2 + sigma1**2 * parts(x)[1], 2))

    def cost_weight(x):
        r2 = parts(x)[1]
        return np.diag(np.concatenate([range_weight * r2, bearing_weight * r2**2]))

    return bp.PythonSensor(3, 2 * m, observe, jacobian, noise_covariance, cost_weight, angles=range(m, 2 * m))


def vectorized_range_bearing(landmarks, sigma0=0.05, sigma1=0.2, range_weight=0.05, bearing_weight=0.01, calls=None):
    """The same sensor with vectorised callables ((M, 3) states in, outputs stacked);
    ``calls`` tallies the calls of each callable and the states they took."""
    lm = np.asarray(landmarks, dtype=float)
    m = len(lm)
    calls = {} if calls is None else calls

    def tick(name, X):
        n, k = calls.get(name, (0, 0))
        calls[name] = (n + 1, k + len(X))

    def parts(X):
        d = X[:, None, :2] - lm[None]  # (M, m, 2)
        return d, d[..., 0] ** 2 + d[..., 1] ** 2

    def observe(X):
        tick("observe", X)
        d, r2 = parts(X)
        return np.concatenate([np.sqrt(r2), np.arctan2(-d[..., 1], -d[..., 0]) - X[:, 2:3]], axis=1)

    def jacobian(X):
        tick("jacobian", X)
        d, r2 = parts(X)
        r = np.sqrt(r2)
        h = np.zeros((len(X), 2 * m, 3))
        h[:, :m, :2] = d / r[..., None]
        h[:, m:, 0] = -d[..., 1] / r2
        h[:, m:, 1] = d[..., 0] / r2
        h[:, m:, 2] = -1.0
        return h

    def diagonal(v):
        out = np.zeros((*v.shape, v.shape[-1]))
        idx = np.arange(v.shape[-1])
        out[:, idx, idx] = v
        return out

    def noise_covariance(X):
        tick("noise_covariance", X)
        return diagonal(np.tile(sigma0**2 + sigma1**2 * parts(X)[1], 2))

    def cost_weight(X):
        tick("cost_weight", X)
        r2 = parts(X)[1]
        return diagonal(np.concatenate([range_weight * r2, bearing_weight * r2**2], axis=1))

    return bp.PythonSensor(
        3, 2 * m, observe, jacobian, noise_covariance, cost_weight, angles=range(m, 2 * m), vectorized=True
    )


@pytest.fixture(scope="module")
def sc():
    return bp.load_scenario("unicycle-landmarks")


def python_unicycle(sc, **kw):
    return sc.replace(dynamics=unicycle(sc.dt, sc.process_noise, **kw))


# ---------------------------------------------------------------- agreement with the built-in models


def test_the_python_unicycle_plans_as_the_built_in_one(sc):
    mine = python_unicycle(sc)
    assert mine.angles == (2,) and mine.goal_indices == sc.goal_indices and mine.dt is None
    belief = sc.initial_belief(seed=0)
    builtin, ours = bp.plan(sc, belief), bp.plan(mine, belief)
    assert builtin.success and ours.success
    assert np.abs(ours.controls - builtin.controls).max() <= 1e-6
    assert np.abs(ours.states - builtin.states).max() <= 1e-6
    # A Planner replans with it (the workspace kept), from a given start too.
    planner = bp.Planner(mine)
    again = planner.plan(belief, start=belief.map_estimate(angles=[2]) + np.array([0.1, 0.0, 0.0]))
    assert again.success


def test_python_models_are_called_on_the_planning_thread_for_large_beliefs(sc):
    # From 32 768 particles a plan runs on one of the thread pool's threads
    # (belief::pool), except with Python models: their callbacks stay on the
    # caller's thread, where its thread-local state (np.errstate, ...) holds.
    import threading

    threads = set()

    def fail(name, n):
        threads.add(threading.get_ident())

    mine = python_unicycle(sc, fail=fail)
    r = bp.plan(mine, sc.initial_belief(40_000, seed=1))
    assert r.success and threads == {threading.get_ident()}


def test_the_python_unicycle_is_callable_through_its_checks(sc):
    d = unicycle(sc.dt, sc.process_noise)
    x, u = np.array([0.3, -1.0, 2.9]), np.array([0.7, -0.4])
    assert np.allclose(d.step(x, u), sc.dynamics.step(x, u), rtol=0, atol=1e-15)
    for mine, theirs in zip(d.jacobians(x, u), sc.dynamics.jacobians(x, u), strict=True):
        assert np.allclose(mine, theirs, rtol=0, atol=1e-15)
    assert d.state_dim == 3 and d.control_dim == 2 and d.angles == [2]
    assert np.array_equal(d.process_noise_covariance, sc.process_noise)
    assert "PythonDynamics(state_dim=3" in repr(d)


def test_the_filter_steps_every_particle_in_one_call_and_wraps_the_heading(sc):
    counts: dict = {}
    mine = python_unicycle(sc, counts=counts)
    n = 5000  # more than one of the filter's chunks of 4096 particles
    b_ours, b_builtin = sc.initial_belief(n, seed=2), sc.initial_belief(n, seed=2)
    pf_ours, pf_builtin = bp.ParticleFilter(mine, seed=3), bp.ParticleFilter(sc, seed=3)
    truth = bp.TrueSystem(mine, seed=4)
    for k in range(30):
        u = np.array([0.5, 1.0])  # turning: the heading crosses pi
        truth.step(u)
        z = truth.observe()
        before = counts.get("step", 0)
        pf_ours.step(b_ours, u, z)
        assert counts["step"] == before + 1, f"step {k}: one vectorised call per prediction"
        pf_builtin.step(b_builtin, u, z)
        assert np.all(np.abs(b_ours.particles[:, 2]) <= np.pi)
        assert abs(truth.state[2]) <= np.pi
    # The same noise draws through the same model: the same particles (up to libm's last bits).
    assert np.abs(b_ours.particles - b_builtin.particles).max() < 1e-9
    assert np.allclose(b_ours.weights, b_builtin.weights, rtol=1e-6, atol=0)


def test_a_closed_loop_run_with_the_python_unicycle(sc):
    r = bp.run(python_unicycle(sc), seed=0, max_steps=4)
    assert r.angles == (2,) and len(r.controls) == 4
    assert np.all(np.abs(r.true_states[:, 2]) <= np.pi)


def test_a_python_range_bearing_sensor_plans_and_filters(sc):
    sensor = range_bearing(sc.sensor_spec.landmarks)
    mine = sc.replace(sensor=sensor)
    assert mine.sensor_spec.kind == "python" and mine.dynamics is sc.dynamics
    for x in ([0.3, -0.2, 2.9], [4.0, 1.0, -3.0]):
        x = np.array(x)
        assert np.abs(sensor.information_weight(x) - sc.sensor.information_weight(x)).max() < 1e-12
    belief = sc.initial_belief(300, seed=0)
    ours, builtin = bp.plan(mine, belief, horizon=15), bp.plan(sc, belief, horizon=15)
    assert ours.success, ours.message
    assert np.abs(ours.states[-1, :2] - [6.0, 0.0]).max() <= 1e-6
    # W is the built-in's; its derivatives are differenced: the same plan up to the tolerances.
    assert np.abs(ours.controls - builtin.controls).max() < 1e-4
    # The filter: the bearings' residuals wrapped, the likelihood the built-in's.
    b_ours, b_builtin = sc.initial_belief(300, seed=1), sc.initial_belief(300, seed=1)
    pf_ours, pf_builtin = bp.ParticleFilter(mine, seed=5), bp.ParticleFilter(sc, seed=5)
    truth = bp.TrueSystem(mine, seed=6)
    for _ in range(5):
        u = np.array([0.6, 0.8])
        truth.step(u)
        z = truth.observe()
        assert np.all(np.abs(z[2:]) <= np.pi)
        pf_ours.step(b_ours, u, z)
        pf_builtin.step(b_builtin, u, z)
    assert np.allclose(b_ours.particles, b_builtin.particles, rtol=0, atol=1e-12)
    assert np.allclose(b_ours.log_weights, b_builtin.log_weights, rtol=0, atol=1e-9)
    # A bearing off by a full turn is the same observation.
    x = np.array([1.0, 0.5, 3.0])
    z = sensor.observe(x) + np.array([0.01, -0.02, 0.03, 0.01])
    shifted = z + np.array([0.0, 0.0, 2 * np.pi, -2 * np.pi])
    assert sensor.log_likelihood(x, z) == pytest.approx(sensor.log_likelihood(x, shifted), abs=1e-9)


def test_the_default_cost_weight_is_the_noise_covariance():
    # Larger where the sensor is poor (light-dark's convention): its inverse
    # would steer the plan away from good sensing.
    r = np.array([[2.0, 0.5], [0.5, 1.0]])
    s = bp.PythonSensor(2, 2, lambda x: x.copy(), lambda x: 2.0 * np.eye(2), lambda x: r)
    x = np.array([0.3, 0.4])
    assert np.array_equal(s.cost_weight(x), r)
    assert np.allclose(s.information_weight(x), 4.0 * r, rtol=1e-15, atol=0)
    assert s.angles == [] and s.observation_dim == 2 and "PythonSensor" in repr(s)


def test_a_light_dark_sensor_in_python_plans():
    # Its designed weight is the noise covariance: cost_weight's default.
    ld = bp.load_scenario("light-dark")

    def noise(x):
        return np.eye(2) / (1.0 + 2.0 * max(x[0], 0.0))

    sensor = bp.PythonSensor(2, 2, lambda x: x.copy(), lambda x: np.eye(2), noise)
    walk = bp.PythonDynamics(2, 2, lambda X, U: X + U, lambda x, u: (np.eye(2), np.eye(2)), ld.process_noise)
    belief = ld.initial_belief(seed=0)
    ours, builtin = bp.plan(ld.replace(dynamics=walk, sensor=sensor), belief), bp.plan(ld, belief)
    assert ours.success and builtin.success
    assert np.abs(ours.controls - builtin.controls).max() < 1e-4


def test_threads_plan_with_python_models_at_once(sc):
    mine = python_unicycle(sc)
    belief = sc.initial_belief(seed=0)
    results: list = [None] * 3

    def work(i):
        results[i] = bp.plan(mine, belief)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert all(r is not None and r.success for r in results)
    assert all(np.array_equal(r.controls, results[0].controls) for r in results)


# ---------------------------------------------------------------- errors


def raising(which, at=1, error: BaseException | None = None):
    def fail(name, n):
        if name == which and n >= at:
            raise ZeroDivisionError("division by zero") if error is None else error
        return None

    return fail


@pytest.mark.parametrize("at", [1, 7, 200, "last"])
def test_a_raising_step_is_a_value_error_naming_it(sc, at):
    if at == "last":
        # The plan's last call of step (counted on a plan that succeeds).
        counts: dict = {}
        assert bp.plan(python_unicycle(sc, counts=counts), sc.initial_belief(seed=0)).success
        at = counts["step"]
        assert at > 200
    mine = python_unicycle(sc, fail=raising("step", at))
    with pytest.raises(ValueError, match=r"^PythonDynamics\.step raised ZeroDivisionError: division by zero") as e:
        bp.plan(mine, sc.initial_belief(seed=0))
    assert isinstance(e.value.__cause__, ZeroDivisionError)


def test_wrong_shapes_and_nan_are_value_errors_naming_the_callable(sc):
    belief = sc.initial_belief(seed=0)

    def jac_shape(name, n):
        return (np.zeros((2, 3)), np.zeros((3, 2))) if name == "jacobians" else None

    with pytest.raises(ValueError, match=r"PythonDynamics\.jacobians returned A of shape \(2, 3\), expected \(3, 3\)"):
        bp.plan(python_unicycle(sc, fail=jac_shape), belief)

    def jac_nan(name, n):
        return (np.eye(3), np.full((3, 2), np.nan)) if name == "jacobians" and n > 40 else None

    with pytest.raises(ValueError, match=r"PythonDynamics\.jacobians returned NaN in B at index \(0, 0\)"):
        bp.plan(python_unicycle(sc, fail=jac_nan), belief)

    def not_a_pair(name, n):
        return np.eye(3) if name == "jacobians" else None

    with pytest.raises(ValueError, match=r"PythonDynamics\.jacobians returned a ndarray, expected a pair \(A, B\)"):
        bp.plan(python_unicycle(sc, fail=not_a_pair), belief)

    def step_none(name, n):
        return "no array" if name == "step" else None

    with pytest.raises(ValueError, match=r"PythonDynamics\.step returned a str that is not an array of numbers"):
        bp.plan(python_unicycle(sc, fail=step_none), belief)


def test_the_filter_and_the_true_system_raise_and_keep_their_state(sc):
    counts: dict = {}
    broken = {"on": False}

    def fail(name, n):
        if broken["on"] and name == "step":
            return np.zeros((3, 3))  # the wrong number of rows
        return None

    mine = python_unicycle(sc, counts=counts, fail=fail)
    b = sc.initial_belief(500, seed=0)
    pf, truth = bp.ParticleFilter(mine, seed=1), bp.TrueSystem(mine, seed=2)
    before, state = b.particles.copy(), truth.state.copy()
    broken["on"] = True
    with pytest.raises(ValueError, match=r"PythonDynamics\.step returned shape \(3, 3\), expected \(500, 3\)"):
        pf.predict(b, [0.5, 0.1])
    with pytest.raises(ValueError, match=r"PythonDynamics\.step returned shape \(3, 3\), expected \(1, 3\)"):
        truth.step([0.5, 0.1])
    assert np.array_equal(b.particles, before) and np.array_equal(truth.state, state)
    # Fixed, the same objects work again (the error is cleared before each call).
    broken["on"] = False
    pf.predict(b, [0.5, 0.1])
    truth.step([0.5, 0.1])
    assert not np.array_equal(b.particles, before)


def test_nan_from_observe_is_a_value_error_and_leaves_the_belief(sc):
    sensor = range_bearing(sc.sensor_spec.landmarks, fail=50)
    mine = sc.replace(sensor=sensor)
    b = sc.initial_belief(200, seed=0)
    pf = bp.ParticleFilter(mine, seed=1)
    before, weights = b.particles.copy(), b.weights.copy()
    z = np.array([2.5, 4.0, 1.0, 0.9])
    with pytest.raises(ValueError, match=r"^PythonSensor\.observe returned NaN at index 0"):
        pf.step(b, [0.5, 0.0], z)
    assert np.array_equal(b.particles, before) and np.array_equal(b.weights, weights)
    with pytest.raises(ValueError, match=r"PythonSensor\.observe returned NaN"):
        bp.TrueSystem(mine, seed=0).observe()
    with pytest.raises(ValueError, match=r"PythonSensor\.observe returned NaN"):
        sensor.observe(np.zeros(3))


def test_a_non_positive_definite_noise_covariance_is_named():
    s = bp.PythonSensor(2, 2, lambda x: x.copy(), lambda x: np.eye(2), lambda x: np.diag([1.0, -1.0]))
    with pytest.raises(
        ValueError, match=r"PythonSensor\.noise_covariance returned a matrix that is not positive definite"
    ):
        s.log_likelihood(np.zeros(2), np.zeros(2))


def test_keyboard_interrupt_in_a_callable_propagates(sc):
    mine = python_unicycle(sc, fail=raising("step", 3, KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        bp.plan(mine, sc.initial_belief(seed=0))


def test_constructors_check_their_arguments(sc):
    q = sc.process_noise
    ok = unicycle(sc.dt, q)
    assert ok.state_dim == 3
    with pytest.raises(TypeError, match=r"PythonDynamics\.step must be callable"):
        bp.PythonDynamics(3, 2, None, lambda x, u: None, q)
    with pytest.raises(ValueError, match=r"process_noise must have shape \(3, 3\), got \(2, 2\)"):
        bp.PythonDynamics(3, 2, lambda X, U: X, lambda x, u: None, np.eye(2))
    with pytest.raises(ValueError, match="positive semi-definite"):
        bp.PythonDynamics(3, 2, lambda X, U: X, lambda x, u: None, -np.eye(3))
    with pytest.raises(ValueError, match=r"angles must be distinct indices in 0\.\.2"):
        bp.PythonDynamics(3, 2, lambda X, U: X, lambda x, u: None, q, angles=[3])
    with pytest.raises(ValueError, match="control_dim must be >= 1"):
        bp.PythonDynamics(3, 0, lambda X, U: X, lambda x, u: None, q)
    f = lambda x: x  # noqa: E731
    with pytest.raises(ValueError, match=r"angles must be distinct indices in 0\.\.1"):
        bp.PythonSensor(3, 2, f, f, f, angles=[1, 1])
    with pytest.raises(TypeError, match=r"PythonSensor\.cost_weight must be callable"):
        bp.PythonSensor(3, 2, f, f, f, cost_weight=3.0)
    with pytest.raises(ValueError, match="x must have length 3"):
        ok.step(np.zeros(2), np.zeros(2))


# ---------------------------------------------------------------- Scenario.replace


def test_replace_checks_the_dimensions_and_keeps_the_rest(sc):
    walk = bp.PythonDynamics(2, 2, lambda X, U: X + U, lambda x, u: (np.eye(2), np.eye(2)), np.eye(2))
    with pytest.raises(ScenarioError, match="the dynamics' state_dim is 2, the scenario's is 3"):
        sc.replace(dynamics=walk)
    narrow = bp.PythonDynamics(3, 1, lambda X, U: X, lambda x, u: (np.eye(3), np.zeros((3, 1))), np.eye(3))
    with pytest.raises(ScenarioError, match="the dynamics' control_dim is 1, the scenario's is 2"):
        sc.replace(dynamics=narrow)
    flat = bp.PythonSensor(2, 2, lambda x: x, lambda x: np.eye(2), lambda x: np.eye(2))
    with pytest.raises(ScenarioError, match="the sensor's state_dim is 2, the scenario's is 3"):
        sc.replace(sensor=flat)
    with pytest.raises(ScenarioError, match="dynamics must be one of beliefplan's models"):
        sc.replace(dynamics=object())
    mine = python_unicycle(sc)
    assert mine.horizon == sc.horizon and np.array_equal(mine.goal, sc.goal)
    assert np.array_equal(mine.control_lower, sc.control_lower) and mine.problem.goal_indices == [0, 1]
    assert np.array_equal(mine.process_noise, sc.process_noise) and mine.dynamics_spec.kind == "python"
    # Replacing a replaced scenario's other model keeps the first replacement.
    both = mine.replace(sensor=range_bearing(sc.sensor_spec.landmarks))
    assert both.dynamics is mine.dynamics and both.sensor_spec.kind == "python"
    # A built-in model goes in too, described as from a scenario file.
    back = mine.replace(dynamics=sc.dynamics)
    assert back.dynamics_spec.kind == "unicycle" and back.dt == sc.dt
    ld = bp.load_scenario("light-dark")
    same = ld.replace(dynamics=ld.dynamics)
    assert np.array_equal(same.dynamics_spec.b, ld.dynamics_spec.b)


def test_replace_keeps_the_obstacles():
    walls = bp.load_scenario("unicycle-two-walls")
    mine = walls.replace(dynamics=unicycle(walls.dt, walls.process_noise))
    assert mine.problem.has_penalty and len(mine.obstacles) == 2
    belief = walls.initial_belief(seed=1)
    ours, builtin = bp.plan(mine, belief), bp.plan(walls, belief)
    assert ours.success and ours.collision_free
    assert np.abs(ours.controls - builtin.controls).max() <= 1e-6


def test_a_replaced_scenario_does_not_pickle_and_evaluate_refuses_it(sc):
    mine = python_unicycle(sc)
    with pytest.raises(TypeError, match="cannot be pickled or deep-copied"):
        pickle.dumps(mine)
    with pytest.raises(TypeError, match="cannot be pickled or deep-copied"):
        copy.deepcopy(mine)
    shallow = copy.copy(mine)
    assert shallow.dynamics is mine.dynamics
    with pytest.raises(ValueError, match=r"Scenario\.replace"):
        bp.evaluate(mine, runs=1)
    pickle.loads(pickle.dumps(sc))  # the original still pickles


def test_a_vectorized_sensor_weighs_a_block_in_one_call_and_plans_as_the_per_state_one(sc):
    lm = [[2.5, 2.0], [4.0, 2.5]]
    calls: dict = {}
    vec = sc.replace(sensor=vectorized_range_bearing(lm, calls=calls))
    per_state = sc.replace(sensor=range_bearing(lm))
    assert vec.sensor.vectorized and not per_state.sensor.vectorized and "vectorized=True" in repr(vec.sensor)
    x = np.array([0.3, -0.2, 2.9])
    for name in ("observe", "jacobian", "noise_covariance", "cost_weight", "information_weight"):
        assert np.allclose(getattr(vec.sensor, name)(x), getattr(per_state.sensor, name)(x), rtol=1e-14, atol=1e-14), (
            name
        )
    # The filter: one call of observe and one of noise_covariance for the 3000 particles.
    b_vec, b_per = sc.initial_belief(3000, seed=2), sc.initial_belief(3000, seed=2)
    pf_vec, pf_per = bp.ParticleFilter(vec, seed=3), bp.ParticleFilter(per_state, seed=3)
    z = np.array([3.2, 4.3, 0.9, 0.8])
    calls.clear()
    pf_vec.step(b_vec, np.array([0.5, 0.1]), z)
    assert calls["observe"] == (1, 3000) and calls["noise_covariance"] == (1, 3000), calls
    pf_per.step(b_per, np.array([0.5, 0.1]), z)
    assert np.abs(b_vec.particles - b_per.particles).max() < 1e-12
    # The planner: W at a stage's 13 difference points in one call of each.
    belief = sc.initial_belief(1000, seed=0)
    calls.clear()
    ours, theirs = bp.plan(vec, belief), bp.plan(per_state, belief)
    assert ours.status == theirs.status == "solved"
    assert np.abs(ours.controls - theirs.controls).max() < 1e-9
    n, states = calls["jacobian"]
    assert states > 13 * n / 2 and n < states / 6, calls


def test_a_vectorized_sensor_of_the_wrong_shape_is_an_error_naming_it(sc):
    def observe(X):
        return np.zeros(4)  # one row, not (M, 4)

    bad = bp.PythonSensor(
        3, 4, observe, lambda X: np.zeros((len(X), 4, 3)), lambda X: np.tile(np.eye(4), (len(X), 1, 1)), vectorized=True
    )
    with pytest.raises(ValueError, match=r"PythonSensor.observe returned shape \(4,\), expected \(1, 4\)"):
        bad.observe(np.zeros(3))
    pf = bp.ParticleFilter(sc.replace(sensor=bad), seed=0)
    with pytest.raises(ValueError, match=r"PythonSensor.observe returned shape \(4,\), expected \(1000, 4\)"):
        pf.update(sc.initial_belief(1000, seed=0), np.zeros(4))
