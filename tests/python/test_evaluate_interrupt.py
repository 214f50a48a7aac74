"""Ctrl-C and a killed worker during `beliefplan evaluate` (issue 13 items 2
and 3): the evaluation stops at once with exit 130 and one line, or goes on
without the dead worker's runs; the runs that finished are kept (and written
to --json), the failed ones are named by seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import beliefplan as bp
from beliefplan.evaluation import Evaluation, run_seed

BIN = Path(sys.executable).with_name("beliefplan")

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals and /proc")


def _start(tmp_path, runs: int, *extra: str) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "ev.json"
    cmd = [str(BIN), "evaluate", "light-dark", "--runs", str(runs), "--policy", "belief", "--json", str(out), *extra]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    return p, out


def _wait_for_workers(p: subprocess.Popen, seconds: float = 30.0) -> list[int]:
    """The pool's worker processes (children of the forkserver, a child of `p`), once they run."""
    deadline = time.time() + seconds
    while time.time() < deadline:
        servers = [c for c in _children(p.pid) if b"forkserver" in Path(f"/proc/{c}/cmdline").read_bytes()]
        workers = [w for s in servers for w in _children(s)]
        if workers:
            time.sleep(1.5)  # let some runs finish
            return workers
        time.sleep(0.1)
    raise AssertionError("no worker process started")


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                out.append(int(d))
    return out


def _check_records(out: Path, runs: int) -> dict:
    (entry,) = json.loads(out.read_text())
    recs, failed = entry["records"], entry["failed"]
    assert entry["finished_runs"] == len(recs)
    for r in recs + failed:
        assert r["seed"] == run_seed(0, r["index"])
    assert len({r["index"] for r in recs + failed}) == len(recs) + len(failed) <= runs
    return entry


@pytest.mark.parametrize("group", [True, False], ids=["process-group", "main-process-only"])
def test_ctrl_c_stops_at_once_keeps_the_finished_runs(tmp_path, group):
    runs = 3000
    p, out = _start(tmp_path, runs)
    _wait_for_workers(p)
    t0 = time.time()
    if group:
        os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    else:
        os.kill(p.pid, signal.SIGINT)
    try:
        stdout, stderr = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        raise AssertionError("evaluate did not stop within 20 s of Ctrl-C") from None
    assert time.time() - t0 < 20
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("beliefplan: interrupted:") and f"of {runs})" in last
    entry = _check_records(out, runs)
    assert entry["interrupted"] is True
    assert 0 < entry["finished_runs"] < runs
    assert "| belief |" in stdout


def test_a_killed_worker_loses_only_its_runs(tmp_path):
    runs = 3000
    p, out = _start(tmp_path, runs)
    workers = _wait_for_workers(p)
    os.kill(workers[0], signal.SIGKILL)  # as the OOM killer does
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 1, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert "runs failed (belief seed" in last and "BrokenProcessPool" in last
    entry = _check_records(out, runs)
    assert entry["finished_runs"] > 0 and entry["failed_runs"] > 0
    assert entry["finished_runs"] + entry["failed_runs"] == runs
    assert entry["interrupted"] is False


def test_an_evaluation_without_finished_runs_summarises_to_nan():
    ev = Evaluation(scenario="light-dark", policy="belief", runs=3, seed=0, records=[], interrupted=True)
    s = ev.summary()
    assert s["finished_runs"] == 0 and s["interrupted"] is True
    assert np.isnan(s["success_rate"]) and np.isnan(s["steps_mean"])
    assert "runs=0 of 3, interrupted" in repr(ev)


def test_a_run_that_raises_is_recorded_and_the_others_kept():
    from concurrent.futures import ThreadPoolExecutor

    class OneRunFails(ThreadPoolExecutor):
        """Runs every job, but the second raises (as a run hitting a bug would)."""

        submitted = 0

        def submit(self, fn, *args, **kwargs):
            OneRunFails.submitted += 1
            if OneRunFails.submitted == 2:

                def boom(*_a, **_k):
                    raise RuntimeError("boom")

                return super().submit(boom, *args, **kwargs)
            return super().submit(fn, *args, **kwargs)

    with OneRunFails(1) as ex:
        ev = bp.evaluate("light-dark", runs=3, executor=ex, max_steps=2)
    assert [r["index"] for r in ev.records] == [0, 2]
    assert ev.failed == [{"index": 1, "seed": run_seed(0, 1), "error": "RuntimeError: boom"}]
    assert ev.summary()["failed_runs"] == 1 and "1 failed" in repr(ev)
