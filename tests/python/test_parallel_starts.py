"""Parallel starts (``SqpSettings.parallel_starts``) give the sequential run's
plan, candidates and counts whatever the thread count (issue 10)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, sys
import beliefplan as bp
from beliefplan.scenarios import random_map
out = []
for seed, belief in ((23, 0), (34, 1), (5, 0)):
    sc = random_map(seed)
    settings = bp.SqpSettings(parallel_starts=sys.argv[1] == "1")
    r = bp.plan(sc, sc.initial_belief(1000, seed=belief), settings=settings)
    out.append({
        "controls": r.controls.tolist(),
        "status": r.status,
        "cost": r.cost,
        "iterations": r.iterations,
        "qp_iterations": r.qp_iterations,
        "chosen": r.chosen,
        "candidates": [{k: v for k, v in c.items()} for c in r.candidates],
    })
print(json.dumps(out))
"""


def _run(threads: int, parallel: bool) -> list:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, "1" if parallel else "0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    return json.loads(done.stdout)


def test_parallel_starts_give_the_sequential_plan_whatever_the_threads():
    sequential = _run(1, parallel=False)
    # Several starts run on these plans (the first is solved but not good on map 23).
    assert max(len(p["candidates"]) for p in sequential) >= 2
    for threads in (1, 2, 3):
        assert _run(threads, parallel=True) == sequential, f"{threads} threads"
