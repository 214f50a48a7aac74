"""First plans on generated maps (issue 10's baseline): for each of N random
maps (beliefplan.scenarios.random_map), one first plan with today's start
(the two-phase solve) and one started from the shortest global route's
controls; solve rate, collision-free rate (the core's exact check),
iterations and plan time p50 / p99, as a Markdown table.

    python benches/maps.py [--maps 50] [--particles 1000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import beliefplan as bp
from beliefplan.geometry import global_routes
from beliefplan.scenarios import random_map


def _row(name: str, runs: list[dict]) -> str:
    t = np.array([r["time"] for r in runs]) * 1e3
    it = np.array([r["iterations"] for r in runs])
    solved = np.mean([r["solved"] for r in runs]) * 100
    free = np.mean([r["solved"] and r["free"] for r in runs]) * 100
    return (
        f"| {name} | {len(runs)} | {solved:.0f} % | {free:.0f} % | {np.median(it):.0f} | "
        f"{np.percentile(t, 50):.0f} | {np.percentile(t, 99):.0f} |"
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=50)
    ap.add_argument("--particles", type=int, default=1000)
    args = ap.parse_args(argv)
    runs: dict[str, list[dict]] = {"two-phase (today)": [], "global route start": []}
    route_ms = []
    for seed in range(args.maps):
        sc = random_map(seed)
        belief = sc.initial_belief(args.particles, seed=0)
        start = belief.map_estimate()
        margin = sc.data["obstacles"]["margin"]
        g = global_routes(start, sc.goal, sc.obstacles, margin=margin, k=1, horizon=sc.horizon, u_max=sc.u_max)
        route_ms.append(g.time * 1e3)
        for name, u0 in (("two-phase (today)", None), ("global route start", g.routes[0].controls)):
            t0 = time.perf_counter()
            r = bp.plan(sc, belief, initial_controls=u0)
            runs[name].append(
                {
                    "time": time.perf_counter() - t0,
                    "iterations": r.iterations,
                    "solved": r.success,
                    "free": bool(r.collision_free),
                }
            )
    print(
        f"{args.maps} generated maps, N = {args.particles}, K = 40, u_max 0.5; global route p50 {np.median(route_ms):.2f} ms\n"
    )
    print("| start | plans | solved | solved and collision-free | iterations p50 | time p50 (ms) | time p99 (ms) |")
    print("|---|---|---|---|---|---|---|")
    for name, rs in runs.items():
        print(_row(name, rs))


if __name__ == "__main__":
    main()
