"""Parallel starts (``SqpSettings.parallel_starts``, with the second start
begun beside the first after ``speculative_start_after`` iterations) give the
sequential run's plan, candidates and counts whatever the thread count (issue 10)."""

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
for seed, belief in ((23, 0), (34, 1), (5, 0), (48, 0), (36, 1)):
    sc = random_map(seed)
    settings = bp.SqpSettings(parallel_starts=sys.argv[1] == "1", speculative_start_after=int(sys.argv[2]))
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


def _run(threads: int, parallel: bool, speculate_after: int = 50) -> list:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, "1" if parallel else "0", str(speculate_after)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    return json.loads(done.stdout)


def test_parallel_starts_give_the_sequential_plan_whatever_the_threads():
    sequential = _run(1, parallel=False)
    # Several starts run on these plans (the first is solved but not good on
    # map 23; it ends max_iterations after 115 iterations on map 48, and map 36 (belief 1)
    # runs four), and one start on others (a second one begun beside it is
    # cancelled and dropped).
    assert max(len(p["candidates"]) for p in sequential) >= 4
    assert min(len(p["candidates"]) for p in sequential) == 1
    for threads in (1, 2, 3):
        assert _run(threads, parallel=True) == sequential, f"{threads} threads"
    # The second start beside the first from the beginning, or after 5 iterations.
    for after in (0, 5):
        assert _run(2, parallel=True, speculate_after=after) == sequential, f"speculative_start_after {after}"
