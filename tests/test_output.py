"""HDF5 snapshots: content, resolved config, and a run killed at any moment leaves a readable file."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

from glaze_core import simulate
from glaze_core.output import read_snapshots

from .conftest import small_disc


def test_snapshots_hold_fields_config_and_units(tmp_path):
    doc = small_disc(n=16, particles=100, steps=6)
    doc["output"] = {"path": str(tmp_path / "run.h5"), "every": 2, "fields": ["cell_T", "particle_T"]}
    sim = simulate(doc)
    summary = sim.run(progress=False)
    assert summary["snapshots"] == 4  # steps 0, 2, 4, 6
    config, snaps = read_snapshots(tmp_path / "run.h5")
    assert config["scene"]["builder"] == "disc" and config["simulation"]["steps"] == 6
    assert [s["step"] for s in snaps] == [0, 2, 4, 6]
    assert snaps[-1]["time"] == 60.0
    assert snaps[0]["particle_T"].shape == (100,)
    assert np.allclose(snaps[-1]["cell_T"], sim.state.cell_T.numpy())
    with h5py.File(tmp_path / "run.h5") as f:
        ds = f["snapshots/step_000002/cell_T"]
        assert ds.attrs["unit"] == "K" and ds.attrs["location"] == "cell"


def test_rerun_replaces_earlier_snapshots(tmp_path):
    for steps in (4, 2):
        doc = small_disc(n=8, steps=steps)
        doc["output"] = {"path": str(tmp_path / "run.h5"), "every": 1}
        simulate(doc).run(progress=False)
    _, snaps = read_snapshots(tmp_path / "run.h5")
    assert [s["step"] for s in snaps] == [0, 1, 2]
    assert sorted(p.name for p in (tmp_path / "run.h5.d").iterdir()) == [f"step_00000{i}.h5" for i in range(3)]


KILL_SCRIPT = """
import json, pathlib, sys, time
import h5py
from glaze_core import simulate
doc, marker, pause_at = json.loads(sys.argv[1]), pathlib.Path(sys.argv[2]), int(sys.argv[3])
create = h5py.Group.create_dataset
def create_then_pause(self, name, *args, **kwargs):
    # inside the write of snapshot pause_at, after its first dataset: say so, then wait to be killed
    ds = create(self, name, *args, **kwargs)
    if self.file.attrs.get("step", -1) == pause_at:
        self.file.flush()
        marker.write_text(self.file.filename)
        time.sleep(600)
    return ds
h5py.Group.create_dataset = create_then_pause
simulate(doc).run(progress=False)
"""


def test_killed_run_leaves_readable_file(tmp_path):
    """SIGKILL inside a snapshot write (the child pauses there and says so): the index is valid, lists every
    snapshot written before, each complete, and not the one being written (its temporary file is left)."""
    doc = small_disc(n=48, particles=2000, steps=100000, dt=1.0)
    doc["output"] = {"path": str(tmp_path / "run.h5"), "every": 1, "fields": ["cell_T", "particle_T"]}
    marker = tmp_path / "paused"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, json.dumps(doc), str(marker), "5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not marker.exists() and proc.poll() is None:
            time.sleep(0.05)
        assert marker.exists(), "the run never reached the write of snapshot 5"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    partial = Path(marker.read_text())
    assert partial.exists() and partial.name.startswith(".step_000005.h5.tmp-")  # killed mid-write
    config, snaps = read_snapshots(tmp_path / "run.h5")
    assert [s["step"] for s in snaps] == [0, 1, 2, 3, 4]
    for s in snaps:
        assert s["cell_T"].shape == (48, 48, 1) and np.isfinite(s["cell_T"]).all()
        assert s["particle_T"].shape == (2000,)
