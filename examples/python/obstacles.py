"""The paper's two-phase obstacle solve on two-walls, and a short Monte Carlo
evaluation counting true-state collisions.

    python examples/python/obstacles.py [RUNS]
"""

import sys

import beliefplan as bp
from beliefplan.geometry import path_collisions


def main(runs: int) -> None:
    sc = bp.load_scenario("two-walls")
    b = sc.initial_belief(1000, seed=0)
    r = bp.plan(sc, b)
    print(
        f"convex plan hits {len(path_collisions(r.convex_states, sc.obstacles))} wall segments; "
        f"obstacle plan collision-free: {r.collision_free}; betas {r.penalty_weights}; {r.solve_time * 1e3:.1f} ms"
    )
    # Worker processes import this file again: evaluate() runs under the main guard below.
    ev = bp.evaluate(sc, "belief", runs=runs, seed=0, progress=False)
    s = ev.summary()
    print(f"{runs} closed-loop runs: success {s['success_rate']:.0%}, runs with a collision {s['runs_with_collision']}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
