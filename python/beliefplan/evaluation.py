"""Monte Carlo evaluation of closed-loop policies: independent seeded runs,
any ``concurrent.futures.Executor``, per-run records and a summary."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .closed_loop import run
from .models import ReplacedScenario
from .scenario import Scenario, load_scenario

__all__ = ["Evaluation", "EvaluationInterrupted", "default_executor", "evaluate", "run_seed", "terminate_workers"]


def run_seed(base_seed: int, index: int) -> int:
    """The seed of run ``index`` of an evaluation seeded with ``base_seed``
    (independent streams through ``numpy.random.SeedSequence``).

    Parameters
    ----------
    base_seed, index : int

    Returns
    -------
    int
        The seed :func:`evaluate` passes to :func:`beliefplan.run` for that run.
    """
    return int(np.random.SeedSequence([base_seed, index]).generate_state(1, dtype=np.uint32)[0])


def _worker_init():
    # One rayon thread per worker process: the pool already spreads runs over the CPUs.
    os.environ["RAYON_NUM_THREADS"] = "1"
    # Ctrl-C at a terminal reaches the whole process group: the main process
    # handles it (cancels the queued runs, ends the workers); a worker that
    # took it too would print a traceback per run and could leave the pool hung.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _one_run(args):
    scenario_ref, policy, seed, kwargs = args
    r = run(scenario_ref, policy, seed=seed, **kwargs)
    return {
        "seed": seed,
        "policy": policy,
        "status": r.status,
        "reached": r.reached,
        "success": r.success,
        "steps": r.steps,
        "final_true_error": r.final_true_error,
        "final_estimate_error": r.final_estimate_error,
        "control_effort": r.control_effort,
        "plans": len(r.plans),
        "unconverged_plans": r.unconverged_plans,
        "collisions": r.collisions,
        "plan_time_mean": float(np.mean(r.plan_times)) if len(r.plan_times) else float("nan"),
        "plan_times": r.plan_times.tolist(),
        "wall_time": r.wall_time,
        "message": r.message,
    }


@dataclass(repr=False)
class Evaluation:
    """The outcome of :func:`evaluate`.

    Attributes
    ----------
    scenario, policy : str
    runs, seed : int
    records : list of dict
        One per finished run, in run order: ``index`` (the run's number),
        ``seed``, ``status``, ``success``, ``reached``, ``steps``,
        ``final_true_error``, ``final_estimate_error``, ``control_effort``,
        ``plans``, ``unconverged_plans`` (plans executed whose solver status
        is not ``solved``), ``collisions``, ``plan_times``, ...
    failed : list of dict
        Runs that did not finish: ``index``, ``seed`` and ``error`` (the
        exception's message, e.g. a worker process that died).
    interrupted : bool
        True when Ctrl-C ended the evaluation; ``records`` holds the runs that
        had finished (see :class:`EvaluationInterrupted`).
    success_rate, reached_rate : float
        Over the finished runs.

    Methods
    -------
    summary()
        The table ``beliefplan evaluate`` prints, as a dict.
    """

    scenario: str
    policy: str
    runs: int
    seed: int
    records: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    interrupted: bool = False

    def _col(self, key):
        return np.array([r[key] for r in self.records], dtype=float)

    def _mean(self, key) -> float:
        return float(np.mean(self._col(key))) if self.records else float("nan")

    @property
    def success_rate(self) -> float:
        return float(np.mean(self._col("success"))) if self.records else float("nan")

    @property
    def reached_rate(self) -> float:
        return float(np.mean(self._col("reached"))) if self.records else float("nan")

    def summary(self) -> dict:
        """Success rate, steps, true distance to the goal at the stop, the
        belief's error at the stop (MAP vs true state), control effort, plan
        time percentiles (ms)."""
        pt = np.concatenate([np.array(r["plan_times"]) for r in self.records]) if self.records else np.zeros(0)

        def q(a: np.ndarray, p: float) -> float:
            return float(np.percentile(a, p)) if len(a) else float("nan")

        return {
            "scenario": self.scenario,
            "policy": self.policy,
            "runs": self.runs,
            "finished_runs": len(self.records),
            "failed_runs": len(self.failed),
            "interrupted": self.interrupted,
            "seed": self.seed,
            "success_rate": self.success_rate,
            "reached_rate": self.reached_rate,
            "steps_mean": self._mean("steps"),
            "final_true_error_mean": self._mean("final_true_error"),
            "final_true_error_median": float(np.median(self._col("final_true_error")))
            if self.records
            else float("nan"),
            "final_estimate_error_mean": self._mean("final_estimate_error"),
            "control_effort_mean": self._mean("control_effort"),
            "runs_with_collision": int(np.sum(self._col("collisions") > 0)),
            "plans": int(np.sum(self._col("plans"))) if self.records else 0,
            "unconverged_plans": int(np.sum(self._col("unconverged_plans"))) if self.records else 0,
            "plan_time_ms_p50": q(pt, 50) * 1e3,
            "plan_time_ms_p90": q(pt, 90) * 1e3,
            "plan_time_ms_p99": q(pt, 99) * 1e3,
            "run_time_ms_mean": self._mean("wall_time") * 1e3,
            "statuses": {
                s: sum(r["status"] == s for r in self.records) for s in sorted({r["status"] for r in self.records})
            },
        }

    def __repr__(self) -> str:
        s = self.summary()
        done = f"runs={self.runs}" if len(self.records) == self.runs else f"runs={len(self.records)} of {self.runs}"
        extra = (", interrupted" if self.interrupted else "") + (f", {len(self.failed)} failed" if self.failed else "")
        return (
            f"Evaluation({self.scenario!r}, policy={self.policy!r}, {done}{extra}: "
            f"success {s['success_rate']:.1%}, final true error {s['final_true_error_mean']:.4f}, "
            f"steps {s['steps_mean']:.1f}, plan p50 {s['plan_time_ms_p50']:.3f} ms)"
        )


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during :func:`evaluate`: the queued runs were
    cancelled; ``evaluation`` holds the runs that had finished
    (``interrupted`` True). A ``KeyboardInterrupt``, so code that does not
    catch it stops as on any Ctrl-C."""

    def __init__(self, evaluation: Evaluation):
        super().__init__(f"interrupted after {len(evaluation.records)} of {evaluation.runs} runs")
        self.evaluation = evaluation


def terminate_workers(executor: Executor) -> None:
    """Cancels an executor's queued work and, for a process pool, ends its
    worker processes now (the runs in progress are lost; used on Ctrl-C)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            p.terminate()
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            p.join(timeout=2.0)


def default_executor(max_workers: int | None = None) -> ProcessPoolExecutor:
    """The process pool ``evaluate`` uses by default (forkserver start, one
    rayon thread per worker)."""
    import multiprocessing

    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(
        max_workers=max_workers or os.cpu_count() or 1,
        mp_context=multiprocessing.get_context(method),
        initializer=_worker_init,
    )


class _Progress:
    """A one-line progress bar on a terminal, silent otherwise."""

    def __init__(self, total: int, label: str, enabled: bool | None):
        self.total, self.label, self.done, self.t0 = total, label, 0, time.perf_counter()
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def tick(self):
        self.done += 1
        if self.enabled:
            w = 30
            filled = int(w * self.done / self.total)
            rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
            sys.stderr.write(
                f"\r{self.label} [{'#' * filled}{'.' * (w - filled)}] {self.done}/{self.total} ({rate:.1f} runs/s)"
            )
            if self.done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


def evaluate(
    scenario: Scenario | str,
    policy: str = "belief",
    runs: int = 100,
    seed: int = 0,
    executor: Executor | None = None,
    progress: bool | None = None,
    **run_kwargs,
) -> Evaluation:
    """Runs ``runs`` independent closed-loop episodes.

    Parameters
    ----------
    scenario : Scenario or str
        Workers load the scenario from its file: pass a scenario file or
        name, not an object changed after loading.
    policy : str
        ``"belief"``, ``"baseline"`` or ``"platt"`` (see :func:`beliefplan.run`).
    runs : int
        Number of episodes; run i uses seed ``run_seed(seed, i)``, so the
        results do not depend on the executor or the order runs finish in.
    seed : int
    executor : concurrent.futures.Executor, optional
        Any executor (Dask's and Ray's work too). By default a process pool
        with one worker per CPU, started with ``forkserver`` (a forked copy of
        a process whose Rust thread pool is running would hang). Its workers
        import the main module again: in a script, call ``evaluate`` under
        ``if __name__ == "__main__":``.
    progress : bool, optional
        A progress bar on stderr (None: only when stderr is a terminal).
    **run_kwargs
        Passed to :func:`beliefplan.run` (``n_particles``, ``horizon``,
        ``horizon_policy``, ``max_steps``, ...).

    Returns
    -------
    Evaluation
        Per-run records and ``summary()``: success and reach rates, steps,
        final true and estimate errors, control effort, collisions, plan-time
        percentiles. A run that raised, or whose worker process died (the OOM
        killer), is in ``failed`` with its seed and the error; the others are
        kept.

    Raises
    ------
    EvaluationInterrupted
        On Ctrl-C: the queued runs are cancelled (and the default pool's
        workers ended at once); the exception's ``evaluation`` holds the runs
        that had finished.
    RuntimeError
        When the worker processes die before any run finishes (in a script
        without the ``__main__`` guard, for example).
    """
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"runs must be a positive integer, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    sc = load_scenario(scenario)
    if isinstance(sc, ReplacedScenario):
        raise ValueError(
            f"evaluate loads scenario {sc.name!r} from its file in every run, but its models were set by "
            "Scenario.replace: loop over beliefplan.run(scenario, seed=run_seed(seed, i)) instead"
        )
    ref = str(sc.path)  # workers load the scenario from its file (core objects do not pickle)
    jobs = [(ref, policy, run_seed(seed, i), run_kwargs) for i in range(runs)]
    # Validate the arguments once, here, so a bad argument fails before any work is
    # submitted (one step of the first run; a bad max_steps is passed through to fail).
    ms = run_kwargs.get("max_steps", 1)
    valid_ms = isinstance(ms, (int, np.integer)) and not isinstance(ms, bool) and ms >= 1
    run(ref, policy, seed=jobs[0][2], **{**run_kwargs, "max_steps": 1 if valid_ms else ms})
    bar = _Progress(runs, f"{sc.name}/{policy}", progress)
    own = executor is None
    ex = default_executor() if executor is None else executor
    records: list = [None] * runs
    errors: dict[int, BaseException] = {}

    def result(interrupted: bool = False) -> Evaluation:
        done = [{"index": i, **r} for i, r in enumerate(records) if r is not None]
        failed = [{"index": i, "seed": jobs[i][2], "error": _error_text(e)} for i, e in sorted(errors.items())]
        return Evaluation(sc.name, policy, runs, seed, records=done, failed=failed, interrupted=interrupted)

    try:
        _collect(ex, jobs, records, errors, bar)
    except KeyboardInterrupt:
        if own:
            terminate_workers(ex)
            own = False
        raise EvaluationInterrupted(result(interrupted=True)) from None
    finally:
        if own:
            ex.shutdown(cancel_futures=True)
    from concurrent.futures.process import BrokenProcessPool

    if errors and all(r is None for r in records) and all(isinstance(e, BrokenProcessPool) for e in errors.values()):
        raise RuntimeError(
            "the worker processes of the evaluation died before any run finished. Worker processes import the "
            'main module again: in a script, call evaluate() under `if __name__ == "__main__":` (or pass '
            "executor=concurrent.futures.ThreadPoolExecutor(1) to run in this process)"
        ) from next(iter(errors.values()))
    return result()


def _error_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}" if str(e) else type(e).__name__


def _collect(ex: Executor, jobs: list, records: list, errors: dict, bar: _Progress) -> None:
    """Submits the jobs and fills ``records`` (or ``errors``) by run index as
    they finish; on Ctrl-C cancels what is still queued and re-raises."""
    from concurrent.futures import as_completed

    futures: dict = {}
    try:
        for i, job in enumerate(jobs):
            futures[ex.submit(_one_run, job)] = i
        for f in as_completed(futures):
            i = futures[f]
            try:
                records[i] = f.result()
            except Exception as e:  # a run's failure is recorded, the others kept
                errors[i] = e
            bar.tick()
    except KeyboardInterrupt:
        for f in futures:
            f.cancel()
        raise
