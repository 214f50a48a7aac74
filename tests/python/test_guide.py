"""The scenario guide (docs/scenarios.md): its example file loads and plans,
and every key the loader accepts is documented there."""

import re
from pathlib import Path

import numpy as np

import beliefplan as bp
from beliefplan.geometry import path_collisions
from beliefplan.scenario import _SCHEMA

GUIDE = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"


def test_the_guides_example_loads_and_plans(tmp_path):
    (block,) = re.findall(r"```toml\n(.*?)```", GUIDE.read_text(), flags=re.S)
    f = tmp_path / "corridor.toml"
    f.write_text(block)
    sc = bp.load_scenario(f)
    assert sc.name == "corridor" and sc.horizon == 25 and len(sc.obstacles) == 1
    b = sc.initial_belief(seed=0)
    assert b.n_particles == 500
    r = bp.plan(sc, b)
    assert r.collision_free and np.abs(r.states[-1] - sc.goal).max() <= 1e-8
    assert path_collisions(r.convex_states, sc.obstacles), "the straight convex plan runs into the wall"
    run = bp.run(sc, seed=0)
    assert run.reached, run.message


def test_every_key_is_documented():
    text = GUIDE.read_text()
    for table, keys in _SCHEMA.items():
        for key in keys:
            full = f"{table}.{key}" if table else key
            assert f"`{key}`" in text or f"[{full}]" in text, f"docs/scenarios.md does not document [{table}] {key}"
