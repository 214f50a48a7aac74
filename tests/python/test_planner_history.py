"""Issue 13, item 5: same input, same output, whatever the planner's history.
A reused Planner (its workspace and QP solvers kept between plans) gives
bitwise the plan a fresh one gives, with the Riccati IPM and with Clarabel."""

from __future__ import annotations

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.scenarios import random_map


@pytest.mark.parametrize("riccati_ipm", [True, False])
def test_a_reused_planner_plans_as_a_fresh_one(riccati_ipm):
    settings = bp.SqpSettings(riccati_ipm=riccati_ipm)
    # random_map(2) is one where the Clarabel solver carried over between
    # plans changed the plan by 0.6 (before each solve set up its own).
    for scenario in (random_map(2), bp.load_scenario("two-walls")):
        beliefs = [scenario.initial_belief(300, seed=s) for s in (1, 2)]
        reused = bp.Planner(scenario, settings)
        for b in beliefs + beliefs[::-1]:
            fresh = bp.Planner(scenario, settings).plan(b)
            again = reused.plan(b)
            assert again.status == fresh.status
            assert np.array_equal(again.controls, fresh.controls), (
                f"{scenario.name}: a reused planner's plan differs by {np.abs(again.controls - fresh.controls).max():.3g}"
            )
