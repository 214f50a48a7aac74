"""Where a first plan's work goes on generated maps (issue 10): the starts each plan ran,
their outcomes, the continuation's stages, SQP and QP iterations, and the plan times.

    .venv/bin/python benches/starts.py [--maps 50] [--beliefs 2] [--particles 1000]
        [--sequential] [--json PATH]

Maps: ``beliefplan.scenarios.random_map(seed)`` (K = 40, the 4-sd berth), seeds 0..maps-1, and
initial-belief seeds 0..beliefs-1, as ``benches/maps.py``. Each plan is one
``Planner.plan`` with the default settings (``--sequential``: ``parallel_starts = False``).
Everything but the times is deterministic (and the same with and without ``--sequential``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
from collections import Counter

import numpy as np

import beliefplan as bp
from beliefplan.scenarios import random_map


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=50)
    ap.add_argument("--beliefs", type=int, default=2)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--sequential", action="store_true", help="parallel_starts = False")
    ap.add_argument("--json", metavar="PATH", help="write the per-plan records")
    a = ap.parse_args(argv)
    print(f"date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC")
    print(f"command: {' '.join([os.path.basename(sys.executable), *sys.argv])}")
    print(f"load average at the start: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}, {os.cpu_count()} CPUs")
    # Only with --sequential, so that the script also runs on commits before parallel starts.
    settings = bp.SqpSettings(parallel_starts=False) if a.sequential else bp.SqpSettings()
    records = []
    for m in range(a.maps):
        sc = random_map(m)
        planner = bp.Planner(sc, settings=settings)
        for b in range(a.beliefs):
            belief = sc.initial_belief(a.particles, seed=b)
            t = time.perf_counter()
            r = planner.plan(belief)
            ms = (time.perf_counter() - t) * 1e3
            records.append(
                {
                    "map": m,
                    "belief": b,
                    "ms": ms,
                    "status": r.status,
                    "success": bool(r.success),
                    "iterations": r.iterations,
                    "qp_iterations": r.qp_iterations,
                    "stage_iterations": list(r.stage_iterations),
                    "candidates": [
                        {k: c[k] for k in ("start", "route", "status", "iterations", "within_berth", "collision_free")}
                        for c in r.candidates
                    ],
                }
            )
    ms = np.array([r["ms"] for r in records])
    its = np.array([r["iterations"] for r in records])
    starts = Counter(len(r["candidates"]) for r in records)
    single = [r for r in records if len(r["candidates"]) == 1]
    outcomes = Counter(
        (c["status"], "within the berth" if c["within_berth"] else "outside the berth")
        for r in records
        for c in r["candidates"]
    )
    print(f"\n{len(records)} first plans: {sum(r['success'] for r in records)} successes")
    print(
        f"time p50 {np.percentile(ms, 50):.1f} ms, p90 {np.percentile(ms, 90):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms"
    )
    print(
        f"SQP iterations p50 {np.median(its):.0f}, p90 {np.percentile(its, 90):.0f}, max {its.max()}, total {its.sum()}"
    )
    print(f"QP (interior-point) iterations in all: {sum(r['qp_iterations'] for r in records)}")
    print(
        "plans by the number of starts they ran (their time in all): "
        + ", ".join(
            f"{k}: {v} ({sum(r['ms'] for r in records if len(r['candidates']) == k):.0f} ms)"
            for k, v in sorted(starts.items())
        )
    )
    if single:
        print(
            f"plans of one start: SQP iterations p50 {np.median([r['iterations'] for r in single]):.0f}, "
            f"continuation stages {dict(sorted(Counter(len(r['stage_iterations']) for r in single).items()))}"
        )
    print("every start's outcome: " + ", ".join(f"{s} {w}: {n}" for (s, w), n in sorted(outcomes.items())))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(records, f)
        print(f"records: {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
