"""Property-based tests (hypothesis) of the belief, cost and plan invariants
(issue 13): weight scale and particle order do not change what the belief
says; the fast cost is the literal per-particle sum and its gradient the
finite differences; a solved plan keeps its constraints."""

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import beliefplan as bp  # noqa: E402

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SCENARIOS = ["light-dark", "two-walls", "unicycle-landmarks"]


@st.composite
def beliefs(draw, dim: int = 2, min_particles: int = 3, max_particles: int = 60):
    """A particle set around a random centre, with random positive weights."""
    n = draw(st.integers(min_particles, max_particles))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-1.0, 3.0, dim)
    spread = draw(st.floats(0.01, 1.0))
    p = centre + spread * rng.standard_normal((n, dim))
    w = rng.uniform(0.05, 1.0, n)
    return p, w, rng


@SETTINGS
@given(beliefs(), st.floats(1e-6, 1e6))
def test_weight_scale_does_not_change_the_belief(b, scale):
    p, w, _ = b
    a, c = bp.ParticleBelief(p, w), bp.ParticleBelief(p, w * scale)
    np.testing.assert_allclose(a.weights, c.weights, rtol=1e-12)
    np.testing.assert_allclose(a.covariance(), c.covariance(), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(a.map_estimate(), c.map_estimate(), rtol=1e-9, atol=1e-12)
    assert a.effective_sample_size() == pytest.approx(c.effective_sample_size(), rel=1e-12)


@SETTINGS
@given(beliefs(), st.floats(0.05, 2.0))
def test_particle_order_does_not_change_moments_or_goal_probability(b, radius):
    p, w, rng = b
    perm = rng.permutation(len(p))
    a, c = bp.ParticleBelief(p, w), bp.ParticleBelief(p[perm], w[perm])
    np.testing.assert_allclose(a.mean(), c.mean(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.covariance(), c.covariance(), rtol=1e-9, atol=1e-12)
    goal = p.mean(axis=0)
    assert a.goal_probability(goal, radius) == pytest.approx(c.goal_probability(goal, radius), abs=1e-12)


@settings(max_examples=20, deadline=None)
@given(beliefs(min_particles=1, max_particles=6000))
def test_particle_order_does_not_change_the_map(b):
    # Both estimators depend on the set only, at every N: the grid (the
    # default) sums every particle in fixed point; the sampled one walks them
    # sorted by their coordinates (issue 14).
    p, w, rng = b
    perm = rng.permutation(len(p))
    a, c = bp.ParticleBelief(p, w), bp.ParticleBelief(p[perm], w[perm])
    for grid in (True, False):
        np.testing.assert_allclose(a.map_estimate(grid=grid), c.map_estimate(grid=grid), atol=1e-9)


def _found_belief(trial: int):
    """A belief of the searches that found the sampled estimator's order
    dependence (2026-12-24): 2-D drawn as `beliefs()` draws them (trial 2619),
    or a 1- to 5-D mixture (trials 10**6 + t)."""
    r = np.random.default_rng(trial)
    if trial < 10**6:
        n, seed, spread = int(r.integers(1, 6001)), int(r.integers(0, 2**32 - 1)), float(r.uniform(0.01, 1.0))
        rng = np.random.default_rng(seed)
        p = rng.uniform(-1.0, 3.0, 2) + spread * rng.standard_normal((n, 2))
    else:
        d, n, spread = int(r.integers(1, 6)), int(r.integers(2, 6001)), float(r.uniform(0.01, 1.0))
        rng = np.random.default_rng(trial - 10**6)
        centres = rng.uniform(-1.0, 3.0, (int(r.integers(1, 4)), d))
        p = centres[rng.integers(0, len(centres), n)] + spread * rng.standard_normal((n, d))
    w = rng.uniform(0.05, 1.0, n)
    return p, w, rng.permutation(n)


@pytest.mark.parametrize("trial", [2619, 10**6 + 1391])
def test_the_sampled_estimator_is_order_independent_on_the_found_cases(trial):
    # On these beliefs a stretched mean-shift step tied with the density it
    # left to the last bit (a flat stretch), and the particles' order decided
    # the tie: the ascent went on to another hill (the MAP moved 0.19 and
    # 0.42). A stretched step must now beat round-off.
    p, w, perm = _found_belief(trial)
    a, c = bp.ParticleBelief(p, w), bp.ParticleBelief(p[perm], w[perm])
    np.testing.assert_allclose(a.map_estimate(grid=False), c.map_estimate(grid=False), atol=1e-9)


def _controls(sc, rng, k):
    lo = -0.4 if sc.control_lower is None else np.maximum(sc.control_lower, -0.4)
    hi = 0.4 if sc.control_upper is None else np.minimum(sc.control_upper, 0.4)
    return rng.uniform(lo, hi, (k, sc.control_dim))


@SETTINGS
@given(st.sampled_from(SCENARIOS), st.integers(0, 2**32 - 1), st.integers(2, 12))
def test_fast_cost_is_the_per_particle_sum_and_its_gradient_the_differences(name, seed, k):
    sc = bp.load_scenario(name)
    rng = np.random.default_rng(seed)
    b = sc.initial_belief(200, seed=seed % 1000)
    u = _controls(sc, rng, k)
    cost, grad = bp.evaluate_cost(sc, b, u)
    ref, ref_grad = bp.evaluate_cost(sc, b, u, reference=True)
    assert np.isfinite(cost)
    assert cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-7, atol=1e-9 * max(1.0, abs(cost)))
    # central differences along a random direction, the spread's nominal held at u
    d = rng.standard_normal(u.shape)
    h = 1e-6

    def at(v):
        return bp.evaluate_cost(sc, b, v, nominal=u)[0]

    fd = (at(u + h * d) - at(u - h * d)) / (2 * h)
    assert float(np.sum(grad * d)) == pytest.approx(fd, rel=1e-4, abs=1e-6 * max(1.0, abs(cost)))
    if sc.dynamics_spec.kind == "linear" and not sc.obstacles:  # the nominal does not matter
        assert bp.evaluate_cost(sc, b, u + h * d)[0] == pytest.approx(at(u + h * d), rel=1e-13)


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.floats(0.6, 4.0), st.integers(8, 30))
def test_a_solved_plan_keeps_its_constraints(seed, u_max, k):
    sc = bp.load_scenario("light-dark")
    rng = np.random.default_rng(seed)
    goal = rng.uniform(-1.0, 1.0, 2)
    b = sc.initial_belief(300, seed=seed % 1000)
    distance = np.linalg.norm(sc.map_estimate(b) - goal)
    if distance >= 0.95 * u_max * k:
        with pytest.raises(ValueError, match="unreachable"):
            bp.plan(sc.replace(u_max=u_max, goal=goal), b, k)
        return
    r = bp.plan(sc.replace(u_max=u_max, goal=goal), b, k)
    assert r.status in ("solved", "max_iterations", "line_search_failed")
    assert np.all(np.isfinite(r.controls)) and np.all(np.isfinite(r.states))
    if r.success:
        assert np.linalg.norm(r.controls, axis=1).max() <= u_max * (1 + 1e-6)
        np.testing.assert_allclose(r.states[-1], goal, atol=1e-6)
        cost, _ = bp.evaluate_cost(sc.replace(u_max=u_max, goal=goal), b, r.controls)
        assert cost == pytest.approx(r.cost, rel=1e-8)
