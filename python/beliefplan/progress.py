"""Progress of long commands on stderr: a bar with an ETA on a terminal, one
line now and then otherwise (a log file, a CI job, a pipe), nothing when off.

Used by :func:`beliefplan.evaluate` and ``beliefplan table``; no dependency.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Progress", "format_seconds"]


def format_seconds(s: float) -> str:
    """``12.3 s``, ``4 min 05 s``, ``2 h 03 min``."""
    if s < 60:
        return f"{s:.1f} s"
    m, sec = divmod(round(s), 60)
    if m < 60:
        return f"{m} min {sec:02d} s"
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min"


class Progress:
    """Progress of ``total`` items (runs, cells) on ``stream`` (stderr).

    Parameters
    ----------
    total : int
    label : str
        Names the work, e.g. ``"evaluate light-dark/belief"``.
    mode : bool, "bar", "lines" or None
        ``None``: a bar when the stream is a terminal, nothing otherwise
        (the library's default); ``True``: a bar on a terminal, else a line
        every ``interval`` seconds or every tenth of the work (the command
        line's default); ``False``: nothing; ``"bar"`` / ``"lines"``: that form.
    unit : str
        The items' name in the text (``runs``).
    interval : float
        Seconds between two lines in the line form (a line also marks every
        tenth of the work, and the end).
    """

    def __init__(
        self,
        total: int,
        label: str,
        mode: bool | str | None = None,
        *,
        unit: str = "runs",
        interval: float = 10.0,
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.total, self.label, self.unit, self.interval = max(int(total), 0), label, unit, interval
        self.stream = sys.stderr if stream is None else stream
        self.clock = clock
        self.done, self.note = 0, ""
        self.t0 = clock()
        self._last_line, self._last_decile, self._last_draw = self.t0, 0, float("-inf")
        self._bar_open = True  # a bar not yet drawn in full
        self._lock = threading.Lock()  # refresh() may come from another thread
        self._closed = False
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        if mode is None:
            self.form = "bar" if tty else "off"
        elif mode is True:
            self.form = "bar" if tty else "lines"
        elif mode is False:
            self.form = "off"
        elif mode in ("bar", "lines"):
            self.form = str(mode)
        else:
            raise ValueError(f"progress must be True, False, None, 'bar' or 'lines', got {mode!r}")
        # Says at once that the work started.
        if self.form == "lines":
            self._line()
        elif self.form == "bar":
            self._last_draw = clock()
            self._draw()

    @property
    def enabled(self) -> bool:
        return self.form != "off"

    def elapsed(self) -> float:
        return self.clock() - self.t0

    def eta(self) -> float | None:
        """Seconds still to go, from the mean time per item so far (None before the first)."""
        if self.done <= 0:
            return None
        return self.elapsed() / self.done * max(self.total - self.done, 0)

    def tick(self, n: int = 1) -> None:
        """``n`` more items done."""
        self.update(self.done + n)

    def update(self, done: int, note: str | None = None) -> None:
        """``done`` items done so far; ``note`` (e.g. the item in progress) is shown after the counts."""
        with self._lock:
            self._update(done, note)

    def _update(self, done: int, note: str | None) -> None:
        if self._closed:
            return
        before, self.done = self.done, min(int(done), self.total)
        if note is not None:
            self.note = note
        if self.form == "bar":
            now = self.clock()
            # Redrawn at most 10 times a second (a fast evaluation ticks thousands of times).
            if now - self._last_draw >= 0.1 or (self.done >= self.total and self._bar_open):
                self._last_draw = now
                self._draw()
        elif self.form == "lines" and self.done != before:
            decile = 10 * self.done // self.total if self.total else 10
            now = self.clock()
            if self.done >= self.total or decile > self._last_decile or now - self._last_line >= self.interval:
                self._last_decile = decile
                self._line()

    def refresh(self) -> None:
        """Nothing finished for a while: the bar's times are redrawn, a line is
        written if ``interval`` seconds passed since the last (so a slow
        evaluation is never silent for long); safe from another thread."""
        with self._lock:
            self._refresh()

    def _refresh(self) -> None:
        if self._closed or self.done >= self.total:
            return
        if self.form == "bar":
            self._last_draw = self.clock()
            self._draw()
        elif self.form == "lines" and self.clock() - self._last_line >= self.interval:
            self._line()

    def _text(self) -> str:
        text = f"{self.done}/{self.total} {self.unit}, {format_seconds(self.elapsed())} elapsed"
        eta = self.eta()
        if self.done < self.total and eta is not None:
            text += f", ETA {format_seconds(eta)}"
        if self.note and self.done < self.total:
            text += f" ({self.note})"
        return text

    def _draw(self) -> None:
        w = 30
        filled = int(w * self.done / self.total) if self.total else w
        self.stream.write(f"\r\x1b[K{self.label} [{'#' * filled}{'.' * (w - filled)}] {self._text()}")
        self._bar_open = self.done < self.total
        if not self._bar_open:
            self.stream.write("\n")
        self.stream.flush()

    def _line(self) -> None:
        self._last_line = self.clock()
        self.stream.write(f"{self.label}: {self._text()}\n")
        self.stream.flush()

    def close(self) -> None:
        """Ends a bar left unfinished (an interrupted evaluation) with a newline."""
        with self._lock:
            self._close()

    def _close(self) -> None:
        self._closed = True
        if self._bar_open and self.form == "bar" and self._last_draw > float("-inf"):
            self.stream.write("\n")
            self.stream.flush()
            self._bar_open = False
