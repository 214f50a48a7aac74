"""ParticleBelief: construction, moments against NumPy, MAP, and bad input."""

import numpy as np
import pytest

from beliefplan import ParticleBelief


@pytest.fixture
def weighted():
    rng = np.random.default_rng(12345)
    particles = rng.normal(size=(200, 2)) * [1.0, 0.5] + [0.3, -0.2]
    raw = rng.uniform(0.1, 5.0, size=200)
    return particles, raw


def two_mode_particles(seed=7, n=2000):
    """Modes at (-3, 0) (weight 0.6) and (3, 1) (weight 0.4), std 0.3."""
    rng = np.random.default_rng(seed)
    n1 = int(0.6 * n)
    a = rng.normal(loc=(-3.0, 0.0), scale=0.3, size=(n1, 2))
    b = rng.normal(loc=(3.0, 1.0), scale=0.3, size=(n - n1, 2))
    return np.vstack([a, b])


# ------------------------------------------------------------ construction


def test_weights_are_normalised(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    assert b.n_particles == 200
    assert len(b) == 200
    assert b.dim == 2
    np.testing.assert_allclose(b.weights.sum(), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.weights, raw / raw.sum(), rtol=1e-12)
    np.testing.assert_array_equal(b.particles, particles)


def test_log_weights_consistent_with_weights(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    lw = b.log_weights
    np.testing.assert_allclose(np.exp(lw), b.weights, rtol=1e-12)
    # Normalised: log-sum-exp is 0.
    m = lw.max()
    assert abs(m + np.log(np.exp(lw - m).sum())) < 1e-12


def test_from_log_weights_with_offset(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, log_weights=np.log(raw) + 1234.5)
    np.testing.assert_allclose(b.weights, raw / raw.sum(), rtol=1e-10)
    # -inf log-weight is a zero weight.
    lw = np.log(raw)
    lw[0] = -np.inf
    b0 = ParticleBelief(particles, log_weights=lw)
    assert b0.weights[0] == 0.0
    np.testing.assert_allclose(b0.weights.sum(), 1.0, atol=1e-12)


def test_equal_weights_by_default(weighted):
    particles, _ = weighted
    b = ParticleBelief(particles)
    np.testing.assert_allclose(b.weights, np.full(200, 1 / 200), rtol=1e-12)
    np.testing.assert_allclose(b.effective_sample_size(), 200.0, rtol=1e-10)


def test_accepts_lists_and_int_arrays():
    b = ParticleBelief([[0, 0], [2, 4]], [1, 3])
    np.testing.assert_allclose(b.weights, [0.25, 0.75])
    np.testing.assert_allclose(b.mean(), [1.5, 3.0])


def test_particles_property_is_a_read_only_copy(weighted):
    particles, _ = weighted
    b = ParticleBelief(particles)
    p = b.particles
    with pytest.raises(ValueError, match="read-only"):
        p[0, 0] = 1e6
    q = p.copy()
    q[0, 0] = 1e6
    assert b.particles[0, 0] == particles[0, 0]


# ------------------------------------------------------------ moments


def test_mean_matches_numpy(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    np.testing.assert_allclose(b.mean(), np.average(particles, axis=0, weights=raw), rtol=1e-12, atol=1e-14)


def test_covariance_matches_numpy(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    expected = np.cov(particles.T, aweights=raw, bias=True)
    c = b.covariance()
    assert c.shape == (2, 2)
    np.testing.assert_allclose(c, expected, rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(c, c.T)


def test_scatter_about_matches_numpy(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    w = raw / raw.sum()
    for point in ([0.0, 0.0], [1.5, -2.0], b.mean()):
        d = particles - np.asarray(point)
        expected = np.einsum("i,ij,ik->jk", w, d, d)
        np.testing.assert_allclose(b.scatter_about(point), expected, rtol=1e-10, atol=1e-14)
    # About the mean the scatter is the covariance.
    np.testing.assert_allclose(b.scatter_about(b.mean()), b.covariance(), rtol=1e-12, atol=1e-14)


def test_scatter_about_wrong_length(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    with pytest.raises(ValueError, match=r"shape|length"):
        b.scatter_about([0.0, 0.0, 0.0])


def test_effective_sample_size(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    w = raw / raw.sum()
    np.testing.assert_allclose(b.effective_sample_size(), 1.0 / np.sum(w**2), rtol=1e-12)
    assert 1.0 <= b.effective_sample_size() <= 200.0


def test_goal_probability_matches_numpy_count(weighted):
    particles, raw = weighted
    b = ParticleBelief(particles, raw)
    w = raw / raw.sum()
    goal = np.array([0.2, -0.1])
    for r in (0.3, 0.8, 1.5):
        inside = np.sum((particles - goal) ** 2, axis=1) < r * r
        np.testing.assert_allclose(b.goal_probability(goal, r), w[inside].sum(), rtol=1e-12, atol=1e-15)


def test_goal_probability_is_strict():
    # Two particles exactly on the circle (distance 0.5, exactly representable), one inside.
    b = ParticleBelief([[0.5, 0.0], [0.0, -0.5], [0.1, 0.1]], [0.25, 0.25, 0.5])
    np.testing.assert_allclose(b.goal_probability([0.0, 0.0], 0.5), 0.5, rtol=1e-14)
    np.testing.assert_allclose(b.goal_probability([0.0, 0.0], 0.5000001), 1.0, rtol=1e-14)


def test_goal_probability_bad_radius(weighted):
    particles, _ = weighted
    b = ParticleBelief(particles)
    for r in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="radius"):
            b.goal_probability([0.0, 0.0], r)


# ------------------------------------------------------------ MAP


def test_map_of_two_mode_mixture_is_heavier_mode():
    particles = two_mode_particles()
    b = ParticleBelief(particles)
    mean = b.mean()
    # The mean is between the modes, far from both.
    np.testing.assert_allclose(mean, [-0.6, 0.4], atol=0.1)
    m = b.map_estimate()
    assert m.shape == (2,)
    assert np.linalg.norm(m - np.array([-3.0, 0.0])) < 0.3, m
    assert np.linalg.norm(m - mean) > 2.0, (m, mean)
    # Reweighting so the other mode is heavier moves the MAP there.
    w = np.where(particles[:, 0] > 0, 3.0, 1.0)
    m2 = ParticleBelief(particles, w).map_estimate()
    assert np.linalg.norm(m2 - np.array([3.0, 1.0])) < 0.3, m2


def test_map_is_deterministic():
    particles = two_mode_particles()
    b = ParticleBelief(particles)
    m1 = b.map_estimate()
    m2 = b.map_estimate()
    m3 = ParticleBelief(particles.copy()).map_estimate()
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(m1, m3)


def test_map_of_single_particle():
    b = ParticleBelief([[1.25, -0.5]])
    np.testing.assert_allclose(b.map_estimate(), [1.25, -0.5], atol=1e-12)


def test_repr_mentions_size():
    b = ParticleBelief(two_mode_particles(n=100))
    r = repr(b)
    assert "ParticleBelief" in r and "n_particles=100" in r


# ------------------------------------------------------------ bad input


@pytest.mark.parametrize("particles", [np.zeros(5), np.zeros((2, 3, 2))])
def test_wrong_ndim(particles):
    with pytest.raises(ValueError, match="shape"):
        ParticleBelief(particles)


def test_weights_wrong_ndim():
    with pytest.raises(ValueError, match="shape"):
        ParticleBelief(np.zeros((3, 2)), np.ones((3, 1)))


@pytest.mark.parametrize("n_weights", [2, 4])
def test_wrong_weight_length(n_weights):
    with pytest.raises(ValueError, match=r"shape|length"):
        ParticleBelief(np.zeros((3, 2)), np.ones(n_weights))


def test_wrong_log_weight_length():
    with pytest.raises(ValueError, match=r"shape|length"):
        ParticleBelief(np.zeros((3, 2)), log_weights=np.zeros(5))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_particle(bad):
    p = np.zeros((4, 2))
    p[2, 1] = bad
    with pytest.raises(ValueError, match=r"non-finite|NaN"):
        ParticleBelief(p)


def test_nan_weight():
    with pytest.raises(ValueError, match=r"non-finite|NaN"):
        ParticleBelief(np.zeros((3, 2)), [1.0, np.nan, 1.0])


def test_nan_log_weight():
    with pytest.raises(ValueError, match=r"non-finite|NaN"):
        ParticleBelief(np.zeros((3, 2)), log_weights=[0.0, np.nan, 0.0])


def test_negative_weight():
    with pytest.raises(ValueError, match="negative"):
        ParticleBelief(np.zeros((3, 2)), [1.0, -0.5, 1.0])


def test_all_zero_weights():
    with pytest.raises(ValueError, match="sum to zero"):
        ParticleBelief(np.zeros((3, 2)), np.zeros(3))


def test_all_minus_inf_log_weights():
    with pytest.raises(ValueError, match="sum to zero"):
        ParticleBelief(np.zeros((3, 2)), log_weights=np.full(3, -np.inf))


def test_empty_particles():
    with pytest.raises(ValueError, match="empty"):
        ParticleBelief(np.zeros((0, 2)))


def test_weights_and_log_weights():
    with pytest.raises(ValueError, match="both"):
        ParticleBelief(np.zeros((3, 2)), np.ones(3), log_weights=np.zeros(3))


def test_non_numeric():
    with pytest.raises(ValueError, match="numeric"):
        ParticleBelief([["a", "b"]])
