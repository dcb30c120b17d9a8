"""Wall time of a sweep on a 2-worker LocalCluster against the same trials run one after another.

    python benchmarks/sweep_speedup.py [--steps 1000] [--rounds 1] [--workers 2]

Runs ``examples/sweeps/weather.toml`` (6 trials of the default scene) with ``--steps``
steps, alternating ``glaze sweep --sequential`` and ``glaze sweep --workers N`` for
``--rounds`` rounds (each into a fresh folder, so nothing is skipped), and prints each
wall time (the whole command: cluster start and shutdown included) and the ratio. The
trials are the same processes either way; only their scheduling differs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    text = (ROOT / "examples/sweeps/weather.toml").read_text()
    text = text.replace("steps = 2000", f"steps = {a.steps}")
    times: dict[str, list[float]] = {"sequential": [], f"{a.workers} workers": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            for mode, flags in (("sequential", ["--sequential"]), (f"{a.workers} workers", ["--workers",
                                                                                          str(a.workers)])):
                sweep = Path(tmp) / f"{r}_{mode.replace(' ', '_')}.toml"
                sweep.write_text(text.replace('out = "sweep-out/weather"', f'out = "{sweep.stem}"'))
                t0 = time.perf_counter()
                proc = subprocess.run([sys.executable, "-m", "glaze_core.cli", "sweep", str(sweep), *flags],
                                      cwd=tmp, capture_output=True, text=True)
                times[mode].append(time.perf_counter() - t0)
                if proc.returncode != 0:
                    sys.exit(f"{mode} failed:\n{proc.stderr[-3000:]}")
                print(f"round {r}: {mode:12s} {times[mode][-1]:7.1f} s   (load average {os.getloadavg()[0]:.1f})",
                      flush=True)
    seq, par = (min(v) for v in times.values())
    print(f"6 trials x {a.steps} steps on {os.cpu_count()} cores: sequential {seq:.1f} s, {a.workers} workers "
          f"{par:.1f} s (best of {a.rounds}); speed-up {seq / par:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
