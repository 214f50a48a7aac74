"""Scaling out (issue 15 item 8): `evaluate` on a Dask cluster and through
`beliefplan.ray_executor` gives the records of the default process pool, and
Ctrl-C cancels the queued runs there too."""

from __future__ import annotations

import functools
import math
import signal
import sys
import threading
import time
from concurrent.futures import Executor, Future

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.evaluation import EvaluationInterrupted, terminate_workers

SCENARIO, RUNS, KWARGS = "light-dark", 6, {"n_particles": 300}
TIMING = {"wall_time", "plan_times", "plan_time_mean"}  # measured, so not reproducible


def _deterministic(ev) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in ev.records]


@pytest.fixture(scope="module")
def reference():
    ev = bp.evaluate(SCENARIO, runs=RUNS, seed=3, progress=False, **KWARGS)
    assert len(ev.records) == RUNS and not ev.failed
    return ev


def _assert_same_records(ev, reference):
    assert not ev.failed and len(ev.records) == RUNS
    got, want = _deterministic(ev), _deterministic(reference)
    assert [r["seed"] for r in got] == [bp.run_seed(3, i) for i in range(RUNS)]
    numeric = ["steps", "final_true_error", "final_estimate_error", "control_effort", "plans", "collisions"]
    for g, w in zip(got, want, strict=True):
        assert all(isinstance(w[k], (int, float)) for k in numeric)
        assert g.keys() == w.keys()
        # Every field but the timings, floats bit for bit (arrays too, e.g. paths when records hold them).
        different = [k for k in w if not np.array_equal(np.asarray(g[k]), np.asarray(w[k]))]
        assert not different, f"run {w['index']}: {different} differ"


class _CtrlCOnceSubmitted(Executor):
    """Passes calls to ``inner``; once ``n`` are submitted, Ctrl-C for the main
    thread (where evaluate then waits for results) ``delay`` seconds later. Not
    during the submissions: an interrupt inside Dask's or Ray's client code
    is not what this tests."""

    def __init__(self, inner: Executor, n: int, delay: float):
        self.inner, self.n, self.delay, self.timer = inner, n, delay, None

    def submit(self, fn, /, *args, **kwargs) -> Future:
        f = self.inner.submit(fn, *args, **kwargs)
        self.n -= 1
        if self.n == 0:
            main = threading.main_thread().ident
            assert main is not None
            self.timer = threading.Timer(self.delay, signal.pthread_kill, (main, signal.SIGINT))
            self.timer.start()
        return f

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.inner.shutdown(wait=wait, cancel_futures=cancel_futures)


# Runs that never reach the goal (a goal radius of 1e-9) and stop at their step limit.
LONG = {"goal_radius": 1e-9, "horizon_policy": "receding"}


@functools.cache
def _long_run_steps(seconds: float = 0.7) -> int:
    """The step limit at which one such run takes about ``seconds`` here (the
    planner's speed is not this test's premise: 1000 steps once took 0.7 s and
    now take 0.08 s, and a fixed limit let the queue drain before Ctrl-C)."""
    t0 = time.perf_counter()
    bp.run(SCENARIO, "belief", seed=0, max_steps=500, **LONG)
    per_step = (time.perf_counter() - t0) / 500
    return max(500, min(100_000, math.ceil(seconds / per_step)))


def _interrupted_evaluation(executor: Executor, runs: int = 40):
    """Ctrl-C 1 s after the last run is submitted: ~15 s of runs still queued on two CPUs."""
    long = {**LONG, "max_steps": _long_run_steps()}
    ex = _CtrlCOnceSubmitted(executor, runs, delay=1.0)
    try:
        with pytest.raises(EvaluationInterrupted) as info:
            bp.evaluate(SCENARIO, runs=runs, executor=ex, progress=False, **long)
    finally:
        if ex.timer is not None:
            ex.timer.cancel()
    ev = info.value.evaluation
    assert ev.interrupted and len(ev.records) < runs // 2
    assert all(r["status"] == "step_limit" for r in ev.records)
    return ev


def _wait_until(cond, seconds: float) -> float:
    t0 = time.perf_counter()
    while not cond():
        assert time.perf_counter() - t0 < seconds, "timed out"
        time.sleep(0.05)
    return time.perf_counter() - t0


# --- Dask ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dask_client():
    import distributed  # in the test extra: not skipped when missing

    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


def test_dask_cluster_gives_the_default_records(dask_client, reference):
    ev = bp.evaluate(SCENARIO, runs=RUNS, seed=3, executor=dask_client.get_executor(), progress=False, **KWARGS)
    _assert_same_records(ev, reference)


def test_ctrl_c_cancels_the_queued_runs_on_dask(dask_client):
    _interrupted_evaluation(dask_client.get_executor())
    # Only the runs in progress finish; without the cancellation the queued ones would run for ~15 s.
    _wait_until(lambda: not any(dask_client.processing().values()), seconds=5)


# --- Ray -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_cpus():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield ray
    ray.shutdown()


def _idle(ray) -> bool:
    return ray.available_resources().get("CPU", 0) == 2


def test_ray_executor_gives_the_default_records(ray_cpus, reference):
    with bp.ray_executor() as ex:
        ev = bp.evaluate(SCENARIO, runs=RUNS, seed=3, executor=ex, progress=False, **KWARGS)
    _assert_same_records(ev, reference)


def test_ray_executor_results_kwargs_and_errors(ray_cpus):
    with bp.ray_executor(num_cpus=1) as ex:
        f = ex.submit(pow, 2, 10)
        assert isinstance(f, Future) and f.result(timeout=60) == 1024
        assert ex.submit(int, "ff", base=16).result(timeout=60) == 255
        err = ex.submit(int, "x").exception(timeout=60)
    # The call's own exception, not Ray's wrapper (so evaluate records "ValueError: ...").
    assert type(err) is ValueError and "invalid literal" in str(err)
    with pytest.raises(RuntimeError, match="after shutdown"):
        ex.submit(pow, 2, 3)
    with pytest.raises(ValueError, match="no_such_option"):  # a bad task option fails at once, not per run
        bp.ray_executor(no_such_option=1)


def test_ray_cancel_drops_queued_tasks_and_shutdown_cancels(ray_cpus):
    ray = ray_cpus
    ex = bp.ray_executor()
    running = [ex.submit(time.sleep, 2) for _ in range(2)]  # both CPUs
    queued = [ex.submit(time.sleep, 60) for _ in range(3)]
    _wait_until(lambda: not _idle(ray), seconds=30)
    time.sleep(0.5)  # the first two are running
    terminate_workers(ex)  # what evaluate does on Ctrl-C: shutdown(wait=False, cancel_futures=True)
    assert all(f.cancelled() for f in running + queued)
    for f in queued:  # never started: cancelled before the running ones end, not after 60 s
        with pytest.raises(ray.exceptions.TaskCancelledError):
            ray.get(f.object_ref, timeout=30)
    _wait_until(lambda: _idle(ray), seconds=15)


def test_ray_force_cancel_stops_running_tasks(ray_cpus):
    ray = ray_cpus
    with bp.ray_executor(force_cancel=True) as ex:
        fs = [ex.submit(time.sleep, 60) for _ in range(2)]
        _wait_until(lambda: not _idle(ray), seconds=30)
        t = time.perf_counter()
        assert [f.cancel() for f in fs] == [True, True]
        for f in fs:
            with pytest.raises(ray.exceptions.TaskCancelledError):
                ray.get(f.object_ref, timeout=30)
    assert time.perf_counter() - t < 30


def test_ctrl_c_cancels_the_queued_runs_on_ray(ray_cpus):
    ex = bp.ray_executor()
    _interrupted_evaluation(ex)
    t0 = time.perf_counter()
    ex.shutdown(wait=True)  # evaluate cancelled every future, so nothing is left to wait for
    assert time.perf_counter() - t0 < 1
    # ...and Ray dropped the queued tasks (~15 s of work): only the runs in progress finish.
    _wait_until(lambda: _idle(ray_cpus), seconds=5)


def test_ray_executor_without_ray_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'ray'"):
        bp.ray_executor()
