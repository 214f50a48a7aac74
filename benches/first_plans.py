"""First plans on generated maps, with and without the global start.

    .venv/bin/python benches/first_plans.py [--maps 15] [--beliefs 2] [--particles 1000] [--covariance-scale 16]

For each map `beliefplan.scenarios.random_map(seed)` (seeds 0..maps-1) and
each initial-belief seed, one first plan with the paper's start
(`global_routes = 0`: the convex plan, then the continuation) and one with
the default settings (the global routes when the convex start's plan is not
solved and clear). Prints solve rate, success (solved and every segment of
the MAP path clear of the true shapes), collision-free rate, iterations and
plan time p50 / p99, the statuses and which start the kept plan came from.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

import beliefplan as bp
from beliefplan.scenarios import random_map


def _pct(rs: list[dict], key: str) -> float:
    return float(100 * np.mean([bool(r[key]) for r in rs]))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=15)
    ap.add_argument("--beliefs", type=int, default=2)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--covariance-scale", type=float, default=16.0, help="the maps' berth (0: the paper's MAP penalty)")
    args = ap.parse_args(argv)
    configs = {"paper start (global_routes = 0)": bp.SqpSettings(global_routes=0), "global routes": bp.SqpSettings()}
    out: dict[str, list[dict]] = {k: [] for k in configs}
    for seed in range(args.maps):
        sc = random_map(seed, covariance_scale=args.covariance_scale)
        for bs in range(args.beliefs):
            b = sc.initial_belief(args.particles, seed=bs)
            for name, settings in configs.items():
                t = time.perf_counter()
                r = bp.plan(sc, b, settings=settings)
                out[name].append(
                    {
                        "ms": (time.perf_counter() - t) * 1e3,
                        "status": r.status,
                        "free": bool(r.collision_free),
                        "success": r.success,
                        "iterations": r.iterations,
                        "start": r.candidates[r.chosen]["start"] if r.candidates else None,
                    }
                )
    print("| start | plans | solved | success | collision-free | iterations p50 | plan p50 (ms) | plan p99 (ms) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rs in out.items():
        t = np.array([r["ms"] for r in rs])
        solved = 100 * np.mean([r["status"] == "solved" for r in rs])
        print(
            f"| {name} | {len(rs)} | {solved:.0f} % | {_pct(rs, 'success'):.0f} % | {_pct(rs, 'free'):.0f} % | "
            f"{np.median([r['iterations'] for r in rs]):.0f} | {np.percentile(t, 50):.0f} | {np.percentile(t, 99):.0f} |"
        )
    for name, rs in out.items():
        print(
            f"{name}: statuses {dict(Counter(r['status'] for r in rs))}, kept from {dict(Counter(r['start'] for r in rs))}"
        )


if __name__ == "__main__":
    main()
