"""Our planner against Platt's convex RHC (Problem 1) on the same belief,
and against SciPy's SLSQP on our own problem (if SciPy is installed).

    python examples/python/compare_platt.py [N]
"""

import sys
import time

import beliefplan as bp
from beliefplan import _core
from beliefplan.table import _belief_problem, solve_slsqp

n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
sc, belief, problem = _belief_problem(20, n)

t = time.perf_counter()
ours = bp.plan(sc, belief)
t_ours = time.perf_counter() - t
theirs = _core.PlattPlanner().plan(belief._core, 20)
print(f"ours:  {ours.status}, {t_ours * 1e3:.2f} ms, cost {ours.cost:.6f}, {ours.controls.size} variables")
print(
    f"Platt: {theirs['status']}, {(theirs['setup_time'] + theirs['solve_time']) * 1e3:.1f} ms, "
    f"{theirs['variables']} variables, {theirs['constraint_rows']} rows, max violation {theirs['max_violation']:.1e}"
)
try:
    s = solve_slsqp(problem)
    print(f"SLSQP: {s['message']}, {s['time'] * 1e3:.2f} ms, cost {s['cost']:.6f} (ours {ours.cost:.6f})")
except ImportError:
    print("SLSQP: scipy is not installed (pip install scipy)")
