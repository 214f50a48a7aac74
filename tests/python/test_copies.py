"""Copies (issue 13 item 11): beliefs, scenarios and settings pickle and
deep-copy exactly; a belief's arrays are read-only copies, so writing into
one raises instead of silently changing nothing."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import _core


def _filtered_belief():
    sc = bp.load_scenario("light-dark")
    b = sc.initial_belief(800, seed=3)
    f = bp.ParticleFilter(sc, seed=1)
    for i in range(4):
        f.step(b, np.array([0.3, 0.1]), np.array([1.0 + 0.1 * i, 0.3]))
    return sc, b


@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy"])
def test_a_belief_round_trips_bit_for_bit(how):
    sc, b = _filtered_belief()
    c = {
        "pickle": lambda: pickle.loads(pickle.dumps(b)),
        "deepcopy": lambda: copy.deepcopy(b),
        "copy": lambda: copy.copy(b),
    }[how]()
    assert c is not b and isinstance(c, bp.ParticleBelief)
    for name in ("particles", "weights", "log_weights"):
        np.testing.assert_array_equal(getattr(c, name), getattr(b, name))
    np.testing.assert_array_equal(bp.plan(sc, c).controls, bp.plan(sc, b).controls)


def test_a_scenario_pickles_and_deep_copies():
    sc = bp.load_scenario("two-walls")
    b = sc.initial_belief(300, seed=0)
    ref = bp.plan(sc, b).controls
    for c in (pickle.loads(pickle.dumps(sc)), copy.deepcopy(sc)):
        assert c.name == sc.name and c.path == sc.path and c.problem is not sc.problem
        np.testing.assert_array_equal(bp.plan(c, b).controls, ref)


def test_settings_pickle():
    s = bp.SqpSettings(max_iterations=7, qp_form="condensed")
    for c in (pickle.loads(pickle.dumps(s)), copy.deepcopy(s)):
        assert c.max_iterations == 7 and c.qp_form == "condensed"


def test_a_beliefs_arrays_are_read_only():
    _, b = _filtered_belief()
    for name in ("particles", "weights", "log_weights"):
        a = getattr(b, name)
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0.0
    changed = b.particles.copy()
    changed[0] = 5.0
    assert bp.ParticleBelief(changed).particles[0, 0] == 5.0


def test_inconsistent_parts_are_refused():
    p = np.zeros((3, 2))
    lw = np.log(np.full(3, 1 / 3))
    with pytest.raises(ValueError, match="not exp"):
        _core.ParticleBelief._restore(p, lw, np.array([0.5, 0.25, 0.25]))
    with pytest.raises(ValueError):
        _core.ParticleBelief._restore(p, lw[:2], np.full(2, 0.5))
