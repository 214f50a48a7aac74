"""Plan once on light-dark, run the closed loop, draw both.

python examples/python/quickstart.py [OUT_DIR]
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import beliefplan as bp
from beliefplan import plots

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
sc = bp.load_scenario("light-dark")
belief = sc.initial_belief(1000, seed=0)
plan = bp.plan(sc, belief)
print(plan)

run = bp.run(sc, seed=0, record_particles=[0, 5, 10, 20])
print(run)

fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
plots.plot_scenario(sc, a, xlim=(-1, 5), ylim=(-1.5, 2))
plots.plot_plan(plan, a, belief=belief)
a.set_title("one plan")
plots.plot_scenario(sc, b, xlim=(-1, 5), ylim=(-1.5, 2))
plots.plot_run(run, b)
b.set_title("closed loop")
b.legend(fontsize=7)
fig.tight_layout()
fig.savefig(out / "quickstart.png", dpi=100)
print(f"wrote {out / 'quickstart.png'}")
