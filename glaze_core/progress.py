"""Run progress: step, simulated time, rate and ETA, on a terminal, in a log file, or to a callback.

- On a terminal (stderr is a TTY) one line is refreshed in place at most ``hz`` times a second.
- Elsewhere (stderr redirected to a log file, a batch job) a full line is written every
  ``log_every_s`` seconds of wall time and once at the last step, so a log shows the run advancing
  without being flooded.
- ``callback(info)`` (``Simulation.run(on_progress=...)``, a notebook's progress bar) gets a
  :class:`ProgressInfo` at most ``hz`` times a second and at the last step, whether or not
  anything is printed.

The first step of a run loads its kernels, and compiles those not yet in Warp's cache (minutes on a
CPU the first time): a printing progress says so once, when that step has taken ``notice_after_s``,
and the rate and ETA leave that step out. They are the rate over the last ``window_s`` seconds of wall
time, so a run that slows down as its ice grows is not promised an ETA from its fast start.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class ProgressInfo:
    """Where a run stands: ``step`` of ``total`` steps, simulated ``time_s`` [s], ``rate`` [steps/s of wall
    time, over the recent window, the first step left out] and ``eta_s`` [s of wall time left; nan until a
    step after the first has run]."""

    step: int
    total: int
    time_s: float
    rate: float
    eta_s: float

    def line(self) -> str:
        rate = f"{self.rate:.3g} steps/s" if self.rate > 0 else "– steps/s"
        return f"step {self.step}/{self.total}  t = {self.time_s:.4g} s  {rate}  ETA {duration(self.eta_s)}"


def duration(seconds: float) -> str:
    """``42 s``, ``12 min``, ``3.4 h``; ``–`` when unknown."""
    if not math.isfinite(seconds):
        return "–"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


COMPILING = ("compiling the scene's kernels (the first run on this machine: minutes on a CPU; they are cached "
             "for the next run)")
"""Said once, on stderr, when a printing run's first step is still busy after ``notice_after_s``."""


class Progress:
    """Progress of a run of ``total_steps`` steps of ``dt`` [s].

    ``enabled``: ``None`` prints (a refreshed line on a TTY, a periodic line otherwise), ``False``
    prints nothing, ``True`` forces the terminal form.
    """

    def __init__(self, total_steps: int, dt: float, enabled: bool | None = None, hz: float = 4.0,
                 log_every_s: float = 30.0, callback: Callable[[ProgressInfo], None] | None = None,
                 window_s: float = 30.0, notice_after_s: float = 2.0):
        self.total = total_steps
        self.dt = dt
        tty = sys.stderr.isatty()
        self.mode = "off" if enabled is False else "tty" if (enabled or tty) else "log"
        self.period = 1.0 / hz
        self.log_every = log_every_s
        self.callback = callback
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.last_log = self.t0
        self.printed = False
        self.window = window_s
        self.samples: deque[tuple[float, int]] = deque()  # (wall time, step) from the end of the first step on
        self.notice_after = notice_after_s
        self._notice: threading.Timer | None = None

    def first_step(self, step: int) -> None:
        """Before the run's first step (``step``, 1 or the one after a checkpoint): from ``notice_after_s`` on,
        say once that the kernels are compiling, if this progress prints."""
        self.first = step
        if self.mode != "off" and self._notice is None:
            self._notice = threading.Timer(self.notice_after, self._say_compiling)
            self._notice.daemon = True
            self._notice.start()

    def _say_compiling(self) -> None:
        sys.stderr.write(("\r" if self.mode == "tty" else "") + COMPILING + "\n")
        sys.stderr.flush()

    def _stop_notice(self) -> None:
        if self._notice is not None:
            self._notice.cancel()

    def info(self, step: int, now: float) -> ProgressInfo:
        """Rate and ETA from the oldest kept sample (the newest one at least ``window_s`` old, or the end of the
        first step while the run is younger): never the first step's compile time."""
        rate, eta = 0.0, float("nan")
        if self.samples:
            t_then, s_then = self.samples[0]
            if step > s_then and now > t_then:
                rate = (step - s_then) / (now - t_then)
                eta = (self.total - step) / rate
        if step >= self.total:
            eta = 0.0
        return ProgressInfo(step, self.total, step * self.dt, rate, eta)

    def _sample(self, step: int, now: float) -> None:
        if not self.samples:
            self._stop_notice()
        if not self.samples or now - self.samples[-1][0] >= 0.25 * self.period:
            self.samples.append((now, step))
        while len(self.samples) > 1 and now - self.samples[1][0] >= self.window:
            self.samples.popleft()

    def update(self, step: int) -> None:
        now = time.perf_counter()
        final = step >= self.total
        first = not self.samples
        info = self.info(step, now)
        self._sample(step, now)
        if first and not final:
            return  # the first step's end is the rates' start: nothing to tell yet
        if now - self.last < self.period and not final:
            return
        self.last = now
        if self.callback is not None:
            self.callback(info)
        if self.mode == "tty":
            sys.stderr.write(f"\r{info.line()}   ")
            sys.stderr.flush()
            self.printed = True
        elif self.mode == "log" and (final or now - self.last_log >= self.log_every):
            self.last_log = now
            sys.stderr.write(info.line() + "\n")
            sys.stderr.flush()

    def close(self) -> None:
        self._stop_notice()
        if self.mode == "tty" and self.printed:
            sys.stderr.write("\n")
            sys.stderr.flush()
