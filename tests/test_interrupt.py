"""Ctrl-C: ``glaze run`` sent SIGINT at 50 moments (starting up, compiling, stepping, writing a snapshot or a
checkpoint) ends with status 130 and one line, no traceback, and leaves a valid index and intact checkpoints.

Four copies of one finished run are each interrupted in turn (a run folder of its own, so they run side
by side); every snapshot the index lists must read back, no temporary file may stand under a final name.
The moments are counted from when glaze's own code runs (NumPy mapped into the process: the first import
after ``glaze_core`` sets its handler); before that, Python itself is starting and prints its own
``KeyboardInterrupt``, which no package can change.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from glaze_core.checkpoint import checkpoints, damage
from glaze_core.output import read_snapshots

from .bad_inputs import TINY_DISC, scene

TRIALS, COPIES = 50, 4


def _run(args, cwd) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "glaze_core.cli", *args], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_glaze_code(p: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and p.poll() is None:
        try:
            if "numpy" in Path(f"/proc/{p.pid}/maps").read_text():
                return
        except OSError:
            pass
        time.sleep(0.005)


def _check_folder(folder: Path) -> None:
    _, snaps = read_snapshots(folder / "o.h5")
    assert snaps, "the index lists no snapshot"
    for s in snaps:
        assert all(np.asarray(s[k]).size >= 0 for k in s)  # every dataset reads back
    for _, path in checkpoints(folder / "o.h5.ckpt"):
        assert damage(path) is None, path
    named = [p for p in folder.rglob("*") if ".tmp-" in p.name]
    assert not named, named


@pytest.mark.slow
def test_ctrl_c_at_any_moment_ends_with_130_one_line_and_a_valid_index(tmp_path):
    doc = scene(TINY_DISC, Path("o.h5"), simulation__steps=60)
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    first = tmp_path / "w0"
    first.mkdir()
    t0 = time.perf_counter()
    proc = _run(["run", "../scene.json", "--checkpoint-every", "5"], first)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    whole = time.perf_counter() - t0  # start-up, compilation (cached by now) and 60 steps
    for k in range(1, COPIES):
        shutil.copytree(first, tmp_path / f"w{k}", symlinks=True)
    delays = np.random.default_rng(32).uniform(0.0, whole, TRIALS)

    def interrupt(i: int) -> tuple[float, int, str]:
        folder = tmp_path / f"w{i % COPIES}"
        p = _run(["run", "../scene.json", "--checkpoint-every", "5"], folder)
        _wait_for_glaze_code(p)
        time.sleep(delays[i])
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=600)
        return delays[i], p.returncode, err

    results = []
    with ThreadPoolExecutor(COPIES) as pool:  # copy k only ever runs one interrupted run at a time
        for batch in range(0, TRIALS, COPIES):
            results += pool.map(interrupt, range(batch, min(batch + COPIES, TRIALS)))
            for k in range(COPIES):
                _check_folder(tmp_path / f"w{k}")
    for delay, rc, err in results:
        lines = [ln for ln in err.strip().splitlines() if not ln.startswith("step ")]  # progress lines aside
        finished = rc == 0 and not lines  # a signal after the run ended its work is no failure
        assert finished or (rc == 130 and len(lines) == 1 and "interrupted" in lines[0]), (delay, rc, err)
        assert "Traceback" not in err and "Exception ignored" not in err, (delay, err)
    assert sum(rc == 130 for _, rc, _ in results) >= TRIALS * 0.8


@pytest.mark.slow
def test_ctrl_c_to_a_sweep_and_its_workers_ends_with_130_and_one_line(tmp_path):
    """Ctrl-C at a terminal reaches the whole process group: the sweep, its Dask workers and their trials.
    The workers ignore it (they inherit SIGINT ignored), the sweep closes its cluster and says one line."""
    doc = scene(TINY_DISC, Path("run.h5"), simulation__steps=400)
    (tmp_path / "base.json").write_text(json.dumps(doc))
    (tmp_path / "s.toml").write_text('scene = "base.json"\nout = "out"\n[[parameters]]\npath = "scene.params.T_disc"\n'
                                     'values = [280.0, 285.0, 290.0, 295.0]\n[metrics]\nwall = "wall_s"\n')
    p = subprocess.Popen([sys.executable, "-m", "glaze_core.cli", "sweep", "s.toml", "--workers", "1"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list((tmp_path / "out/trials").glob("*/run.log")):
        time.sleep(0.2)  # a trial has finished (its log written): the cluster is up and the next one running
    time.sleep(1.0)
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 130, (out, err)
    assert err.strip().splitlines() == ["interrupted"], err
