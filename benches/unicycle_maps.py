"""A unicycle on the generated maps: first plans and the closed loop, in one run.

    .venv/bin/python benches/unicycle_maps.py [--maps 20] [--beliefs 2] [--closed-loop-maps 20]
        [--runs 10] [--particles 1000] [--workers 2]

Each map is ``random_map(seed, robot="unicycle")``: the maps of benches/maps.py (10 x 10, 5-8
rectangles and a convex polygon, range beacons, the goal behind the obstacles, a free route, the
4-sd berth) with the robot of ``unicycle-two-walls``: unicycle dynamics (dt 0.5, the same process
noise), the beacons measured by range *and bearing*, controls v in [-1, 1] m/s, omega in
[-1.5, 1.5] rad/s (0.5 m a step, the map's reach), the goal on the position, each belief mode
given a heading drawn from the map's seed (sd 0.14 rad). Nobody designed these inputs for the
unicycle.

First plans: ``bp.Planner(sc).plan`` over K = 40 from initial-belief seeds 0..beliefs-1; solved,
clear (``PlanResult.collision_free``), iterations, wall time. Closed loop: ``bp.evaluate`` (belief
policy, shrinking horizon) on maps 0..closed-loop-maps-1, ``--runs`` runs each, seed 0: success,
runs whose *true* path touched an obstacle, plans that did not converge, plan times.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import beliefplan as bp
from beliefplan.evaluation import default_executor
from beliefplan.random_map import random_map


def unicycle_map(seed: int, directory: Path) -> bp.Scenario:
    return random_map(seed, robot="unicycle", path=directory / f"random-unicycle-map-{seed}.toml")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=20)
    ap.add_argument("--beliefs", type=int, default=2)
    ap.add_argument("--closed-loop-maps", type=int, default=20)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    directory = Path(tempfile.mkdtemp(prefix="unicycle-maps-"))

    rows = []
    failures = []
    for m in range(args.maps):
        sc = unicycle_map(m, directory)
        for s in range(args.beliefs):
            b = sc.initial_belief(args.particles, seed=s)
            t = time.perf_counter()
            r = bp.Planner(sc).plan(b, 40)
            ms = 1e3 * (time.perf_counter() - t)
            rows.append((r.status == "solved", bool(r.collision_free), r.iterations, ms))
            if r.status != "solved" or not r.collision_free:
                failures.append(f"map {m} belief {s}: {r.status}, clear {r.collision_free}: {r.message}")
    a = np.array(rows, dtype=float)
    print(f"First plans: {args.maps} maps x {args.beliefs} beliefs, N = {args.particles}, K = 40")
    print("| plans | solved | solved and clear | iterations p50 / max | time p50 / p99 (ms) |")
    print("|---|---|---|---|---|")
    print(
        f"| {len(a)} | {100 * a[:, 0].mean():.1f} % | {100 * (a[:, 0] * a[:, 1]).mean():.1f} % | "
        f"{np.median(a[:, 2]):.0f} / {a[:, 2].max():.0f} | {np.median(a[:, 3]):.1f} / {np.percentile(a[:, 3], 99):.1f} |"
    )
    for f in failures:
        print(f"- {f}")

    if args.closed_loop_maps > 0:
        ex = default_executor(args.workers)
        print(f"\nClosed loop: {args.closed_loop_maps} maps x {args.runs} runs (belief policy, seed 0)")
        print("| map | success | reached | runs with a collision | unconverged plans | plan p50 / p99 (ms) |")
        print("|---|---|---|---|---|---|")
        totals = np.zeros(3)
        for m in range(args.closed_loop_maps):
            sc = unicycle_map(m, directory)
            ev = bp.evaluate(
                sc, "belief", runs=args.runs, seed=0, executor=ex, progress=False, n_particles=args.particles
            )
            s = ev.summary()
            totals += (s["success_rate"] * args.runs, s["runs_with_collision"], args.runs)
            print(
                f"| {m} | {100 * s['success_rate']:.0f} % | {100 * s['reached_rate']:.0f} % | {s['runs_with_collision']} | "
                f"{s['unconverged_plans']} | {s['plan_time_ms_p50']:.2f} / {s['plan_time_ms_p99']:.1f} |",
                flush=True,
            )
        print(f"| all | {100 * totals[0] / totals[2]:.1f} % | | {totals[1]:.0f} of {totals[2]:.0f} | | |")
        ex.shutdown()


if __name__ == "__main__":
    main()
