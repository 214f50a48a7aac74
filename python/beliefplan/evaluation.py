"""Monte Carlo evaluation of closed-loop policies: independent seeded runs,
any ``concurrent.futures.Executor``, per-run records and a summary."""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import json
import math
import os
import re
import signal
import threading
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .closed_loop import PolicyName, run
from .models import ReplacedScenario
from .progress import Progress
from .scenario import Scenario, load_scenario

__all__ = [
    "Evaluation",
    "EvaluationInterrupted",
    "default_executor",
    "evaluate",
    "run_seed",
    "terminate_workers",
    "to_jsonable",
    "toml_text",
]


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
        # The paths and plan statuses, to recount collisions or inspect a failed
        # run: (steps + 1, n_x) float64 each, a few kB per run.
        "true_path": r.true_states,
        "map_path": r.map_estimates,
        "plan_steps": r.plan_steps,
        "plan_statuses": list(r.plan_statuses),
        "terminal_step": r.terminal_step,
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
        is not ``solved``), ``collisions``, ``plan_times``, ``true_path`` and
        ``map_path`` (arrays of shape (steps + 1, n_x): the true state and the
        belief's MAP at each step), ``plan_steps`` (the step each plan was
        made at), ``plan_statuses`` (each plan's solver status) and
        ``terminal_step`` (when the belief policy's terminal phase began, or
        None), ...
    failed : list of dict
        Runs that did not finish: ``index``, ``seed`` and ``error`` (the
        exception's message, e.g. a worker process that died).
    interrupted : bool
        True when Ctrl-C ended the evaluation; ``records`` holds the runs that
        had finished (see :class:`EvaluationInterrupted`).
    options : dict
        The keyword arguments of :func:`beliefplan.run` every run got, the
        defaults resolved (``n_particles``, ``horizon``, ``horizon_policy``,
        ``max_steps``, ...): ``evaluate(scenario, ev.policy, ev.runs, ev.seed,
        **ev.options)`` reruns the evaluation, on any executor.
    scenario_path, scenario_toml : str
        The scenario's file and its merged TOML (after ``extends``), the
        scenario itself.
    version : str
        The beliefplan version that ran it.
    success_rate, reached_rate : float
        Over the finished runs.

    Methods
    -------
    summary()
        The table ``beliefplan evaluate`` prints, as a dict.
    to_dict(), to_json()
        Everything above (records, failed runs, summary, what reruns it) as
        plain Python / a JSON text (``beliefplan evaluate --json``).
    """

    scenario: str
    policy: str
    runs: int
    seed: int
    records: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    interrupted: bool = False
    options: dict = field(default_factory=dict)
    scenario_path: str = ""
    scenario_toml: str = ""
    version: str = ""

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

    def to_dict(self) -> dict:
        """The summary's keys, then what reruns the evaluation (``beliefplan_version``,
        ``scenario_path``, ``scenario_toml``, ``options``), ``records`` (arrays
        as lists) and ``failed``; plain Python, ready for ``json``."""
        return {
            **self.summary(),
            "beliefplan_version": self.version,
            "scenario_path": self.scenario_path,
            "scenario_toml": self.scenario_toml,
            "options": to_jsonable(self.options),
            "records": to_jsonable(self.records),
            "failed": to_jsonable(self.failed),
        }

    def to_json(self, indent: int | None = None) -> str:
        """``to_dict()`` as strict JSON (NaN and infinities become ``null``)."""
        return json.dumps(to_jsonable(self.to_dict(), strict=True), indent=indent, allow_nan=False)

    def __repr__(self) -> str:
        s = self.summary()
        done = f"runs={self.runs}" if len(self.records) == self.runs else f"runs={len(self.records)} of {self.runs}"
        extra = (", interrupted" if self.interrupted else "") + (f", {len(self.failed)} failed" if self.failed else "")
        return (
            f"Evaluation({self.scenario!r}, policy={self.policy!r}, {done}{extra}: "
            f"success {s['success_rate']:.1%}, final true error {s['final_true_error_mean']:.4f}, "
            f"steps {s['steps_mean']:.1f}, plan p50 {s['plan_time_ms_p50']:.3f} ms)"
        )


def to_jsonable(obj: Any, strict: bool = False) -> Any:
    """``obj`` as plain Python for ``json``: arrays and NumPy scalars as lists
    and numbers, tuples as lists, dataclasses (``FilterConfig``) and objects
    with ``__getstate__`` dicts (``SqpSettings``) as dicts; ``strict``: NaN and
    infinities as None (JSON has neither)."""
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), strict)
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), strict)
    if isinstance(obj, float):
        return None if strict and not math.isfinite(obj) else obj
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v, strict) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, range, set, frozenset)):
        return [to_jsonable(v, strict) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name), strict) for f in dataclasses.fields(obj)}
    state = getattr(obj, "__getstate__", None)
    if state is not None:
        with contextlib.suppress(TypeError):
            d = state()
            if isinstance(d, dict):
                return to_jsonable(d, strict)
    return str(obj)


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    elif isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write a {type(v).__name__} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def toml_text(data: dict, _prefix: str = "") -> str:
    """``data`` (a scenario's merged TOML, ``Scenario.data``) as TOML text:
    ``tomllib.loads(toml_text(d)) == d``; arrays of tables as ``[[...]]``."""
    lines = [
        f"{_toml_key(k)} = {_toml_value(v)}"
        for k, v in data.items()
        if not isinstance(v, dict) and not _is_table_array(v)
    ]
    for k, v in data.items():
        name = _prefix + _toml_key(k)
        if isinstance(v, dict):
            lines += ["", f"[{name}]", toml_text(v, name + ".")]
        elif _is_table_array(v):
            for t in v:
                lines += ["", f"[[{name}]]", toml_text(t, name + ".")]
    return "\n".join(line for line in lines).strip("\n") + ("\n" if not _prefix else "")


def _run_options(sc: Scenario, run_kwargs: dict) -> dict:
    """The keyword arguments of :func:`run` each run gets, the defaults resolved."""
    params = inspect.signature(run).parameters
    opts = {k: p.default for k, p in params.items() if p.kind is p.KEYWORD_ONLY and k != "seed"}
    opts.update(run_kwargs)
    resolved = {
        "n_particles": sc.default_particles,
        "horizon": sc.horizon,
        "goal_radius": sc.goal_radius,
        "goal_threshold": sc.goal_threshold,
        "filter": getattr(sc, "filter", None),
    }
    for k, v in resolved.items():
        if k in opts and opts[k] is None and v is not None:
            opts[k] = v
    if "record_particles" in opts and not run_kwargs.get("record_particles"):
        del opts["record_particles"]
    return opts


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("beliefplan")
    except Exception:  # not installed as a distribution (a source tree on sys.path)
        from . import _core

        return str(_core.__version__)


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
    _quiet_manager_threads()
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            p.terminate()
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            p.join(timeout=2.0)


def _quiet_manager_threads() -> None:
    """Ctrl-C can end a process pool's worker (one still starting, before it
    ignores SIGINT) while its futures are being cancelled; CPython 3.11's
    manager thread then fails with ``InvalidStateError`` (``terminate_broken``
    sets an exception on a cancelled future) and prints a traceback after the
    one-line report. That exception of a pool's manager thread is ignored
    (installed once); every other thread exception is printed as before."""
    from concurrent.futures import InvalidStateError
    from concurrent.futures.process import _ExecutorManagerThread

    previous = threading.excepthook
    if getattr(previous, "_beliefplan_quiet", False):
        return

    def hook(args) -> None:
        if (
            isinstance(args.thread, _ExecutorManagerThread)
            and args.exc_type is not None
            and issubclass(args.exc_type, InvalidStateError)
        ):
            return
        previous(args)

    hook._beliefplan_quiet = True  # type: ignore[attr-defined]
    threading.excepthook = hook


def default_executor(max_workers: int | None = None) -> ProcessPoolExecutor:
    """The process pool ``evaluate`` uses by default (forkserver start, one
    rayon thread per worker)."""
    import multiprocessing

    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    _quiet_manager_threads()
    return ProcessPoolExecutor(
        max_workers=max_workers or os.cpu_count() or 1,
        mp_context=multiprocessing.get_context(method),
        initializer=_worker_init,
    )


def evaluate(
    scenario: Scenario | str,
    policy: PolicyName = "belief",
    runs: int = 100,
    seed: int = 0,
    executor: Executor | None = None,
    progress: bool | str | None = None,
    **run_kwargs,
) -> Evaluation:
    """Runs ``runs`` independent closed-loop episodes.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario (one made by :meth:`Scenario.replace` too: the workers get
        it as its merged TOML), a scenario file or a built-in name.
    policy : str
        ``"belief"``, ``"baseline"`` or ``"platt"`` (see :func:`beliefplan.run`).
    runs : int
        Number of episodes; run i uses seed ``run_seed(seed, i)``, so the
        results do not depend on the executor or the order runs finish in.
    seed : int
    executor : concurrent.futures.Executor, optional
        Any executor: Dask's ``distributed.Client(...).get_executor()``, or
        for Ray :func:`beliefplan.executors.ray_executor` (Ray has no
        ``concurrent.futures.Executor`` of its own). By default a process pool
        with one worker per CPU, started with ``forkserver`` (a forked copy of
        a process whose Rust thread pool is running would hang). Its workers
        import the main module again: in a script, call ``evaluate`` under
        ``if __name__ == "__main__":``.
    progress : bool, "bar", "lines" or None
        On stderr. None: a bar with the ETA on a terminal, else nothing; True:
        the bar on a terminal, else a line every 10 s and every tenth of the
        runs; False: nothing (:class:`beliefplan.progress.Progress`).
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
    _check_counts(runs, seed)
    sc = load_scenario(scenario)
    if isinstance(sc, ReplacedScenario):
        raise ValueError(
            f"evaluate rebuilds scenario {sc.name!r} from its TOML in every worker, but its models were set by "
            "Scenario.replace from Python: loop over beliefplan.run(scenario, seed=run_seed(seed, i)) instead"
        )
    # The scenario itself goes to the workers: it pickles as its merged TOML
    # and is rebuilt there (a scenario made by replace() included).
    ref = sc
    jobs = [(ref, policy, run_seed(seed, i), run_kwargs) for i in range(runs)]
    # Validate the arguments once, here, so a bad argument fails before any work is
    # submitted (one step of the first run; a bad max_steps is passed through to fail).
    ms = run_kwargs.get("max_steps", 1)
    valid_ms = isinstance(ms, (int, np.integer)) and not isinstance(ms, bool) and ms >= 1
    run(ref, policy, seed=jobs[0][2], **{**run_kwargs, "max_steps": 1 if valid_ms else ms})
    bar = Progress(runs, f"evaluate {sc.name}/{policy}", progress)
    own = executor is None
    ex = default_executor() if executor is None else executor
    records: list = [None] * runs
    errors: dict[int, BaseException] = {}

    def result(interrupted: bool = False) -> Evaluation:
        done = [{"index": i, **r} for i, r in enumerate(records) if r is not None]
        failed = [{"index": i, "seed": jobs[i][2], "error": _error_text(e)} for i, e in sorted(errors.items())]
        about = _about(sc, run_kwargs)
        return Evaluation(sc.name, policy, runs, seed, records=done, failed=failed, interrupted=interrupted, **about)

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
    _check_workers_ran(records, errors)
    return result()


def _check_counts(runs, seed) -> None:
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"runs must be a positive integer, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")


def _check_workers_ran(records: list, errors: dict) -> None:
    """Raises when every run was lost to dead worker processes (a script without the ``__main__`` guard)."""
    from concurrent.futures.process import BrokenProcessPool

    if errors and all(r is None for r in records) and all(isinstance(e, BrokenProcessPool) for e in errors.values()):
        raise RuntimeError(
            "the worker processes of the evaluation died before any run finished. Worker processes import the "
            'main module again: in a script, call evaluate() under `if __name__ == "__main__":` (or pass '
            "executor=concurrent.futures.ThreadPoolExecutor(1) to run in this process)"
        ) from next(iter(errors.values()))


def _error_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}" if str(e) else type(e).__name__


def _about(sc: Scenario, run_kwargs: dict) -> dict:
    """The fields of an :class:`Evaluation` that say how to rerun it."""
    try:
        text = toml_text(sc.data)
    except TypeError:  # a value TOML cannot hold (not from a TOML file): the path and options still say it
        text = ""
    return {
        "options": _run_options(sc, run_kwargs),
        "scenario_path": str(sc.path),
        "scenario_toml": text,
        "version": _version(),
    }


def _collect(ex: Executor, jobs: list, records: list, errors: dict, bar: Progress) -> None:
    """Submits the jobs and fills ``records`` (or ``errors``) by run index as
    they finish; on Ctrl-C cancels what is still queued and re-raises."""
    from concurrent.futures import as_completed

    futures: dict = {}
    # The progress' times kept current while no run finishes (a slow evaluation
    # is never silent for long), from a daemon thread: the main thread waits in
    # as_completed, which takes every future's lock once (concurrent.futures.wait
    # in a loop would take them per finished run, and a Ctrl-C among those
    # acquisitions could leave one held).
    stop = threading.Event()
    if bar.enabled:
        threading.Thread(target=_heartbeat, args=(bar, stop), daemon=True).start()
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
    finally:
        stop.set()
        bar.close()  # a bar left unfinished (Ctrl-C) ends its line


def _heartbeat(bar: Progress, stop: threading.Event) -> None:
    while not stop.wait(1.0):
        bar.refresh()
