"""Executors for :func:`beliefplan.evaluate` beyond the default process pool.

Dask needs nothing from here: ``distributed.Client.get_executor()`` is a
``concurrent.futures.Executor``::

    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=4, threads_per_worker=1) as cluster, Client(cluster) as client:
        ev = bp.evaluate("light-dark", runs=1000, executor=client.get_executor())

(or ``Client("tcp://scheduler:8786")`` for a running cluster). Ray has no
``concurrent.futures.Executor``; :func:`ray_executor` is one::

    with bp.ray_executor() as ex:  # starts Ray unless it is up; address="auto" / "ray://head:10001" for a cluster
        ev = bp.evaluate("light-dark", runs=1000, executor=ex)

The records do not depend on the executor: run i is seeded with
``run_seed(seed, i)`` wherever it runs. The workers need beliefplan
installed (the same version), as with any executor.
"""

from __future__ import annotations

import contextlib
import importlib
import threading
from concurrent.futures import Executor, Future
from concurrent.futures import wait as wait_futures
from typing import Any

__all__ = ["RayExecutor", "ray_executor"]

_RAY_MISSING = "beliefplan.ray_executor needs Ray, which is not installed: pip install 'ray' (or 'beliefplan[ray]')"


def _import_ray() -> Any:
    try:
        return importlib.import_module("ray")
    except ImportError as e:
        raise ImportError(_RAY_MISSING) from e


def _call(fn, args, kwargs):
    # The Ray task: a module-level function, so workers import it by name.
    return fn(*args, **kwargs)


_remote_call: Any = None  # ray.remote(_call), made on first use (ray is imported lazily)
_remote_lock = threading.Lock()


def _remote(ray: Any) -> Any:
    global _remote_call
    with _remote_lock:
        if _remote_call is None:
            _remote_call = ray.remote(_call)
        return _remote_call


class _RayFuture(Future):
    """A ``concurrent.futures.Future`` completed from a Ray ``ObjectRef``.

    It stays pending until the task's result arrives (``running()`` is
    False while Ray runs it), so ``cancel()`` succeeds until then: the
    future is cancelled at once and ``ray.cancel`` is called on the task (a
    queued task never starts; a running one is interrupted when Ray can,
    often only as it finishes, or its worker killed with ``force=True``)."""

    def __init__(self, ray: Any, ref: Any, force_cancel: bool):
        super().__init__()
        self._ray, self._force = ray, force_cancel
        self.object_ref = ref  # the Ray ObjectRef of the task

    def cancel(self) -> bool:
        if not super().cancel():
            return False
        with contextlib.suppress(Exception):  # Ray already shut down, or the task already finished
            self._ray.cancel(self.object_ref, force=self._force)
        return True

    def _settle(self, done: Future) -> None:
        """Copies the result (or exception) of ``ObjectRef.future()`` here."""
        if not self.set_running_or_notify_cancel():
            return  # cancelled first
        try:
            self.set_result(done.result())
        except BaseException as e:  # the task's error, as ray.get raises it
            self.set_exception(_unwrap(self._ray, e))


def _unwrap(ray: Any, e: BaseException) -> BaseException:
    """The exception the task raised (``ray.get`` wraps it in a
    ``RayTaskError``, whose text holds the remote traceback); Ray's own errors
    (a worker that died, a cancelled task) are kept as they are."""
    cause = getattr(e, "cause", None)
    if isinstance(e, ray.exceptions.RayTaskError) and isinstance(cause, BaseException):
        return cause
    return e


class RayExecutor(Executor):
    """A ``concurrent.futures.Executor`` whose ``submit(fn, *args, **kwargs)``
    runs ``fn(*args, **kwargs)`` as a Ray task. Make one with
    :func:`ray_executor`."""

    def __init__(self, ray: Any, options: dict[str, Any], force_cancel: bool = False):
        self._ray, self._force = ray, force_cancel
        self._remote = _remote(ray).options(**options) if options else _remote(ray)  # bad options fail here
        self._lock = threading.Lock()
        self._pending: set[Future] = set()
        self._shutdown = False

    def submit(self, fn, /, *args, **kwargs) -> Future:
        with self._lock:
            if self._shutdown:
                raise RuntimeError("cannot schedule new futures after shutdown")
        # Not under the lock: Ray's thread that completes futures takes it (in _forget).
        ref = self._remote.remote(fn, args, kwargs)
        fut = _RayFuture(self._ray, ref, self._force)
        with self._lock:
            self._pending.add(fut)
        fut.add_done_callback(self._forget)
        ref.future().add_done_callback(fut._settle)
        return fut

    def _forget(self, fut: Future) -> None:
        with self._lock:
            self._pending.discard(fut)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """No new submissions; ``cancel_futures`` cancels every task not yet
        finished (queued or running); ``wait`` waits for the rest. Ray itself
        stays up (``ray.shutdown()`` ends it)."""
        with self._lock:
            self._shutdown = True
            pending = list(self._pending)
        if cancel_futures:
            for f in pending:
                f.cancel()
        if wait:
            wait_futures(pending)


def ray_executor(
    address: str | None = None, *, force_cancel: bool = False, init_kwargs: dict | None = None, **options: Any
) -> RayExecutor:
    """A ``concurrent.futures.Executor`` running each call as a Ray task, for
    ``beliefplan.evaluate(..., executor=ray_executor())``.

    Parameters
    ----------
    address : str, optional
        When Ray is not yet initialised in this process: ``ray.init(address)``
        (None starts a local Ray, or joins the cluster ``RAY_ADDRESS`` names;
        ``"auto"`` a running local cluster; ``"ray://host:10001"`` a remote one).
        Ray stays up after the executor's ``shutdown``; ``ray.shutdown()``
        ends it.
    force_cancel : bool
        ``Future.cancel()`` (which ``evaluate`` calls on Ctrl-C) cancels the
        future at once and the Ray task with ``ray.cancel``: a queued task
        never runs; a running one is interrupted when Ray can (for a task in
        compiled code, often only as it finishes) or, with True, its worker
        process is killed (Ray starts a new one).
    init_kwargs : dict, optional
        More arguments for ``ray.init`` (``num_cpus``, ``runtime_env``, ...).
    **options
        Ray task options for every call (``num_cpus``, ``max_retries``,
        ``memory``, ...), as ``ray.remote(...).options(**options)`` takes them.

    Returns
    -------
    RayExecutor
        ``submit`` returns ``concurrent.futures.Future`` objects (each with the
        task's ``object_ref``); an exception the call raised is re-raised by
        ``result()`` as itself, not wrapped in ``RayTaskError``.

    Raises
    ------
    ImportError
        When Ray is not installed (``pip install 'ray'``).

    Examples
    --------
    >>> import beliefplan as bp  # doctest: +SKIP
    >>> with bp.ray_executor(num_cpus=1) as ex:  # doctest: +SKIP
    ...     ev = bp.evaluate("light-dark", runs=1000, executor=ex)
    """
    ray = _import_ray()
    if not ray.is_initialized():
        ray.init(address=address, **(init_kwargs or {}))
    return RayExecutor(ray, options, force_cancel=force_cancel)
