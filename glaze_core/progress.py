"""Run progress on a terminal: step, simulated time, rate and ETA; silent when not a TTY."""

from __future__ import annotations

import sys
import time


class Progress:
    """Minimal progress line on stderr, refreshed at most ``hz`` times per second."""

    def __init__(self, total_steps: int, dt: float, enabled: bool | None = None, hz: float = 4.0):
        self.total = total_steps
        self.dt = dt
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.period = 1.0 / hz
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, step: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.last < self.period and step < self.total:
            return
        self.last = now
        elapsed = now - self.t0
        rate = step / elapsed if elapsed > 0 else 0.0
        eta = (self.total - step) / rate if rate > 0 else float("nan")
        sys.stderr.write(f"\rstep {step}/{self.total}  t = {step * self.dt:.4g} s  {rate:.1f} steps/s  "
                         f"ETA {eta:.0f} s   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
