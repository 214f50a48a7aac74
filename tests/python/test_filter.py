"""ParticleFilter and TrueSystem: the Kalman filter in the linear-Gaussian case,
seeding, the ESS rule, the resampling schemes, bad input and the simulator's
noise statistics."""

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import ParticleBelief, ParticleFilter, TrueSystem

SCHEMES = ("systematic", "stratified", "residual", "multinomial")


@pytest.fixture(scope="module")
def sc():
    return bp.load_scenario("light-dark")


def ld_loglik(x, z, gain=2.0):
    """The light-dark log-likelihood (up to the Gaussian constant), 2-D:
    -|z - x|^2 / (2 s) - log s, s = 1 / (1 + gain max(x1, 0))."""
    x = np.atleast_2d(x)
    s = 1.0 / (1.0 + gain * np.maximum(x[:, 0], 0.0))
    return -0.5 * np.sum((np.asarray(z) - x) ** 2, axis=1) / s - np.log(s)


def posterior_weights(particles, weights, z):
    lw = np.log(weights) + ld_loglik(particles, z)
    m = lw.max()
    w = np.exp(lw - m)
    return w / w.sum(), m + np.log(np.exp(lw - m).sum())


def mild_belief(n=2000, seed=3):
    """A belief in the light with non-uniform weights."""
    rng = np.random.default_rng(seed)
    particles = rng.normal(loc=(1.9, 0.25), scale=0.25, size=(n, 2))
    weights = rng.uniform(0.5, 1.5, size=n)
    return ParticleBelief(particles, weights)


# ------------------------------------------------------- Kalman (Gaussian case)


def test_gaussian_case_matches_the_kalman_filter(tmp_path):
    path = tmp_path / "kalman.toml"
    path.write_text(
        'extends = "light-dark"\n'
        'name = "light-dark-kalman"\n'
        "[dynamics]\n"
        "process_noise = 0.04\n"
        "[sensor]\n"
        "gain = 2.0\n"
        "offset = 0.0\n"
    )
    sc = bp.load_scenario(path)
    assert sc.name == "light-dark-kalman"

    m0 = np.array([-3.0, 0.2])
    p0 = np.array([[0.09, 0.03], [0.03, 0.16]])
    u = np.array([0.2, -0.1])
    z = np.array([-2.4, 0.5])
    rng = np.random.default_rng(2024)
    belief = ParticleBelief(rng.multivariate_normal(m0, p0, size=200_000))
    pf = ParticleFilter(sc, seed=13)

    pf.predict(belief, u)
    # The premise: every particle is in the dark, where R = I exactly.
    assert np.all(belief.particles[:, 0] < 0)
    report = pf.update(belief, z)

    q, r = 0.04 * np.eye(2), np.eye(2)
    mp = m0 + u
    pp = p0 + q
    s = pp + r
    k = pp @ np.linalg.inv(s)
    m = mp + k @ (z - mp)
    p = (np.eye(2) - k) @ pp

    np.testing.assert_allclose(belief.mean(), m, atol=0.005)
    np.testing.assert_allclose(belief.covariance(), p, atol=0.003)  # the update shrinks P by ~0.015
    # The evidence log p(z) = log N(z; mp, S); the filter omits the 2-D Gaussian constant -log(2 pi).
    resid = z - mp
    log_pz = -0.5 * resid @ np.linalg.solve(s, resid) - 0.5 * np.log(np.linalg.det(s)) - np.log(2 * np.pi)
    assert report["log_evidence"] == pytest.approx(log_pz + np.log(2 * np.pi), abs=0.01)
    assert 0 < report["ess_fraction"] <= 1


def test_predict_is_the_motion_model(sc):
    """x <- x + u + w with Var w = 1e-4 (light-dark: A = B = G = I)."""
    rng = np.random.default_rng(0)
    x0 = rng.normal(size=(50_000, 2))
    belief = ParticleBelief(x0)
    w_before = belief.weights
    ParticleFilter(sc, seed=1).predict(belief, [0.5, -0.25])
    d = belief.particles - x0 - [0.5, -0.25]
    np.testing.assert_allclose(d.mean(axis=0), 0, atol=3e-4)
    np.testing.assert_allclose(d.var(axis=0), 1e-4, rtol=0.03)
    np.testing.assert_array_equal(belief.weights, w_before)  # predict does not touch the weights


# ---------------------------------------------------------------- seeding


def _filtered(sc, seed, n=3000, **kw):
    b = sc.initial_belief(n, seed=1)
    pf = ParticleFilter(sc, seed=seed, ess_threshold=1.0, **kw)  # resampling every update: its RNG is used too
    pf.predict(b, [0.1, -0.1])
    pf.update(b, [1.9, 0.2])
    pf.step(b, [0.2, 0.0], [2.1, 0.25])
    return b


def test_same_seed_same_particles_and_weights(sc):
    a, b = _filtered(sc, 7), _filtered(sc, 7)
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.weights, b.weights)
    c = _filtered(sc, 8)
    assert not np.array_equal(a.particles, c.particles)


def test_same_seed_same_result_with_any_thread_count(sc):
    """The core filter: serial (threshold above N) and parallel (threshold 1) give the same particles."""

    def go(parallel_threshold):
        b = sc.initial_belief(30_000, seed=2)
        f = bp._core.ParticleFilter(sc.dynamics, sc.sensor, 5, 0.5, "systematic", 0.0, parallel_threshold)
        for t in range(3):
            f.step(b._core, np.array([0.1, -0.1]), np.array([1.9 + 0.1 * t, 0.2]))
        return b

    serial, parallel = go(10**9), go(1)
    np.testing.assert_array_equal(serial.particles, parallel.particles)
    np.testing.assert_array_equal(serial.weights, parallel.weights)


# ------------------------------------------------------------- ESS threshold


def test_threshold_one_resamples_every_update(sc):
    b = mild_belief()
    pf = ParticleFilter(sc, seed=1, ess_threshold=1.0)
    for z in ([1.9, 0.25], [2.0, 0.2], [1.95, 0.3]):
        rep = pf.update(b, z)
        assert rep["resampled"] is True
        np.testing.assert_allclose(b.weights, 1.0 / b.n_particles, rtol=1e-12)
        assert b.n_particles == 2000


def test_tiny_threshold_does_not_resample_and_weights_are_bayes(sc):
    b = mild_belief()
    x, w = b.particles, b.weights
    z = [1.9, 0.25]
    rep = ParticleFilter(sc, seed=1, ess_threshold=1e-9).update(b, z)
    assert set(rep) >= {"ess_fraction", "resampled", "log_evidence"}
    assert rep["resampled"] is False
    np.testing.assert_array_equal(b.particles, x)
    w_post, log_ev = posterior_weights(x, w, z)
    np.testing.assert_allclose(b.weights, w_post, rtol=1e-9, atol=1e-15)
    assert rep["ess_fraction"] == pytest.approx(1.0 / np.sum(w_post**2) / len(w_post), rel=1e-9)
    assert 0 < rep["ess_fraction"] <= 1
    assert rep["log_evidence"] == pytest.approx(log_ev, rel=1e-9, abs=1e-9)


def test_default_threshold_resamples_only_on_a_collapse(sc):
    b = mild_belief()
    pf = ParticleFilter(sc, seed=1)  # ess_threshold 0.5
    rep = pf.update(b, [1.9, 0.25])  # vague: the ESS stays high
    assert rep["ess_fraction"] > 0.5 and rep["resampled"] is False
    assert not np.allclose(b.weights, 1.0 / b.n_particles)
    # Many sharp-ish observations far from most particles collapse it.
    b2 = mild_belief()
    rep2 = pf.update(b2, [2.6, -0.4])
    assert rep2["ess_fraction"] < 0.5 and rep2["resampled"] is True
    np.testing.assert_allclose(b2.weights, 1.0 / b2.n_particles, rtol=1e-12)


# --------------------------------------------------------- resampling schemes


@pytest.mark.parametrize("scheme", SCHEMES)
def test_every_scheme_resamples_to_copies_of_particles(sc, scheme):
    b = mild_belief(500)
    before = b.particles
    rep = ParticleFilter(sc, seed=4, ess_threshold=1.0, scheme=scheme).update(b, [1.9, 0.25])
    assert rep["resampled"]
    assert b.n_particles == 500
    np.testing.assert_allclose(b.weights, 1 / 500, rtol=1e-12)
    # Without roughening every new particle is one of the old ones.
    rows = {tuple(p) for p in before}
    assert all(tuple(p) in rows for p in b.particles)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_roughening_breaks_duplicates(sc, scheme):
    b = mild_belief(1000)
    pf = ParticleFilter(sc, seed=4, ess_threshold=1.0, scheme=scheme, roughening=0.2)
    pf.update(b, [2.3, 0.0])
    assert len(np.unique(b.particles[:, 0])) > 990
    b0 = mild_belief(1000)
    ParticleFilter(sc, seed=4, ess_threshold=1.0, scheme=scheme).update(b0, [2.3, 0.0])
    assert len(np.unique(b0.particles[:, 0])) < 900  # the same update without roughening duplicates


@pytest.mark.parametrize("scheme", SCHEMES)
def test_resampling_is_unbiased(sc, scheme):
    """E[count_i] = N w_i, w_i the Bayes posterior weights computed in NumPy."""
    states = np.array([[0.5, 0.0], [1.0, 0.3], [1.5, -0.2], [2.0, 0.2]])
    prior = np.array([0.1, 0.2, 0.3, 0.4])
    z = [1.2, 0.1]
    w_post, _ = posterior_weights(states, prior, z)
    assert w_post.min() > 0.06  # the test's premise: no negligible weight
    n, reps = 4, 3000
    pf = ParticleFilter(sc, seed=123, ess_threshold=1.0, scheme=scheme)
    counts = np.zeros(4)
    for _ in range(reps):
        b = ParticleBelief(states, prior)
        assert pf.update(b, z)["resampled"]
        p = b.particles
        idx = np.argmin(((p[:, None, :] - states[None, :, :]) ** 2).sum(-1), axis=1)
        np.testing.assert_array_equal(p, states[idx])
        c = np.bincount(idx, minlength=4)
        if scheme == "systematic":  # low variance: floor(N w) or ceil(N w) copies
            assert np.all((c >= np.floor(n * w_post)) & (c <= np.ceil(n * w_post)))
        elif scheme == "residual":  # at least floor(N w) copies
            assert np.all(c >= np.floor(n * w_post))
        counts += c
    mean = counts / reps
    np.testing.assert_allclose(mean, n * w_post, atol=0.08)  # ~5 sigma for multinomial


def test_bad_settings_are_value_errors(sc):
    with pytest.raises(ValueError, match="scheme"):
        ParticleFilter(sc, scheme="bootstrap")
    for t in (0.0, 1.5, -0.1, float("nan")):
        with pytest.raises(ValueError, match="ess_threshold"):
            ParticleFilter(sc, ess_threshold=t)
    for r in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="roughening"):
            ParticleFilter(sc, roughening=r)
    ParticleFilter(sc, ess_threshold=1.0, roughening=0.0)  # the edges are allowed


# ---------------------------------------------------------------- bad input


def _assert_same(b, particles, weights):
    np.testing.assert_array_equal(b.particles, particles)
    np.testing.assert_array_equal(b.weights, weights)


def test_bad_input_is_value_error_and_leaves_the_belief(sc):
    b = mild_belief(300)
    x, w = b.particles, b.weights
    pf = ParticleFilter(sc, seed=1)
    bad_updates = ([1.0], [1.0, 2.0, 3.0], [np.nan, 0.0], [np.inf, 0.0], [[1.0, 2.0]], "ab")
    for z in bad_updates:
        with pytest.raises(ValueError):
            pf.update(b, z)
        _assert_same(b, x, w)
    for u in ([0.1], [0.1, 0.2, 0.3], [np.nan, 0.0], [0.0, -np.inf]):
        with pytest.raises(ValueError):
            pf.predict(b, u)
        _assert_same(b, x, w)
        with pytest.raises(ValueError):
            pf.step(b, u, [1.9, 0.25])
        _assert_same(b, x, w)
    # A good control with a bad observation: step undoes the prediction.
    for z in ([np.nan, 0.0], [1.0]):
        with pytest.raises(ValueError):
            pf.step(b, [0.3, 0.3], z)
        _assert_same(b, x, w)
    with pytest.raises(ValueError):
        pf.update(x, [1.9, 0.25])  # not a ParticleBelief
    with pytest.raises(ValueError):
        pf.update(ParticleBelief(np.zeros((5, 3))), [0.0, 0.0])  # wrong dimension


def test_depletion_is_value_error_and_leaves_the_belief(sc):
    """z so far out that |z - x|^2 overflows: zero likelihood at every particle."""
    b = mild_belief(300)
    x, w = b.particles, b.weights
    pf = ParticleFilter(sc, seed=1)
    with pytest.raises(ValueError, match="depletion"):
        pf.update(b, [1e200, 0.0])
    _assert_same(b, x, w)
    with pytest.raises(ValueError, match="depletion"):
        pf.step(b, [0.5, 0.5], [1e200, 0.0])
    _assert_same(b, x, w)
    # Far in the tail but representable: log-weights keep it finite.
    rep = pf.update(b, [40.0, -30.0])
    assert np.isfinite(rep["log_evidence"]) and np.all(np.isfinite(b.weights))
    assert b.weights.sum() == pytest.approx(1.0)


# ------------------------------------------------------------------- TrueSystem


def test_true_system_seeding(sc):
    a, b, c = TrueSystem(sc, 5), TrueSystem(sc, 5), TrueSystem(sc, 6)
    np.testing.assert_array_equal(a.state, b.state)
    assert not np.array_equal(a.state, c.state)
    for _ in range(5):
        np.testing.assert_array_equal(a.step([0.1, 0.0]), b.step([0.1, 0.0]))
        np.testing.assert_array_equal(a.observe(), b.observe())
    np.testing.assert_array_equal(a.state, b.state)


def test_true_system_initial_state_is_drawn_from_the_initial_mixture(sc):
    states = np.array([TrueSystem(sc, s).state for s in range(2000)])
    expected = sc.mixture_weights @ sc.mixture_means  # (1.875, 0.25)
    np.testing.assert_allclose(states.mean(axis=0), expected, atol=0.03)


@pytest.mark.parametrize("x1, var", [(4.0, 1.0 / 9.0), (-1.0, 1.0)])
def test_true_system_observation_noise(sc, x1, var):
    ts = TrueSystem(sc, 3, state=[x1, 0.0])
    zs = np.array([ts.observe() for _ in range(20_000)])
    np.testing.assert_array_equal(ts.state, [x1, 0.0])  # observing does not move it
    np.testing.assert_allclose(zs.mean(axis=0), [x1, 0.0], atol=5 * np.sqrt(var / 20_000))
    np.testing.assert_allclose(zs.var(axis=0), var, rtol=0.05)


def test_true_system_step_statistics_and_bad_input(sc):
    ts = TrueSystem(sc, 3, state=[4.0, 0.0])
    xs = [ts.state]
    for _ in range(20_000):
        xs.append(ts.step([0.001, -0.002]))
    d = np.diff(np.array(xs), axis=0) - [0.001, -0.002]
    np.testing.assert_allclose(d.mean(axis=0), 0, atol=5e-4)
    np.testing.assert_allclose(d.var(axis=0), 1e-4, rtol=0.05)
    before = ts.state
    for u in ([np.nan, 0.0], [0.0, np.inf], [0.1], [0.1, 0.2, 0.3]):
        with pytest.raises(ValueError):
            ts.step(u)
        np.testing.assert_array_equal(ts.state, before)
    for state in ([1.0], [np.nan, 0.0], [1.0, 2.0, 3.0]):
        with pytest.raises(ValueError):
            TrueSystem(sc, 0, state=state)
