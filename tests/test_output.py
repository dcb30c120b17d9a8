"""HDF5 snapshots: content, resolved config, keep_last, and that no run loses another's output
(a failed run keeps the previous one; kill -9 at random moments leaves no temporary file and
loses no completed snapshot)."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from glaze_core import simulate
from glaze_core.errors import GlazeError
from glaze_core.output import TMP_MARK, atomic_file, read_snapshots

from .conftest import small_disc


def _temporaries(folder):
    return [p for p in folder.rglob("*") if TMP_MARK in p.name]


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
        assert list(f["steps"][()]) == [0, 2, 4, 6]


def _run(tmp_path, steps, **output):
    doc = small_disc(n=8, steps=steps)
    doc["output"] = {"path": str(tmp_path / "run.h5"), "every": 1, **output}
    return simulate(doc).run(progress=False)


def test_rerun_replaces_the_earlier_run_once_it_has_a_snapshot(tmp_path):
    _run(tmp_path, 4)
    _run(tmp_path, 2)
    _, snaps = read_snapshots(tmp_path / "run.h5")
    assert [s["step"] for s in snaps] == [0, 1, 2]
    (run_dir,) = (tmp_path / "run.h5.d").iterdir()  # the first run's folder is gone
    assert sorted(p.name for p in run_dir.iterdir()) == [".glaze-run", *(f"step_00000{i}.h5" for i in range(3))]
    assert not _temporaries(tmp_path)


def test_a_run_failing_before_its_first_snapshot_keeps_the_previous_run(tmp_path):
    _run(tmp_path, 3)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    doc = small_disc(n=8, steps=3)
    doc["output"] = {"path": str(tmp_path / "run.h5"), "every": 1, "fields": ["cell_T"]}
    sim = simulate(doc)

    def boom(*_):
        raise RuntimeError("disk on fire")

    sim.observers[-1].on_step = boom  # the writer fails on its first snapshot
    with pytest.raises(GlazeError, match="observer hdf5 raised RuntimeError: disk on fire"):
        sim.run(progress=False)
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before and len(list((tmp_path / "run.h5.d").iterdir())) == 1  # its empty folder is gone


def test_keep_last_keeps_the_newest_snapshots(tmp_path):
    summary = _run(tmp_path, 6, keep_last=2)
    _, snaps = read_snapshots(tmp_path / "run.h5")
    assert [s["step"] for s in snaps] == [5, 6] and summary["snapshots"] == 2
    (run_dir,) = (tmp_path / "run.h5.d").iterdir()
    assert sorted(p.name for p in run_dir.iterdir()) == [".glaze-run", "step_000005.h5", "step_000006.h5"]


def test_atomic_file_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")
    with pytest.raises(ZeroDivisionError), atomic_file(target) as f:
        f.write(b"new")
        1 / 0
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]
    with atomic_file(target) as f:
        f.write(b"new")
    assert target.read_bytes() == b"new" and list(tmp_path.iterdir()) == [target]


def test_read_snapshots_refuses_links_out_of_its_folder(tmp_path):
    _run(tmp_path, 1)
    secret = tmp_path / "secret.h5"
    with h5py.File(secret, "w") as f:
        f["data"] = np.arange(3)
        f.attrs["time"] = 0.0
    with h5py.File(tmp_path / "run.h5", "r+") as f:
        del f["snapshots/step_000001"]
        f["snapshots/step_000001"] = h5py.ExternalLink(str(secret), "/")
    with pytest.raises(GlazeError, match="points outside"):
        read_snapshots(tmp_path / "run.h5")
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["steps"] = np.arange(3)
    with pytest.raises(GlazeError, match="not a glaze snapshot index"):
        read_snapshots(plain)


TRIALS = 28


def test_kill_9_at_random_moments_loses_nothing(tmp_path):
    """28 runs to one path, each SIGKILLed at a random moment while writing a snapshot every
    step: afterwards the index is readable, every snapshot it lists is complete, every
    snapshot it listed before the kill is still there, and no temporary file is left (but
    for a kill between naming a new index and renaming it, which the next run clears)."""
    doc = small_disc(n=24, particles=400, steps=100000, dt=1.0)
    path = tmp_path / "run.h5"
    doc["output"] = {"path": str(path), "every": 1}
    rng = random.Random(1)
    last_run, stale = None, []
    for trial in range(TRIALS):
        pid = os.fork()
        if pid == 0:  # the child runs until it is killed
            try:
                simulate(doc).run(progress=False)
            finally:
                os._exit(1)
        seen: list[int] = []
        deadline = time.time() + 60
        while time.time() < deadline and len(seen) < 2:  # wait for this run's own snapshots
            try:
                _, snaps = read_snapshots(path)
                with h5py.File(path, "r") as f:
                    run = f.attrs["run"]
                if run != last_run:
                    seen = [s["step"] for s in snaps]
            except (GlazeError, OSError, KeyError):
                pass
            time.sleep(0.02)
        assert not [p for p in stale if p.exists()]  # the new run has removed what the last kill left
        time.sleep(rng.uniform(0.0, 0.05))
        _, snaps = read_snapshots(path)
        before = [s["step"] for s in snaps]
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        with h5py.File(path, "r") as f:
            last_run = f.attrs["run"]
        _, snaps = read_snapshots(path)
        steps = [s["step"] for s in snaps]
        assert steps[: len(before)] == before and steps == list(range(len(steps)))
        for s in snaps:
            assert s["cell_T"].shape == (24, 24, 1) and np.isfinite(s["cell_T"]).all()
        run_dir = path.with_name("run.h5.d") / last_run
        files = sorted(p.name for p in run_dir.iterdir() if p.name != ".glaze-run")
        indexed = [f"step_{k:06d}.h5" for k in steps]
        assert files[: len(indexed)] == indexed and len(files) - len(indexed) <= 1  # at most one not yet indexed
        assert [p.name for p in path.with_name("run.h5.d").iterdir()] == [last_run]  # earlier runs are gone
        # The one moment a kill leaves a named file: between naming a new index and renaming
        # it over the old (two system calls); the next run to this path removes it.
        left = _temporaries(tmp_path)
        assert len(left) <= 1 and all(p.name.startswith(".run.h5.tmp-") for p in left), left
        stale = left


PAUSE_SCRIPT = """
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
        marker.write_text(str(pause_at))
        time.sleep(600)
    return ds
h5py.Group.create_dataset = create_then_pause
simulate(doc).run(progress=False)
"""


def test_kill_9_inside_a_snapshot_write_loses_only_that_snapshot(tmp_path):
    """Deterministic: the child pauses inside the write of snapshot 5 (a dataset already written) and says so,
    and is SIGKILLed there. The index lists snapshots 0-4, each complete; the half-written one has no name."""
    doc = small_disc(n=24, particles=400, steps=100000, dt=1.0)
    path = tmp_path / "run.h5"
    doc["output"] = {"path": str(path), "every": 1, "fields": ["cell_T", "particle_T"]}
    marker = tmp_path / "paused"
    proc = subprocess.Popen([sys.executable, "-c", PAUSE_SCRIPT, json.dumps(doc), str(marker), "5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not marker.exists() and proc.poll() is None:
            time.sleep(0.05)
        assert marker.read_text() == "5", "the run never reached the write of snapshot 5"  # killed mid-write
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    _, snaps = read_snapshots(path)
    assert [s["step"] for s in snaps] == [0, 1, 2, 3, 4]
    for s in snaps:
        assert s["cell_T"].shape == (24, 24, 1) and np.isfinite(s["cell_T"]).all()
        assert s["particle_T"].shape == (400,)
    (run_dir,) = path.with_name("run.h5.d").iterdir()
    assert sorted(p.name for p in run_dir.iterdir()) == [".glaze-run", *(f"step_00000{k}.h5" for k in range(5))]
    assert not _temporaries(tmp_path)
