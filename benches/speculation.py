"""Wall time of first plans on generated maps with the second start begun beside
the first (``speculative_start_after``) against without, and against one start
at a time, in one run (issue 10).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benches/speculation.py [--maps 50]
        [--beliefs 2] [--repeats 3] [--after 50]

Maps: ``beliefplan.scenarios.random_map(seed)`` (K = 40), seeds 0..maps-1, and
initial-belief seeds 0..beliefs-1, as ``benches/maps.py``. Each plan is timed
``repeats`` times under each setting, interleaved, and its fastest time kept
(this machine is shared). The plans themselves are the same under every setting
(tests/python/test_parallel_starts.py); only the wall time differs.
Settings: ``sequential`` (``parallel_starts = False``), ``parallel, second start
after the first`` (``speculative_start_after`` = 10**9: the first start alone,
as before 2026-12-22) and ``speculative`` (``speculative_start_after = --after``).
Set OPENBLAS_NUM_THREADS=1: NumPy's BLAS threads otherwise spin beside the starts.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

import numpy as np

import beliefplan as bp
from beliefplan.scenarios import random_map


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=50)
    ap.add_argument("--beliefs", type=int, default=2)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--after", type=int, default=bp.SqpSettings().speculative_start_after)
    a = ap.parse_args(argv)
    print(f"date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC")
    print(f"command: {' '.join([os.path.basename(sys.executable), *sys.argv])}")
    print(f"load average at the start: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}, {os.cpu_count()} CPUs")
    settings = {
        "sequential": bp.SqpSettings(parallel_starts=False),
        "parallel, second start after the first": bp.SqpSettings(speculative_start_after=10**9),
        f"speculative (after {a.after} iterations)": bp.SqpSettings(speculative_start_after=a.after),
    }
    times: dict[str, list[float]] = {k: [] for k in settings}
    plans = []
    for m in range(a.maps):
        sc = random_map(m)
        for b in range(a.beliefs):
            belief = sc.initial_belief(a.particles, seed=b)
            best = dict.fromkeys(settings, np.inf)
            for _ in range(a.repeats):
                for name, s in settings.items():
                    planner = bp.Planner(sc, settings=s)
                    t = time.perf_counter()
                    r = planner.plan(belief)
                    best[name] = min(best[name], time.perf_counter() - t)
            for name in settings:
                times[name].append(best[name] * 1e3)
            plans.append((m, b, len(r.candidates)))
    print(f"\n{len(plans)} first plans, the fastest of {a.repeats} per plan and setting:\n")
    print("| setting | p50 | p90 | p99 | max | all plans |")
    print("|---|---|---|---|---|---|")
    for name, v in times.items():
        v = np.array(v)
        print(
            f"| {name} | {np.percentile(v, 50):.1f} ms | {np.percentile(v, 90):.1f} ms | "
            f"{np.percentile(v, 99):.1f} ms | {v.max():.1f} ms | {v.sum():.0f} ms |"
        )
    multi = [i for i, p in enumerate(plans) if p[2] > 1]
    print(
        f"\nplans of several starts: {len(multi)}; their time in all: "
        + ", ".join(f"{name} {sum(times[name][i] for i in multi):.0f} ms" for name in settings)
    )
    print(f"load average at the end: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
