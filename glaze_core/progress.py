"""Run progress: step, simulated time, rate and ETA, on a terminal, in a log file, or to a callback.

- On a terminal (stderr is a TTY) one line is refreshed in place at most ``hz`` times a second.
- Elsewhere (stderr redirected to a log file, a batch job) a full line is written every
  ``log_every_s`` seconds of wall time and once at the last step, so a log shows the run advancing
  without being flooded.
- ``callback(info)`` (``Simulation.run(on_progress=...)``, a notebook's progress bar) gets a
  :class:`ProgressInfo` at most ``hz`` times a second and at the last step, whether or not
  anything is printed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class ProgressInfo:
    """Where a run stands: ``step`` of ``total`` steps, simulated ``time_s`` [s], ``rate`` [steps/s of wall
    time] and ``eta_s`` [s of wall time left; nan before the first step]."""

    step: int
    total: int
    time_s: float
    rate: float
    eta_s: float

    def line(self) -> str:
        return (f"step {self.step}/{self.total}  t = {self.time_s:.4g} s  {self.rate:.1f} steps/s  "
                f"ETA {self.eta_s:.0f} s")


class Progress:
    """Progress of a run of ``total_steps`` steps of ``dt`` [s].

    ``enabled``: ``None`` prints (a refreshed line on a TTY, a periodic line otherwise), ``False``
    prints nothing, ``True`` forces the terminal form.
    """

    def __init__(self, total_steps: int, dt: float, enabled: bool | None = None, hz: float = 4.0,
                 log_every_s: float = 30.0, callback: Callable[[ProgressInfo], None] | None = None):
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

    def info(self, step: int, now: float) -> ProgressInfo:
        elapsed = now - self.t0
        rate = step / elapsed if elapsed > 0 else 0.0
        eta = (self.total - step) / rate if rate > 0 else float("nan")
        return ProgressInfo(step, self.total, step * self.dt, rate, eta)

    def update(self, step: int) -> None:
        now = time.perf_counter()
        final = step >= self.total
        if now - self.last < self.period and not final:
            return
        self.last = now
        info = self.info(step, now)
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
        if self.mode == "tty" and self.printed:
            sys.stderr.write("\n")
            sys.stderr.flush()
