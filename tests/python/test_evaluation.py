"""Monte Carlo evaluation: executors give identical records in run order, the
summary, the paper's belief-vs-baseline claim, pluggable executors, bad input."""

from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import beliefplan as bp
from beliefplan import run_seed

RECORD_KEYS = {
    "seed",
    "policy",
    "status",
    "reached",
    "success",
    "steps",
    "final_true_error",
    "final_estimate_error",
    "control_effort",
    "plans",
    "plan_time_mean",
    "plan_times",
    "wall_time",
    "message",
}
# Everything in a record except timings is a function of the seed.
DETERMINISTIC = (
    "seed",
    "policy",
    "status",
    "reached",
    "success",
    "steps",
    "final_true_error",
    "final_estimate_error",
    "control_effort",
    "plans",
    "message",
)


class SyncExecutor(Executor):
    """Runs each task at submit time; counts submissions."""

    def __init__(self):
        self.submitted = 0

    def submit(self, fn, /, *args, **kwargs):
        self.submitted += 1
        f = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as e:
            f.set_exception(e)
        return f


@pytest.fixture(scope="module")
def threaded():
    with ThreadPoolExecutor(2) as ex:
        return bp.evaluate("light-dark", runs=6, seed=0, executor=ex, progress=False)


def _det(ev):
    return [tuple(r[k] for k in DETERMINISTIC) for r in ev.records]


def test_records_in_run_order(threaded):
    ev = threaded
    assert isinstance(ev, bp.Evaluation)
    assert ev.runs == 6 and len(ev.records) == 6 and ev.seed == 0
    assert ev.scenario == "light-dark" and ev.policy == "belief"
    for i, r in enumerate(ev.records):
        assert set(r) >= RECORD_KEYS
        assert r["seed"] == run_seed(0, i)
        assert r["policy"] == "belief"
    assert len({r["seed"] for r in ev.records}) == 6


def test_run_seed_is_stable_and_distinct():
    assert run_seed(0, 3) == run_seed(0, 3)
    seeds = {run_seed(b, i) for b in range(3) for i in range(50)}
    assert len(seeds) == 150
    assert all(isinstance(s, int) and s >= 0 for s in seeds)


def test_a_record_is_the_run_with_its_seed(threaded):
    rec = threaded.records[2]
    r = bp.run("light-dark", seed=rec["seed"])
    assert rec["final_true_error"] == r.final_true_error
    assert rec["steps"] == r.steps and rec["status"] == r.status
    assert rec["plans"] == len(r.plans) and len(rec["plan_times"]) == len(r.plans)


def test_process_pool_and_default_executor_give_identical_records(threaded):
    with ProcessPoolExecutor(2) as ex:
        proc = bp.evaluate("light-dark", runs=6, seed=0, executor=ex, progress=False)
    default = bp.evaluate("light-dark", runs=6, seed=0, executor=None, progress=False)
    errs = [r["final_true_error"] for r in threaded.records]
    assert [r["final_true_error"] for r in proc.records] == errs
    assert [r["final_true_error"] for r in default.records] == errs
    assert _det(proc) == _det(threaded) == _det(default)


def test_custom_executor_is_pluggable(threaded):
    ex = SyncExecutor()
    ev = bp.evaluate("light-dark", runs=6, seed=0, executor=ex, progress=False)
    assert ex.submitted == 6
    assert _det(ev) == _det(threaded)


def test_different_base_seed_differs(threaded):
    ev = bp.evaluate("light-dark", runs=6, seed=1, executor=SyncExecutor(), progress=False)
    assert [r["seed"] for r in ev.records] == [run_seed(1, i) for i in range(6)]
    assert [r["final_true_error"] for r in ev.records] != [r["final_true_error"] for r in threaded.records]


def test_run_kwargs_are_passed_through():
    ev = bp.evaluate("light-dark", runs=3, seed=0, executor=SyncExecutor(), progress=False, max_steps=2)
    assert all(r["steps"] == 2 and r["status"] == "step_limit" for r in ev.records)
    assert ev.summary()["statuses"] == {"step_limit": 3}
    assert ev.success_rate == 0.0 and ev.reached_rate == 0.0


def test_summary(threaded):
    ev = threaded
    s = ev.summary()
    for key in (
        "scenario",
        "policy",
        "runs",
        "seed",
        "success_rate",
        "reached_rate",
        "steps_mean",
        "final_true_error_mean",
        "final_true_error_median",
        "final_estimate_error_mean",
        "control_effort_mean",
        "plan_time_ms_p50",
        "plan_time_ms_p90",
        "plan_time_ms_p99",
        "run_time_ms_mean",
        "statuses",
    ):
        assert key in s, key
    assert s["runs"] == 6 and s["scenario"] == "light-dark" and s["policy"] == "belief"
    assert 0 <= s["success_rate"] <= s["reached_rate"] <= 1
    assert s["success_rate"] == pytest.approx(np.mean([r["success"] for r in ev.records]))
    assert s["success_rate"] >= 5 / 6
    errs = [r["final_true_error"] for r in ev.records]
    assert s["final_true_error_mean"] == pytest.approx(np.mean(errs))
    assert s["final_true_error_median"] == pytest.approx(np.median(errs))
    assert 0 <= s["final_true_error_mean"] < 1
    assert s["steps_mean"] == pytest.approx(np.mean([r["steps"] for r in ev.records]))
    assert 0 < s["plan_time_ms_p50"] <= s["plan_time_ms_p90"] <= s["plan_time_ms_p99"]
    assert s["plan_time_ms_p99"] < 10_000
    assert s["run_time_ms_mean"] > 0
    assert sum(s["statuses"].values()) == 6
    assert set(s["statuses"]) <= {"goal_reached", "step_limit", "plan_failed", "filter_failed"}
    assert "success" in repr(ev)


def test_belief_beats_baseline():
    """The paper's claim: planning for information ends closer to the goal."""
    with ThreadPoolExecutor(2) as ex:
        belief = bp.evaluate("light-dark", "belief", runs=20, seed=0, executor=ex, progress=False)
        base = bp.evaluate("light-dark", "baseline", runs=20, seed=0, executor=ex, progress=False)
    sb, sn = belief.summary(), base.summary()
    assert sb["final_true_error_mean"] < sn["final_true_error_mean"]
    assert sb["success_rate"] >= sn["success_rate"]
    # Same seeds: the same true initial states, so the comparison is paired.
    assert [r["seed"] for r in belief.records] == [r["seed"] for r in base.records]
    assert all(r["policy"] == "baseline" for r in base.records)


def test_progress_bar_writes_to_stderr(capsys):
    bp.evaluate("light-dark", runs=2, seed=0, executor=SyncExecutor(), progress=True, max_steps=1)
    err = capsys.readouterr().err
    assert "2/2" in err and "light-dark/belief" in err


# -------------------------------------------------------------- bad input


@pytest.mark.parametrize("runs", [0, -1, 2.5, True])
def test_bad_runs(runs):
    ex = SyncExecutor()
    with pytest.raises(ValueError, match="runs"):
        bp.evaluate("light-dark", runs=runs, executor=ex, progress=False)
    assert ex.submitted == 0


@pytest.mark.parametrize(
    "policy, kwargs, match",
    [
        ("belief", dict(horizon_policy="x"), "horizon_policy"),
        ("belief", dict(max_steps=0), "max_steps"),
        ("belief", dict(goal_threshold=1.5), "goal_threshold"),
        ("greedy", {}, "policy"),
    ],
)
def test_bad_run_kwargs_fail_before_any_work(policy, kwargs, match):
    ex = SyncExecutor()
    with pytest.raises(ValueError, match=match):
        bp.evaluate("light-dark", policy, runs=4, executor=ex, progress=False, **kwargs)
    assert ex.submitted == 0


def test_unknown_run_kwarg_fails_before_any_work():
    ex = SyncExecutor()
    with pytest.raises(TypeError):
        bp.evaluate("light-dark", runs=4, executor=ex, progress=False, no_such_option=1)
    assert ex.submitted == 0


# -------------------------------------------------- records a user needs (issue 15, items 4 and 10)


def test_records_hold_the_paths_and_plan_statuses(threaded):
    for r in threaded.records:
        for key in ("true_path", "map_path"):
            a = r[key]
            assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (r["steps"] + 1, 2)
        assert r["true_path"].nbytes <= 8 * 2 * 201  # (steps + 1, n) float64: small per run
        assert list(r["plan_statuses"]) == ["solved"] * r["plans"]
        assert len(r["plan_steps"]) == r["plans"] and r["plan_steps"][0] == 0
    rec = threaded.records[2]
    again = bp.run("light-dark", seed=rec["seed"])
    assert np.array_equal(rec["true_path"], again.true_states)
    assert np.array_equal(rec["map_path"], again.map_estimates)
    assert rec["plan_statuses"] == again.plan_statuses


def test_collisions_recounted_from_the_records():
    from beliefplan.geometry import path_collisions

    sc = bp.load_scenario("two-walls")
    ev = bp.evaluate(sc, runs=2, seed=0, executor=SyncExecutor(), progress=False, n_particles=100, max_steps=6)
    for r in ev.records:
        assert r["true_path"].shape == (7, 2)
        recount = len({t for t, _ in path_collisions(r["true_path"], sc.obstacles)})
        assert recount == r["collisions"]


def test_options_rerun_the_evaluation(threaded):
    ev = threaded
    assert ev.options["n_particles"] == 1000 and ev.options["horizon"] == 20
    assert ev.options["horizon_policy"] == "shrinking" and ev.options["max_steps"] == 200
    assert ev.version == bp.__version__ and ev.scenario_path.endswith("light-dark.toml")
    # The TOML text is the scenario: rebuilt from it, the runs are the same.
    import tomllib

    assert tomllib.loads(ev.scenario_toml) == bp.load_scenario("light-dark").data
    small = bp.evaluate("light-dark", runs=2, seed=0, executor=SyncExecutor(), progress=False, max_steps=4)
    again = bp.evaluate(
        "light-dark", small.policy, small.runs, small.seed, executor=SyncExecutor(), progress=False, **small.options
    )
    assert _det(again) == _det(small)


def test_to_json_is_strict_json_with_the_records(threaded):
    import json

    d = json.loads(threaded.to_json(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert len(d["records"]) == 6 and d["success_rate"] == threaded.success_rate
    assert np.array_equal(np.array(d["records"][0]["true_path"]), threaded.records[0]["true_path"])
    assert d["options"]["filter"] == {"ess_threshold": 0.5, "scheme": "systematic", "roughening": 0.0}
    empty = bp.Evaluation(scenario="light-dark", policy="belief", runs=3, seed=0)
    e = json.loads(empty.to_json(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert e["success_rate"] is None and e["records"] == []


@pytest.mark.parametrize("name", bp.builtin_scenarios())
def test_toml_text_round_trips(name):
    import tomllib

    from beliefplan.evaluation import toml_text

    data = bp.load_scenario(name).data
    assert tomllib.loads(toml_text(data)) == data


def test_toml_text_quotes_keys_and_escapes_strings():
    import tomllib

    from beliefplan.evaluation import toml_text

    data = {
        "name": 'a "quoted"\nname\\',
        "x": [1.5, -2.0, 1e-300],
        "big": float("inf"),
        "t": {"odd key": True, "u": {"v": [[1, 2], [3, 4]]}},
        "arr": [{"a": 1, "sub": {"b": 2}}, {"a": 3}],
        "empty": [],
    }
    assert tomllib.loads(toml_text(data)) == data
