"""One particle-filter step on ``unicycle-landmarks`` (a unicycle, range-bearing
landmarks), beliefplan's Rust core against the same step written plainly in
NumPy, in one run.

    RAYON_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python3 benches/filter_numpy_unicycle.py [N ...]

Both do: predict x' = x + dt (v cos th, v sin th, omega) + process noise
(the scenario's covariance), the heading wrapped; the log-likelihood of the
ranges and the bearings (relative to the heading, the error wrapped) with
variance sigma0^2 + sigma1^2 r^2 per landmark; normalise; systematic
resampling (forced). Before the timing, the NumPy likelihood is checked
against the core's (the weights of an update without resampling, to 1e-9).
Prints the medians of interleaved runs, the ratio, and ns per particle.
"""

import sys
import time

import numpy as np

import beliefplan as bp

SCENARIO = "unicycle-landmarks"


def numpy_log_likelihood(p, z, landmarks, s0, s1):
    ll = np.zeros(len(p))
    m = len(landmarks)
    for k, (lx, ly) in enumerate(landmarks):
        dx, dy = lx - p[:, 0], ly - p[:, 1]
        r2 = dx * dx + dy * dy
        v = s0[k] ** 2 + s1[k] ** 2 * r2
        e = z[k] - np.sqrt(r2)
        ll += -0.5 * e * e / v - 0.5 * np.log(v)
        e = (z[m + k] - (np.arctan2(dy, dx) - p[:, 2]) + np.pi) % (2 * np.pi) - np.pi
        ll += -0.5 * e * e / v - 0.5 * np.log(v)
    return ll


def numpy_step(p, logw, u, z, model, rng):
    """Predict, log-likelihood update, systematic resampling (forced)."""
    dt, chol, landmarks, s0, s1 = model
    n = len(p)
    th = p[:, 2]
    drift = np.column_stack([dt * u[0] * np.cos(th), dt * u[0] * np.sin(th), np.full(n, dt * u[1])])
    p = p + drift + rng.standard_normal((n, 3)) @ chol.T
    p[:, 2] = (p[:, 2] + np.pi) % (2 * np.pi) - np.pi
    logw = logw + numpy_log_likelihood(p, z, landmarks, s0, s1)
    w = np.exp(logw - logw.max())
    w /= w.sum()
    positions = (rng.random() + np.arange(n)) / n
    idx = np.minimum(np.searchsorted(np.cumsum(w), positions), n - 1)
    return p[idx], np.full(n, -np.log(n))


def main(ns):
    sc = bp.load_scenario(SCENARIO)
    sensor = sc.data["sensor"]
    landmarks = np.array(sensor["landmarks"], dtype=float)
    m = len(landmarks)
    s0 = np.broadcast_to(np.asarray(sensor["sigma0"], dtype=float), (m,))
    s1 = np.broadcast_to(np.asarray(sensor["sigma1"], dtype=float), (m,))
    model = (sc.dt, np.linalg.cholesky(np.asarray(sc.process_noise)), landmarks, s0, s1)
    true = bp.TrueSystem(sc, seed=3)
    u = np.array([0.5, 0.2])
    true.step(u)
    z = true.observe()

    # The NumPy likelihood is the core's: an update without resampling from equal weights.
    b = sc.initial_belief(2000, seed=5)
    bp.ParticleFilter(sc, seed=1, ess_threshold=1e-9).update(b, z)
    ll = numpy_log_likelihood(b.particles, z, landmarks, s0, s1)
    w = np.exp(ll - ll.max())
    w /= w.sum()
    err = np.abs(w - b.weights / b.weights.sum()).max()
    if not err <= 1e-9 * w.max():
        raise SystemExit(f"the NumPy likelihood differs from the core's: max weight difference {err:.2e}")
    print(f"check: NumPy's weights = the core's to {err:.1e} (2000 particles)")

    print("| N | beliefplan step (ms) | NumPy step (ms) | NumPy / ours | ours ns / particle |")
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for n in ns:
        reps = max(5, min(200, 2_000_000 // n))
        base = sc.initial_belief(n, seed=0)
        pf = bp.ParticleFilter(sc, seed=1, ess_threshold=1.0)
        p0, lw0 = base.particles.copy(), np.full(n, -np.log(n))
        ours, theirs = [], []
        for _ in range(reps):
            b = bp.ParticleBelief(base.particles, base.weights)
            t = time.perf_counter()
            pf.step(b, u, z)
            ours.append(time.perf_counter() - t)
            t = time.perf_counter()
            numpy_step(p0, lw0, u, z, model, rng)
            theirs.append(time.perf_counter() - t)
        a, c = np.median(ours), np.median(theirs)
        print(f"| {n:.0e} | {1e3 * a:.3f} | {1e3 * c:.3f} | {c / a:.1f}x | {1e9 * a / n:.1f} |", flush=True)


if __name__ == "__main__":
    main([int(float(a)) for a in sys.argv[1:]] or [10_000, 100_000])
