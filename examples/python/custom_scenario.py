"""A scenario of one's own, written from docs/scenarios.md: extend a built-in
and change a few keys, then plan and run it.

    python examples/python/custom_scenario.py
"""

import tempfile
from pathlib import Path

import beliefplan as bp

text = """
extends = "light-dark"
name = "light-dark-wide"
description = "Light-dark with a wider initial belief and a tighter goal."
# Arrays of tables are appended to the base's: these two modes replace light-dark's.
extends_replace = ["initial_belief.components"]

[goal]
state = [0.0, 0.0]
radius = 0.3
threshold = 0.9

[[initial_belief.components]]
weight = 0.5
mean = [1.5, -0.5]
covariance = 0.1

[[initial_belief.components]]
weight = 0.5
mean = [2.5, 1.0]
covariance = 0.1
"""

with tempfile.TemporaryDirectory() as d:
    path = Path(d) / "light-dark-wide.toml"
    path.write_text(text)
    sc = bp.load_scenario(path)
    r = bp.plan(sc, sc.initial_belief(seed=1))
    print(sc.name, r.status, f"{r.iterations} iterations")
    run = bp.run(sc, seed=1)
    print(run)
