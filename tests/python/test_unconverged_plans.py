"""Issue 13, item 7: the closed loop records each plan's solver status, says
when it executed unconverged plans, and the evaluation counts them."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import beliefplan as bp


def test_a_time_limited_run_says_its_plans_did_not_converge():
    settings = bp.SqpSettings(time_limit=1e-6)
    r = bp.run("light-dark", n_particles=200, seed=3, max_steps=6, settings=settings)
    assert len(r.plan_statuses) == len(r.plans) > 0
    assert r.unconverged_plans > 0
    assert all(st in ("solved", "time_limit", "max_iterations") for st in r.plan_statuses)
    if r.status == "step_limit":
        assert "were not converged" in r.message and "time_limit" in r.message
    assert "unconverged_plans=" in repr(r)


def test_a_default_run_records_solved_plans():
    r = bp.run("light-dark", n_particles=200, seed=3, max_steps=40)
    assert r.plan_statuses and r.unconverged_plans == sum(st != "solved" for st in r.plan_statuses)
    assert r.plan_statuses.count("solved") >= 1


def test_the_evaluation_counts_unconverged_plans():
    with ThreadPoolExecutor(1) as ex:
        ev = bp.evaluate(
            "light-dark",
            runs=2,
            executor=ex,
            progress=False,
            n_particles=200,
            max_steps=5,
            settings=bp.SqpSettings(time_limit=1e-6),
        )
    s = ev.summary()
    assert s["unconverged_plans"] == sum(r["unconverged_plans"] for r in ev.records) > 0
    assert s["plans"] == sum(r["plans"] for r in ev.records) >= s["unconverged_plans"]
