"""One particle-filter step (predict + update + resample, then also + MAP) on
light-dark, beliefplan's Rust core against the same step written in NumPy, in
one run.

    python3 benches/filter_numpy.py [--threads K] [N ...]

``--threads 1`` runs the Rust core on one thread (RAYON_NUM_THREADS, set
before the import); NumPy is single-threaded here either way.

Both do: x += u + sqrt(q) * noise; log-likelihood of z under
N(x, I / (1 + 2 max(x1, 0))); normalise; systematic resampling (forced);
the MAP as the mode of an Epanechnikov KDE (robust Silverman bandwidth) from
16 weight-proportional candidates on a 2048-particle subsample, refined by
mean-shift. Prints medians of repeated runs (the two interleaved; a fresh
belief for each run of beliefplan's, built outside the timing), the ratio,
and the step's time per particle (ns), where a jump between N = 1e5 and 1e6
would show a cache cliff.
"""

import os
import sys
import time

if __name__ == "__main__" and "--threads" in sys.argv:
    _k = sys.argv.index("--threads")
    os.environ["RAYON_NUM_THREADS"] = sys.argv[_k + 1]
    del sys.argv[_k : _k + 2]

import numpy as np

import beliefplan as bp


def numpy_filter_step(x, logw, u, z, q, rng):
    """Predict, Gaussian log-likelihood update, systematic resampling (forced)."""
    n, d = x.shape
    x = x + u + np.sqrt(q) * rng.standard_normal((n, d))
    s = 1.0 / (1.0 + 2.0 * np.maximum(x[:, 0], 0.0))
    ll = -0.5 * np.sum((z - x) ** 2, axis=1) / s - 0.5 * d * np.log(s)
    logw = logw + ll
    logw -= logw.max()
    w = np.exp(logw)
    w /= w.sum()
    # systematic resampling
    pos = (np.arange(n) + rng.random()) / n
    idx = np.minimum(np.searchsorted(np.cumsum(w), pos), n - 1)
    x = x[idx]
    logw = np.full(n, -np.log(n))
    return x, logw


def numpy_step(x, logw, u, z, q, rng):
    """The filter step, then the MAP."""
    x, logw = numpy_filter_step(x, logw, u, z, q, rng)
    n, d = x.shape
    # MAP: subsample, bandwidth, candidates, mean-shift
    m = min(n, 2048)
    sub = x[np.minimum(np.searchsorted(np.cumsum(np.full(n, 1.0 / n)), (np.arange(m) + 0.5) / m), n - 1)]
    std = x.std(axis=0)
    iqr = (np.percentile(sub, 75, axis=0) - np.percentile(sub, 25, axis=0)) / 1.349
    scale = np.where(iqr > 0, np.minimum(std, iqr), std)
    h = 2.2 * scale * (4.0 / ((d + 2) * m)) ** (1.0 / (d + 4))
    cand = sub[np.linspace(0, m - 1, 16).astype(int)]
    u2 = (((sub[None, :, :] - cand[:, None, :]) / h) ** 2).sum(axis=2)
    dens = np.where(u2 < 1, 1 - u2, 0).sum(axis=1)
    c = cand[np.argmax(dens)]
    for _ in range(50):
        inside = (((sub - c) / h) ** 2).sum(axis=1) < 1
        nc = sub[inside].mean(axis=0)
        if np.allclose(nc, c, atol=1e-10):
            break
        c = nc
    return x, logw, c


def median_times(cases, reps):
    """Median seconds of each ``(setup, f)``: ``f(setup())`` with only ``f``
    timed, the cases interleaved rep by rep (a load that comes and goes on a
    shared machine hits them alike)."""
    ts = [[] for _ in cases]
    for _ in range(reps):
        for t_case, (setup, f) in zip(ts, cases, strict=True):
            arg = setup()
            t = time.perf_counter()
            f(arg)
            t_case.append(time.perf_counter() - t)
    return [float(np.median(t)) for t in ts]


def main(ns):
    sc = bp.load_scenario("light-dark")
    u, z, q = np.array([0.1, 0.0]), np.array([1.9, 0.3]), 1e-4
    print(
        "| N | step: beliefplan (ms) | step: NumPy (ms) | NumPy / beliefplan | step: beliefplan (ns / particle) | step: NumPy (ns / particle) "
        "| step + MAP: beliefplan (ms) | NumPy (ms) | NumPy / beliefplan |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for n in ns:
        base = sc.initial_belief(n, seed=1)
        pf = bp.ParticleFilter(sc, seed=7, ess_threshold=1.0)
        reps = 30 if n <= 10_000 else 15

        # A fresh belief per rep (built outside the timing), as the NumPy step starts from x0 each time.
        def fresh(base=base):
            return bp.ParticleBelief(base.particles)

        def ours(b, pf=pf):
            pf.step(b, u, z)
            b.map_estimate()

        def ours_step(b, pf=pf):
            pf.step(b, u, z)

        rng = np.random.default_rng(7)
        x0, lw0 = base.particles, np.full(n, -np.log(n))

        def nothing():
            return None

        def theirs(_, x0=x0, lw0=lw0, rng=rng):
            numpy_step(x0, lw0, u, z, q, rng)

        def theirs_step(_, x0=x0, lw0=lw0, rng=rng):
            numpy_filter_step(x0, lw0, u, z, q, rng)

        s_ours, s_np, t_ours, t_np = median_times(
            [(fresh, ours_step), (nothing, theirs_step), (fresh, ours), (nothing, theirs)], reps
        )
        print(
            f"| {n} | {s_ours * 1e3:.3f} | {s_np * 1e3:.3f} | {s_np / s_ours:.1f}x "
            f"| {s_ours * 1e9 / n:.2f} | {s_np * 1e9 / n:.2f} "
            f"| {t_ours * 1e3:.3f} | {t_np * 1e3:.3f} | {t_np / t_ours:.1f}x |"
        )


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1_000, 10_000, 100_000])
