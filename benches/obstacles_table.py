"""The README's obstacle table: both phases of the two-phase solve on the
built-in obstacle scenarios, timed in one run.

    .venv/bin/python benches/obstacles_table.py [--repeats 20] [--particles 1000] [--json FILE]

For each scenario: phase 1 (the convex problem, beta = 0, from zero controls)
and phase 2 (the obstacle problem from phase 1's solution, through the penalty
continuation when that start runs deep into an obstacle; scenarios with a
`planner.initial_path` start phase 2 from it instead, as the paper's house
does). Times are medians over `--repeats` solves of the same belief on a warm
planner (its workspace reused, as in the receding-horizon loop); collision
flags are the MAP paths against the true geometry, segment by segment.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

import beliefplan as bp
from beliefplan import _core
from beliefplan.geometry import path_collisions

SCENARIOS = ["light-dark-obstacle", "two-walls", "house", "house-room"]


def median_ms(f, repeats: int) -> tuple[float, object]:
    out = None
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3, out


def measure(name: str, n: int, repeats: int) -> dict:
    sc = bp.load_scenario(name)
    b = sc.initial_belief(n, seed=0)
    k = sc.horizon
    settings = _core.SqpSettings()
    row: dict = {"scenario": name, "K": k, "N": n, "ellipses": len(sc.penalty)}
    start = None
    if sc.initial_path is None:
        convex = _core.Planner(sc.problem.with_penalty_weight(0.0), settings)
        ms, c = median_ms(lambda: convex.plan(b._core, k), repeats)
        row["phase1"] = {
            "ms": ms,
            "status": c.status,
            "iterations": c.iterations,
            "collides": bool(path_collisions(c.states, sc.obstacles)),
        }
        start = c.controls
    else:
        start = sc.path_controls(b.map_estimate(), k)
        row["phase1"] = None
    obstacle = _core.Planner(sc.problem, settings)
    ms, d = median_ms(lambda: obstacle.plan_two_phase(b._core, k, start), repeats)
    s = d.solution
    row["phase2"] = {
        "ms": ms,
        "status": s.status,
        "iterations": d.total_iterations,
        "betas": len(d.penalty_weights),
        "kkt": s.kkt_residual,
        "terminal_error": float(np.abs(s.states[-1] - sc.goal).max()),
        "collision_free": not path_collisions(s.states, sc.obstacles),
    }
    return row


def markdown(rows: list[dict]) -> str:
    out = [
        "| scenario | K | N | ellipses | phase 1: status, iterations, ms, crosses an obstacle "
        "| phase 2: status, iterations (betas), ms | collision-free | terminal error |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p1 = r["phase1"]
        p1s = (
            "initial path"
            if p1 is None
            else (f"{p1['status']}, {p1['iterations']}, {p1['ms']:.2f} ms, {'yes' if p1['collides'] else 'no'}")
        )
        p2 = r["phase2"]
        out.append(
            f"| {r['scenario']} | {r['K']} | {r['N']} | {r['ellipses']} | {p1s} | "
            f"{p2['status']}, {p2['iterations']} ({p2['betas']}), {p2['ms']:.2f} ms | "
            f"{p2['collision_free']} | {p2['terminal_error']:.1e} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("scenarios", nargs="*", default=SCENARIOS)
    a = ap.parse_args(argv)
    if a.repeats < 1 or a.particles < 1:
        ap.error("--repeats and --particles must be >= 1")
    rows = [measure(s, a.particles, a.repeats) for s in a.scenarios]
    print(markdown(rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
