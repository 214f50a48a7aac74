"""The binned-KDE MAP estimate (`map_estimate()`, the default since issue 14;
`grid=False` is the sampled estimator): the heavier mode of a mixture,
independent of the particles' order and of the thread count, and closer to
the exact mode than the sampled estimator's subsample at large N."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

import beliefplan as bp


def _mixture(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    k = rng.choice(2, size=n, p=[0.7, 0.3])
    return np.array([[1.75, 0.0], [2.6, 1.0]])[k] + 0.25 * rng.standard_normal((n, 2))


def test_grid_map_is_the_heavier_mode_and_order_free():
    p = _mixture(20_000, 0)
    b = bp.ParticleBelief(p)
    m = b.map_estimate(grid=True)
    assert np.linalg.norm(m - [1.75, 0.0]) < 0.06  # the exact mode: (1.75, 0.0) to 1e-6
    order = np.random.default_rng(1).permutation(len(p))
    m2 = bp.ParticleBelief(p[order]).map_estimate(grid=True)
    assert np.abs(m - m2).max() < 1e-9


def test_grid_map_follows_the_weights_in_three_dimensions():
    rng = np.random.default_rng(2)
    a = rng.normal([0.0, 0.0, 0.0], 0.2, size=(5_000, 3))
    c = rng.normal([2.0, 1.0, -1.0], 0.2, size=(5_000, 3))
    w = np.r_[np.ones(5_000), 3 * np.ones(5_000)]
    m = bp.ParticleBelief(np.r_[a, c], weights=w).map_estimate(grid=True)
    assert np.linalg.norm(m - [2.0, 1.0, -1.0]) < 0.15


def test_grid_map_error_falls_with_n_where_the_subsample_stalls():
    exact = np.array([1.75, 0.0])  # the mixture's exact mode to 1e-6 (benches/map_accuracy.py)
    err = {False: [], True: []}
    for seed in range(4):
        b = bp.ParticleBelief(_mixture(200_000, 10 + seed))
        for grid in (False, True):
            err[grid].append(np.linalg.norm(b.map_estimate(grid=grid) - exact))
    assert np.sqrt(np.mean(np.square(err[True]))) < np.sqrt(np.mean(np.square(err[False])))


def test_the_default_map_is_the_grid_and_small_beliefs_are_order_free_too():
    p = _mixture(1_000, 3)
    b = bp.ParticleBelief(p)
    np.testing.assert_array_equal(b.map_estimate(), b.map_estimate(grid=True))
    order = np.random.default_rng(4).permutation(len(p))
    shuffled = bp.ParticleBelief(p[order])
    for grid in (True, False):
        assert np.abs(b.map_estimate(grid=grid) - shuffled.map_estimate(grid=grid)).max() < 1e-9
    # Identical particles: the MAP is exactly theirs.
    same = bp.ParticleBelief(np.tile([1.0, 2.0], (5, 1)))
    np.testing.assert_array_equal(same.map_estimate(), [1.0, 2.0])


_THREADS_SCRIPT = """
import numpy as np, beliefplan as bp
rng = np.random.default_rng(5)
k = rng.choice(2, size=120_000, p=[0.7, 0.3])
p = np.array([[1.75, 0.0], [2.6, 1.0]])[k] + 0.25 * rng.standard_normal((120_000, 2))
w = rng.uniform(0.5, 1.5, len(p))
b = bp.ParticleBelief(p, w)
print(repr(b.map_estimate().tolist()), repr(b.scatter_about(b.map_estimate()).tolist()))
"""


def test_the_map_and_scatter_are_the_same_bits_on_any_number_of_threads():
    outs = set()
    for threads in ("1", "2", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], env=env, capture_output=True, text=True, check=True)
        outs.add(r.stdout)
    assert len(outs) == 1, outs


def test_at_a_thousand_particles_the_grid_is_no_worse_than_the_sampled_estimator():
    # Below 32 768 particles the bins are linear, so the coarse grid of a
    # small belief does not round the mode onto a node (with nearest-node
    # bins the rms error here was 8-9 % above the sampled estimator's).
    exact = {"mixture": np.array([1.75, 0.0]), "gaussian": np.zeros(2)}
    for kind, mode in exact.items():
        err = {True: [], False: []}
        for seed in range(10):
            rng = np.random.default_rng(seed)
            p = _mixture(1_000, seed) if kind == "mixture" else rng.standard_normal((1_000, 2))
            b = bp.ParticleBelief(p)
            for grid in (True, False):
                err[grid].append(np.linalg.norm(b.map_estimate(grid=grid) - mode))
        rms = {g: np.sqrt(np.mean(np.square(e))) for g, e in err.items()}
        assert rms[True] <= rms[False], (kind, rms)
