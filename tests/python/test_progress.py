"""Issue 15, item 5: progress with an ETA, a bar on a terminal, one line now
and then otherwise, off with --quiet; for `evaluate` and `table`."""

from __future__ import annotations

import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

from beliefplan.cli import main
from beliefplan.progress import Progress, format_seconds

BIN = str(Path(sys.executable).with_name("beliefplan"))


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_lines_every_tenth_and_every_interval_with_an_eta():
    clock, out = Clock(), Stream(tty=False)
    bar = Progress(100, "evaluate", True, stream=out, clock=clock)
    assert out.getvalue() == "evaluate: 0/100 runs, 0.0 s elapsed\n"  # at once: the work started
    for i in range(1, 6):
        clock.t = float(i)
        bar.tick()
    assert out.getvalue().count("\n") == 1  # 5 % in 5 s: neither a tenth nor 10 s
    clock.t = 12.0
    bar.tick()  # 10 s since the last line
    assert out.getvalue().splitlines()[-1] == "evaluate: 6/100 runs, 12.0 s elapsed, ETA 3 min 08 s"
    clock.t = 12.3
    bar.update(40)  # a new tenth
    assert out.getvalue().splitlines()[-1] == "evaluate: 40/100 runs, 12.3 s elapsed, ETA 18.4 s"
    clock.t = 30.0
    bar.update(100)
    assert out.getvalue().splitlines()[-1] == "evaluate: 100/100 runs, 30.0 s elapsed"
    assert out.getvalue().count("\n") == 4


def test_refresh_keeps_a_slow_evaluation_from_silence():
    clock, out = Clock(), Stream(tty=False)
    bar = Progress(10, "evaluate x", True, stream=out, clock=clock)
    clock.t = 5.0
    bar.refresh()
    assert out.getvalue().count("\n") == 1
    clock.t = 10.5
    bar.refresh()  # nothing finished, but 10 s passed
    assert out.getvalue().splitlines()[-1] == "evaluate x: 0/10 runs, 10.5 s elapsed"


def test_a_bar_with_eta_on_a_terminal():
    clock, out = Clock(), Stream(tty=True)
    bar = Progress(4, "evaluate light-dark/belief", True, stream=out, clock=clock)
    clock.t = 2.0
    bar.tick()
    text = out.getvalue()
    assert "\r" in text and "\n" not in text
    assert text.endswith("[#######.......................] 1/4 runs, 2.0 s elapsed, ETA 6.0 s")
    clock.t = 2.05
    bar.tick()  # redrawn at most every 0.1 s
    assert out.getvalue() == text
    clock.t = 8.0
    bar.update(4)
    assert out.getvalue().endswith("[##############################] 4/4 runs, 8.0 s elapsed\n")


def test_an_interrupted_bar_ends_its_line():
    out = Stream(tty=True)
    bar = Progress(4, "x", None, stream=out)
    bar.tick()
    bar.close()
    assert out.getvalue().endswith("\n")
    bar.close()
    assert not out.getvalue().endswith("\n\n")


@pytest.mark.parametrize("mode, tty", [(None, False), (False, True), (False, False)])
def test_silent(mode, tty):
    out = Stream(tty=tty)
    bar = Progress(3, "x", mode, stream=out)
    bar.tick()
    bar.refresh()
    bar.update(3)
    bar.close()
    assert out.getvalue() == ""


def test_bad_mode():
    with pytest.raises(ValueError, match="progress"):
        Progress(3, "x", "sometimes")


def test_format_seconds():
    assert [format_seconds(s) for s in (0.04, 59.94, 61, 3599, 7380)] == [
        "0.0 s",
        "59.9 s",
        "1 min 01 s",
        "59 min 59 s",
        "2 h 03 min",
    ]


LINE = re.compile(r"^evaluate light-dark/belief: (\d+)/4 runs, [\d.]+ s elapsed(, ETA .+)?$")


def test_evaluate_writes_progress_lines_to_a_pipe_and_none_with_quiet():
    argv = ["evaluate", "light-dark", "--runs", "4", "--max-steps", "3", "--policy", "belief", "--workers", "2"]
    p = subprocess.run([BIN, *argv], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = [line for line in p.stderr.splitlines() if LINE.match(line)]
    counts = [int(LINE.match(line).group(1)) for line in lines]
    # A line at the start and one per finished run (each a quarter; a slow
    # machine may add lines every 10 s in between).
    assert sorted(set(counts)) == [0, 1, 2, 3, 4] and counts == sorted(counts)
    assert "ETA" in lines[1] and "ETA" not in lines[-1]
    assert "\r" not in p.stderr  # no bar drawn into a pipe
    assert "| belief |" in p.stdout
    q = subprocess.run([BIN, *argv, "--quiet"], capture_output=True, text=True, timeout=300)
    assert q.returncode == 0 and q.stderr == ""
    assert "| belief |" in q.stdout


def test_table_progress_and_quiet(capsys):
    argv = ["table", "--grid", "10:100,20:100", "--repeats", "1", "--no-platt"]
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "table: 0/2 cells, 0.0 s elapsed"
    assert err[1].startswith("table: 1/2 cells") and "ETA" in err[1] and err[1].endswith("(now K = 20, N = 100)")
    assert err[2].startswith("table: 2/2 cells") and len(err) == 3
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""
