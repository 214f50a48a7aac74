"""First plans of the unicycle scenarios (issue 12's targets): over belief
seeds, every plan's status, its position error at t = K, the largest bound
violation, collision-freedom and the plan time (median and max).

    .venv/bin/python benches/unicycle_plans.py --seeds 10
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import beliefplan as bp


def first_plans(name: str, seeds: int, particles: int) -> dict:
    sc = bp.load_scenario(name)
    planner = bp.Planner(sc)
    rows = []
    for seed in range(seeds):
        b = sc.initial_belief(particles, seed=seed)
        t0 = time.perf_counter()
        p = planner.plan(b)
        seconds = time.perf_counter() - t0
        lo, hi = sc.control_lower, sc.control_upper
        viol = float(max(np.max(lo - p.controls), np.max(p.controls - hi), 0.0)) if lo is not None else 0.0
        err = float(np.abs(p.states[-1, list(sc.goal_indices)] - sc.goal[list(sc.goal_indices)]).max())
        clear = getattr(p, "collision_free", None)
        rows.append((p.status, err, viol, clear, seconds, p.iterations))
    times = np.array([r[4] for r in rows]) * 1e3
    return {
        "scenario": name,
        "solved": sum(r[0] == "solved" for r in rows),
        "runs": len(rows),
        "max position error": max(r[1] for r in rows),
        "max bound violation": max(r[2] for r in rows),
        "collision-free": sum(r[3] is not False for r in rows),
        "iterations p50": float(np.median([r[5] for r in rows])),
        "time p50 ms": float(np.median(times)),
        "time max ms": float(times.max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--particles", type=int, default=1000)
    args = ap.parse_args()
    for name in ["unicycle-landmarks", "unicycle-two-walls"]:
        r = first_plans(name, args.seeds, args.particles)
        print(
            f"{r['scenario']}: {r['solved']}/{r['runs']} solved, {r['collision-free']}/{r['runs']} collision-free, "
            f"position error <= {r['max position error']:.1e}, bound violation <= {r['max bound violation']:.1e}, "
            f"{r['iterations p50']:.0f} iterations p50, plan {r['time p50 ms']:.1f} ms p50 / {r['time max ms']:.1f} ms max"
        )


if __name__ == "__main__":
    main()
