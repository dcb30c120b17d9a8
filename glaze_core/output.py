"""HDF5 output that survives a kill at any moment.

Layout for ``run.h5``:

- ``run.h5`` (the index): attributes ``config`` (the resolved scene as JSON),
  ``glaze_version``, ``device``; group ``snapshots`` holding one HDF5 *external link*
  per completed snapshot, ``step_000010 -> run.h5.d/step_000010.h5:/``; dataset-free.
- ``run.h5.d/step_NNNNNN.h5``: one file per snapshot, attributes ``step`` and ``time``
  [s], one dataset per stored field (particle fields hold the live particles only; each
  dataset's attributes give ``unit``, ``location`` and ``description``).

Each snapshot file and each new index are written to a temporary name and renamed
into place (atomic on POSIX), so a reader always sees a valid index whose links all
point at complete files: killing the run loses at most the snapshot being written.
h5py follows the links transparently: ``h5py.File("run.h5")["snapshots/step_000010/cell_T"]``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np
from pydantic import Field

from .model import StageParams
from .observers import Observer


def _atomic_h5(path: Path):
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    return tmp, h5py.File(tmp, "w")


class HDF5WriterParams(StageParams):
    path: str = Field(min_length=1, description="index file path")
    every: int = Field(1, ge=1, description="snapshot every N steps")
    fields: list[str] = Field(default_factory=list, description="fields to store (empty: all allocated)")


class HDF5Writer(Observer):
    """Writes snapshots of chosen fields every N steps to HDF5 (kill-safe, see module docs)."""

    name = "hdf5"
    Params = HDF5WriterParams
    final = True

    def __init__(self, params: HDF5WriterParams, config_json: str = "{}", version: str = ""):
        super().__init__(params)
        self.path = Path(params.path)
        self.snap_dir = self.path.with_name(self.path.name + ".d")
        self.config_json = config_json
        self.version = version
        self.steps: list[int] = []
        self.device = ""

    def on_start(self, sim) -> None:
        self.device = str(sim.device)
        self.fields = list(self.params.fields) or list(sim.state.fields)
        for name in ("particle_id", "particle_next_id"):  # ids always travel with the particles (exports, resume)
            if sim.state.has(name) and name not in self.fields:
                self.fields.append(name)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.snap_dir.mkdir(exist_ok=True)
        self._write_index()  # the new (empty) index replaces any earlier run's first ...
        for old in self.snap_dir.glob("step_*.h5"):  # ... then that run's snapshots go
            old.unlink()

    def on_step(self, sim, step: int) -> None:
        st = sim.state
        target = self.snap_dir / f"step_{step:06d}.h5"
        tmp, f = _atomic_h5(target)
        with f:
            f.attrs["step"] = step
            f.attrs["time"] = sim.time
            f.attrs["particle_count"] = int(st.particle_count.numpy()[0])
            for name in self.fields:
                spec = st.specs[name]
                data = st.live_particles(name) if spec.location == "particle" else st.fields[name].numpy()
                ds = f.create_dataset(name, data=np.ascontiguousarray(data), compression="gzip",
                                      compression_opts=1, shuffle=True)
                ds.attrs["unit"] = spec.unit
                ds.attrs["location"] = spec.location
                ds.attrs["description"] = spec.description
        os.replace(tmp, target)
        self.steps.append(step)
        self._write_index()

    def _write_index(self) -> None:
        tmp, f = _atomic_h5(self.path)
        with f:
            f.attrs["config"] = self.config_json
            f.attrs["glaze_version"] = self.version
            f.attrs["device"] = self.device
            f.attrs["format"] = "glaze-snapshots-1"
            g = f.create_group("snapshots")
            for s in self.steps:
                g[f"step_{s:06d}"] = h5py.ExternalLink(f"{self.snap_dir.name}/step_{s:06d}.h5", "/")
            f.create_dataset("steps", data=np.asarray(self.steps, dtype=np.int64))
        os.replace(tmp, self.path)

    def on_end(self, sim, summary: dict) -> None:
        summary["output"] = str(self.path)
        summary["snapshots"] = len(self.steps)


def read_snapshots(path: str | Path) -> tuple[dict, list[dict]]:
    """Read a run's index and every snapshot into memory: ``(config, [ {field: array, 'step':, 'time':} ])``."""
    out = []
    with h5py.File(path, "r") as f:
        config = json.loads(f.attrs["config"])
        for s in f["steps"][()]:
            g = f[f"snapshots/step_{int(s):06d}"]
            snap = {k: g[k][()] for k in g}
            snap["step"] = int(g.attrs["step"])
            snap["time"] = float(g.attrs["time"])
            out.append(snap)
    return config, out
