"""API edges (issue 13 item 10): every bad argument a clear ValueError naming
it, the valid extremes accepted."""

from __future__ import annotations

import numpy as np
import pytest

import beliefplan as bp


@pytest.mark.parametrize("field", ["max_iterations", "tol_stationarity", "time_limit"])
def test_a_bool_is_not_a_number_in_the_settings(field):
    with pytest.raises(ValueError, match=f"SqpSettings.{field} = True: a number is needed, not a bool"):
        bp.SqpSettings(**{field: True})
    assert bp.SqpSettings(exact_curvature=False).exact_curvature is False


@pytest.mark.parametrize("k", [0, 2**64, 10**7])
def test_a_horizon_out_of_range_is_named(k):
    sc = bp.load_scenario("light-dark")
    b = sc.initial_belief(50, seed=0)
    with pytest.raises(ValueError, match=r"horizon must be an integer in 1\.\.1000000"):
        bp.plan(sc, b, k)
    with pytest.raises(ValueError, match=r"horizon must be an integer in 1\.\.1000000"):
        bp.run(sc, horizon=k, max_steps=1)


def test_particles_none_or_complex_are_named():
    with pytest.raises(ValueError, match="particles must be an array, got None"):
        bp.ParticleBelief(None)
    with pytest.raises(ValueError, match="particles must be real"):
        bp.ParticleBelief(np.ones((3, 2)) * (1 + 1j))


def test_weights_near_the_largest_float_are_valid():
    b = bp.ParticleBelief(np.arange(6.0).reshape(3, 2), weights=[1e308, 1e308, 0.5e308])
    np.testing.assert_allclose(b.weights, [0.4, 0.4, 0.2], rtol=1e-14)


def test_the_largest_seed_runs_and_the_next_is_named():
    r = bp.run("light-dark", seed=2**64 - 1, max_steps=2, n_particles=100)
    assert r.steps == 2
    with pytest.raises(ValueError, match=r"seed must be an integer in 0\.\.2\*\*64 - 1"):
        bp.run("light-dark", seed=2**64, max_steps=2)
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got -1"):
        bp.evaluate("light-dark", runs=1, seed=-1)


def test_non_contiguous_arrays_are_accepted():
    sc = bp.load_scenario("light-dark")
    b = sc.initial_belief(200, seed=0)
    goal = np.array([0.0, 9.0, 0.0, 9.0])[::2]
    assert b.goal_probability(goal, 0.5) == b.goal_probability(np.array([0.0, 0.0]), 0.5)
    truth = bp.TrueSystem(sc, 0)
    u = np.array([0.1, 7.0, 0.2, 7.0])[::2]
    assert truth.step(u).shape == (2,)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_to_the_models_is_an_error(bad):
    sc = bp.load_scenario("light-dark-obstacle")
    x = np.array([1.0, bad])
    with pytest.raises(ValueError, match="x must be finite"):
        sc.sensor.information_weight(x)
    with pytest.raises(ValueError, match="x must be finite"):
        sc.sensor.noise_covariance(x)
    with pytest.raises(ValueError, match="x must be finite"):
        sc.dynamics.step(x, np.zeros(2))
    with pytest.raises(ValueError, match="u must be finite"):
        sc.dynamics.step(np.zeros(2), x)
    with pytest.raises(ValueError, match="x must be finite"):
        sc.penalty.value(x)
    with pytest.raises(ValueError, match=r"points must be finite, got .* at row 1, column 1"):
        sc.penalty.values(np.array([[0.0, 0.0], [1.0, bad]]))
