"""Closed loop on generated maps (issue 10): `beliefplan.evaluate` (belief
policy, N = 1000) on each of M random maps, R runs each, with the berth
`covariance_scale` (the obstacles grown by sqrt(s) standard deviations of the
filter's predicted spread, 3 by default; 0 is the paper's penalty at the MAP). Prints one line per map and the
totals: success rate, runs whose *true* path touched an obstacle, plan-time
percentiles over the maps.

    .venv/bin/python benches/closed_loop_maps.py [--maps 20] [--runs 10] [--covariance-scale 16]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import beliefplan as bp
from beliefplan.scenarios import random_map_toml


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=20)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--covariance-scale", type=float, default=16.0)
    args = ap.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix="beliefplan-closed-loop-"))
    t0 = time.perf_counter()
    rows = []
    for seed in range(args.maps):
        path = root / f"map{seed}.toml"
        path.write_text(random_map_toml(seed, covariance_scale=args.covariance_scale))
        s = bp.evaluate(str(path), runs=args.runs, seed=0, progress=False).summary()
        rows.append(s)
        print(
            f"map {seed:2d}: success {s['success_rate']:.0%}, collided {s['runs_with_collision']}, "
            f"plan p50 {s['plan_time_ms_p50']:.1f} ms, p99 {s['plan_time_ms_p99']:.0f} ms, {s['statuses']}",
            flush=True,
        )
    runs = args.maps * args.runs
    success = np.mean([s["success_rate"] for s in rows])
    collided = sum(s["runs_with_collision"] for s in rows)
    print(
        f"{args.maps} maps x {args.runs} runs, covariance_scale {args.covariance_scale}: success {success:.1%}, "
        f"runs with a true-state collision {collided} of {runs}, "
        f"per-map plan p50 median {np.median([s['plan_time_ms_p50'] for s in rows]):.1f} ms, "
        f"{time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
