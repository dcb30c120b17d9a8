"""Snapshots per second over a long run: the index is appended to, so the rate should not fall.

``python benchmarks/snapshot_rate.py [SNAPSHOTS] [OUT_FOLDER]`` runs the shipped grid-only
disc scene (``disc_grid``, on 8×8 cells, ``cell_T`` stored every step, CPU) and prints the write rate of the
first and the last 100 snapshots (the HDF5 writer's ``on_step``, timed alone).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from glaze_core import simulate
from glaze_core.config import read_document
from glaze_core.plugins import default_registry


def main(snapshots: int = 1000, folder: str | None = None) -> None:
    doc = read_document(default_registry().scenes["disc_grid"])
    doc["simulation"].update(steps=snapshots - 1, dt=1.0, device="cpu")
    doc["grid"] = {"shape": [8, 8, 1], "cell_size": 0.1 / 8}
    doc["observers"] = []
    out = Path(folder or tempfile.mkdtemp()) / "run.h5"
    doc["output"] = {"path": str(out), "every": 1, "fields": ["cell_T"]}
    sim = simulate(doc)
    writer = sim.observers[-1]
    write, times = writer.on_step, []

    def timed(s, step):
        t = time.perf_counter()
        write(s, step)
        times.append(time.perf_counter() - t)

    writer.on_step = timed
    sim.run(progress=False)
    print(f"{len(times)} snapshots to {out}: first 100 at {100 / sum(times[:100]):.0f}/s, "
          f"last 100 at {100 / sum(times[-100:]):.0f}/s, index {out.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000, sys.argv[2] if len(sys.argv) > 2 else None)
