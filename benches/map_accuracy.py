"""MAP accuracy against an independent all-particle estimator (issue 14): the
rms error, over seeds, of `ParticleBelief.map_estimate` (the default, sampled
estimator, and ``grid=True``, the binned KDE over all particles) and of a plain NumPy
Gaussian mean-shift over all particles (the same Silverman bandwidth, started
at the exact mode), against the exact mode of the density sampled from, at
N = 1e3, 1e4, 1e5 (and 1e6 with --large); and how far a permutation of the
particles moves our estimate.

    .venv/bin/python benches/map_accuracy.py [--seeds 10] [--large]

Densities: a two-component mixture with one clear mode (weights 0.7 / 0.3,
means (1.75, 0) and (2.6, 1.0), variance 0.0625 I; its exact mode found by
Newton's method on the density), and N(0, I) (mode 0).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import beliefplan as bp

MIX_W = np.array([0.7, 0.3])
MIX_MU = np.array([[1.75, 0.0], [2.6, 1.0]])
MIX_VAR = 0.0625


def _mixture_mode() -> np.ndarray:
    x = MIX_MU[0].copy()
    for _ in range(100):
        g = np.zeros(2)
        h = np.zeros((2, 2))
        for w, mu in zip(MIX_W, MIX_MU, strict=True):
            d = x - mu
            p = w * np.exp(-0.5 * d @ d / MIX_VAR)
            g += -p * d / MIX_VAR
            h += p * (np.outer(d, d) / MIX_VAR**2 - np.eye(2) / MIX_VAR)
        step = np.linalg.solve(h, g)
        x = x - step
        if np.abs(step).max() < 1e-15:
            break
    return x


def _sample(kind: str, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "gaussian":
        return rng.standard_normal((n, 2))
    k = rng.choice(2, size=n, p=MIX_W)
    return MIX_MU[k] + np.sqrt(MIX_VAR) * rng.standard_normal((n, 2))


def _bandwidth(p: np.ndarray) -> np.ndarray:
    n, d = p.shape
    sd = p.std(axis=0)
    q75, q25 = np.percentile(p, [75, 25], axis=0)
    scale = np.minimum(sd, (q75 - q25) / 1.349)
    return scale * (4.0 / ((d + 2) * n)) ** (1.0 / (d + 4))


def mean_shift(p: np.ndarray, start: np.ndarray, iterations: int = 500) -> np.ndarray:
    """Gaussian mean-shift over all particles (chunked), from ``start``, to a relative step of 1e-10."""
    h = _bandwidth(p)
    x = start.copy()
    for _ in range(iterations):
        u = (p - x) / h
        k = np.exp(-0.5 * np.einsum("ij,ij->i", u, u))
        new = (k[:, None] * p).sum(axis=0) / k.sum()
        if np.abs((new - x) / h).max() < 1e-10:
            return new
        x = new
    return x


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--large", action="store_true", help="also N = 1e6")
    args = ap.parse_args(argv)
    sizes = [1_000, 10_000, 100_000] + ([1_000_000] if args.large else [])
    modes = {"mixture": _mixture_mode(), "gaussian": np.zeros(2)}
    print(
        "| density | N | estimator | rms error | all-particle mean-shift: rms error | ratio | ms (median) "
        "| permutation: max change |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for kind, mode in modes.items():
        for n in sizes:
            ref = []
            ours: dict[bool, list] = {False: [], True: []}
            times: dict[bool, list] = {False: [], True: []}
            perm = {False: 0.0, True: 0.0}
            for seed in range(args.seeds):
                p = _sample(kind, n, seed)
                b = bp.ParticleBelief(p)
                order = np.random.default_rng(100 + seed).permutation(n)
                shuffled = bp.ParticleBelief(p[order])
                for grid in (False, True):
                    t = time.perf_counter()
                    m = b.map_estimate(grid=grid)
                    times[grid].append(time.perf_counter() - t)
                    ours[grid].append(np.linalg.norm(m - mode))
                    perm[grid] = max(perm[grid], float(np.abs(shuffled.map_estimate(grid=grid) - m).max()))
                ref.append(np.linalg.norm(mean_shift(p, mode) - mode))
            r_ref = np.sqrt(np.mean(np.square(ref)))
            for grid in (False, True):
                r = np.sqrt(np.mean(np.square(ours[grid])))
                name = "grid (default)" if grid else "sampled (grid=False)"
                print(
                    f"| {kind} | {n:.0e} | {name} | {r:.4f} | {r_ref:.4f} | {r / r_ref:.2f} | "
                    f"{1e3 * np.median(times[grid]):.3f} | {perm[grid]:.1e} |"
                )


if __name__ == "__main__":
    main()
