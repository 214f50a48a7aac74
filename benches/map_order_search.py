"""Searches random beliefs for a particle order that moves the MAP: each
belief against one random permutation of its particles, the sampled
estimator (``grid=False``; with --grid, the binned KDE too). Prints every
belief whose MAP moves by more than --tol and the largest move.

    .venv/bin/python benches/map_order_search.py [--trials 3000] [--dims 2|mixed|heading] [--grid]

--dims 2: 2-D beliefs drawn as tests/python/test_properties.py's `beliefs()`
draws them (trial t seeds the draws); --dims mixed: 1- to 5-D mixtures of one
to three Gaussians (trial 10**6 + t); --dims heading: (x, y, heading) mixtures
of one to three Gaussians, the heading wrapped and taken on the circle
(``angles=[2]``; trial 5 10**6 + t). The found cases are tests there
(`test_the_sampled_estimator_is_order_independent_on_the_found_cases`).
"""

from __future__ import annotations

import argparse

import numpy as np

import beliefplan as bp


def draw(trial: int, dims: str):
    if dims == "heading":
        r = np.random.default_rng(5 * 10**6 + trial)
        n, spread, k = int(r.integers(2, 6001)), float(r.uniform(0.01, 1.0)), int(r.integers(1, 4))
        rng = np.random.default_rng(trial)
        centres = np.c_[rng.uniform(-1.0, 3.0, (k, 2)), rng.uniform(-np.pi, np.pi, k)]
        p = centres[rng.integers(0, k, n)] + spread * rng.standard_normal((n, 3))
        p[:, 2] = (p[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return p, rng.uniform(0.05, 1.0, n), rng.permutation(n)
    if dims == "2":
        r = np.random.default_rng(trial)
        n, seed, spread = int(r.integers(1, 6001)), int(r.integers(0, 2**32 - 1)), float(r.uniform(0.01, 1.0))
        rng = np.random.default_rng(seed)
        p = rng.uniform(-1.0, 3.0, 2) + spread * rng.standard_normal((n, 2))
    else:
        r = np.random.default_rng(10**6 + trial)
        d, n, spread = int(r.integers(1, 6)), int(r.integers(2, 6001)), float(r.uniform(0.01, 1.0))
        rng = np.random.default_rng(trial)
        centres = rng.uniform(-1.0, 3.0, (int(r.integers(1, 4)), d))
        p = centres[rng.integers(0, len(centres), n)] + spread * rng.standard_normal((n, d))
    w = rng.uniform(0.05, 1.0, n)
    return p, w, rng.permutation(n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3000)
    ap.add_argument("--dims", choices=["2", "mixed", "heading"], default="2")
    ap.add_argument("--grid", action="store_true", help="also the binned KDE (1- to 3-D)")
    ap.add_argument("--tol", type=float, default=1e-9)
    args = ap.parse_args()
    estimators = [False, True] if args.grid else [False]
    worst, found = 0.0, 0
    for t in range(args.trials):
        p, w, perm = draw(t, args.dims)
        a, c = bp.ParticleBelief(p, w), bp.ParticleBelief(p[perm], w[perm])
        for grid in estimators:
            if grid and p.shape[1] > 3:
                continue
            angles = [2] if args.dims == "heading" else []
            d = np.abs(a.map_estimate(grid=grid, angles=angles) - c.map_estimate(grid=grid, angles=angles))
            if angles:
                d[2] = abs((d[2] + np.pi) % (2 * np.pi) - np.pi)
            move = float(d.max())
            worst = max(worst, move)
            if move > args.tol:
                found += 1
                print(f"trial {t}: N = {len(p)}, dim {p.shape[1]}, grid={grid}: the MAP moves {move:.3g}")
    print(f"{found} of {args.trials} beliefs move the MAP by more than {args.tol:g}; the largest move {worst:.3g}")


if __name__ == "__main__":
    main()
