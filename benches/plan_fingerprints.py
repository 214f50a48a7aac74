"""Fingerprints of plans for behaviour comparisons across versions: status,
iterations, cost (9 digits) and the collision flag of the first plan on every
built-in obstacle scenario over belief seeds 0-9, the Table I cells on
light-dark, and the far start at the control bound.

    .venv/bin/python benches/plan_fingerprints.py OUT.json
    python -c "import json,sys; a,b=(json.load(open(f)) for f in sys.argv[1:]); \\
        [print(k, a[k], '->', b[k]) for k in a if a[k] != b.get(k)]" OLD.json NEW.json
"""

from __future__ import annotations

import json
import sys

import beliefplan as bp


def fingerprints() -> dict:
    out: dict = {}
    for name in ["light-dark-obstacle", "two-walls", "house", "house-room"]:
        sc = bp.load_scenario(name)
        for seed in range(10):
            r = bp.plan(sc, sc.initial_belief(1000, seed=seed))
            out[f"{name}/{seed}"] = (r.status, r.iterations, round(float(r.cost), 9), r.collision_free)
    sc = bp.load_scenario("light-dark")
    for k, n in [(20, 100), (20, 1000), (20, 10000), (10, 1000), (50, 1000), (100, 1000)]:
        r = bp.plan(sc, sc.initial_belief(n, seed=0), k)
        out[f"ld/{k}/{n}"] = (r.status, r.iterations, round(float(r.cost), 9))
    r = bp.plan(sc, sc.initial_belief(1000, seed=0), 50, start=[79, 0])
    out["far-start"] = (r.status, r.iterations, r.message[:120])
    return out


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    with open(sys.argv[1], "w") as f:
        json.dump(fingerprints(), f, indent=0)
