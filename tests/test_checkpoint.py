"""Checkpoint and resume: a run killed (SIGKILL) at random steps and resumed ends bitwise identical.

Two tiny scenes cover the state beyond the fields: the branch (rain emitter's RNG counter
and mass account, particle compaction, cell bins, the freeze ledger, the mass-ledger
observer's rows; once more with the store sorted by cell every 3 steps) and the disc with particles (the Crank–Nicolson CG solver's vectors and
its substep counter, the disc-error observer's rows); and the branch with the surface balance's layer growth (its
deposits, tallies and compactor).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from glaze_core.output import read_snapshots

from .conftest import small_disc
from .test_ice_validation import small_branch

STEPS = 30

# A run that kills itself with SIGKILL right after step KILL (its checkpoint, if that step
# has one, is written first: the killer is the last observer), resuming first if asked.
KILLER = textwrap.dedent("""
    import os, signal, sys
    from glaze_core.cli import _plan
    from glaze_core.observers import Observer
    from glaze_core.runner import resume, simulation_from_plan

    class Kill(Observer):
        name = "kill"
        def on_step(self, sim, step):
            if step == int(sys.argv[2]):
                os.kill(os.getpid(), signal.SIGKILL)

    p = _plan(sys.argv[1], {})
    sim = resume(p, sys.argv[3]) if len(sys.argv) > 3 else simulation_from_plan(p)
    sim.observers.append(Kill(None))
    sim.run(progress=False)
""")


def scene_file(tmp_path, kind: str, out: str) -> str:
    if kind.startswith("branch"):
        doc = small_branch(steps=STEPS)
        if kind == "branch_sorted":  # the store sorted by cell every 3 steps (glaze_core.particles.ParticleSorter)
            doc["particles"]["sort_every"] = 3
        if kind == "branch_layer":  # the surface balance's layer growth: deposits, its tallies, its compactor
            freeze = next(st for st in doc["pipeline"] if st["slot"] == "freeze")
            freeze["params"].update(balance="surface", growth="layer", H_f=None, preset="physical")
        doc["observers"] = [{"name": "ice_ledger", "params": {"every": 5, "csv": "ledger.csv"}}]  # in the run folder
    else:
        doc = small_disc(n=12, particles=60, steps=STEPS, dt=10.0)
        doc["observers"] = [{"name": "disc_error", "params": {"every": 3, "csv": "rmse.csv"}}]
    doc["simulation"]["device"] = "cpu"
    doc["output"] = {"path": f"{out}/run.h5", "every": 4}
    doc["checkpoint"] = {"every": 4, "keep": 2}
    path = tmp_path / f"{kind}_{out}.json"
    path.write_text(json.dumps(doc))
    return str(path)


def datasets(path) -> dict:
    """Every dataset of a checkpoint file and every group's ``data`` attribute (a stage's or observer's state)."""
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = obj[()]
        elif "data" in obj.attrs:
            out[name + "@data"] = obj.attrs["data"]

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return out


def killed(scene: str, step: int, cwd, resume_from: str | None = None) -> None:
    args = [sys.executable, "-c", KILLER, scene, str(step), *([resume_from] if resume_from else [])]
    proc = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["branch", "branch_sorted", "branch_layer", "disc"])
def test_killed_and_resumed_run_is_bitwise_identical(tmp_path, glaze_cli, kind):
    rng = np.random.default_rng({"branch": 11, "branch_sorted": 13, "branch_layer": 17}.get(kind, 12))
    k1 = int(rng.integers(4, STEPS // 2))  # a random step after the first checkpoint (4), then another
    k2 = int(rng.integers(k1 + 5, STEPS - 1))
    ref = scene_file(tmp_path, kind, "ref")
    assert glaze_cli("run", ref, cwd=tmp_path).returncode == 0
    scene = scene_file(tmp_path, kind, "cut")
    killed(scene, k1, tmp_path)
    (tmp_path / "cut/run.h5.ckpt/.ckpt_000099.h5.tmp-1").write_bytes(b"half a checkpoint")  # a kill mid-write
    killed(scene, k2, tmp_path, resume_from="cut/run.h5")
    res = glaze_cli("run", scene, "--resume", "cut/run.h5", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]

    final = f"run.h5.ckpt/ckpt_{STEPS:06d}.h5"
    a, b = datasets(tmp_path / "ref" / final), datasets(tmp_path / "cut" / final)
    assert set(a) == set(b) and any(k.startswith("fields/") for k in a) and any(k.startswith("stages/") for k in a)
    differ = [k for k in a if not np.array_equal(a[k], b[k]) and not k.endswith("hdf5@data")]
    assert differ == []
    (_, a), (_, b) = read_snapshots(tmp_path / "ref/run.h5"), read_snapshots(tmp_path / "cut/run.h5")
    assert [s["step"] for s in a] == [s["step"] for s in b] == [*range(0, STEPS + 1, 4), STEPS]  # + the final state
    assert all(set(sa) == set(sb) and all(np.array_equal(sa[k], sb[k]) for k in sa) for sa, sb in zip(a, b))
    csv = "ledger.csv" if kind.startswith("branch") else "rmse.csv"
    assert (tmp_path / "ref" / csv).read_text() == (tmp_path / "cut" / csv).read_text()
    kept = sorted(p.name for p in (tmp_path / "cut/run.h5.ckpt").glob("ckpt_*.h5"))
    assert kept == [f"ckpt_{STEPS - 2:06d}.h5", f"ckpt_{STEPS:06d}.h5"]  # keep = 2 (28 = 4·7, 30 the end)


@pytest.mark.slow
def test_resume_refuses_another_scene_another_version_and_no_checkpoint(tmp_path, glaze_cli):
    scene = scene_file(tmp_path, "branch", "a")
    doc = json.loads(open(scene).read())
    doc["simulation"]["steps"] = 8
    (tmp_path / "short.json").write_text(json.dumps(doc))
    assert glaze_cli("run", "short.json", cwd=tmp_path).returncode == 0
    doc["scene"]["params"]["T_air"] = 265.15
    (tmp_path / "warmer.json").write_text(json.dumps(doc))
    res = glaze_cli("run", "warmer.json", "--resume", "a/run.h5", cwd=tmp_path)
    assert res.returncode == 2 and "another scene" in res.stderr and "differs in: scene" in res.stderr

    with h5py.File(tmp_path / "a/run.h5.ckpt/ckpt_000008.h5", "r+") as f:
        f.attrs["glaze_version"] = "0.0.1"
    res = glaze_cli("run", scene, "--resume", "a/run.h5", cwd=tmp_path)
    assert res.returncode == 2 and "written by glaze 0.0.1" in res.stderr

    res = glaze_cli("run", scene, "--resume", "nowhere/run.h5", cwd=tmp_path)
    assert res.returncode == 2 and "no complete checkpoint" in res.stderr


@pytest.mark.slow
def test_checkpoint_every_from_the_command_line_and_a_resume_extends_the_run(tmp_path, glaze_cli):
    scene = scene_file(tmp_path, "branch", "e")
    doc = json.loads(open(scene).read())
    doc.pop("checkpoint")
    (tmp_path / "plain.json").write_text(json.dumps(doc))
    res = glaze_cli("run", "plain.json", "--steps", "6", "--checkpoint-every", "3", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    # resumed without the flag, to more steps: it goes on checkpointing as the first run did (keep = 2)
    res = glaze_cli("run", "plain.json", "--steps", "12", "--resume", "e/run.h5", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert sorted(p.name for p in (tmp_path / "e/run.h5.ckpt").glob("ckpt_*.h5")) == ["ckpt_000009.h5",
                                                                                      "ckpt_000012.h5"]
    _, snaps = read_snapshots(tmp_path / "e/run.h5")
    assert [s["step"] for s in snaps] == [0, 4, 8, 12]


def test_debugging_switches_do_not_make_another_scene():
    """Timing and the scratch poisoning are debugging switches: a resume may turn them on or off."""
    from glaze_core.checkpoint import scene_digest

    doc = {"simulation": {"steps": 10, "timing": False, "poison_scratch": False, "dt": 0.001}}
    debug = {"simulation": {"steps": 10, "timing": True, "poison_scratch": True, "dt": 0.001}}
    other = {"simulation": {"steps": 10, "timing": False, "poison_scratch": False, "dt": 0.002}}
    assert scene_digest(json.dumps(debug)) == scene_digest(json.dumps(doc)) != scene_digest(json.dumps(other))


def _flip(path, offset: int) -> None:
    """Change one byte of ``path`` at ``offset`` (its bits inverted)."""
    with open(path, "r+b") as f:
        f.seek(offset)
        b = f.read(1)
        f.seek(offset)
        f.write(bytes([b[0] ^ 0xFF]))


def _offsets(path) -> dict[str, int]:
    """Byte offsets inside a checkpoint: in a field's data, in the config JSON, in an attribute, in the seal."""
    raw = path.read_bytes()
    with h5py.File(path, "r") as f:
        cell_T = f["fields/cell_T"].id.get_offset()
        config = f.attrs["config"]
    # the config JSON is stored as text: find it by its opening bytes
    at_config = raw.find(config[:40].encode())
    at_ledger = raw.find(b'"run_id"')  # the HDF5 writer's state (an observer group's ``data`` attribute)
    assert cell_T is not None and at_config > 0 and at_ledger > 0
    return {"fields/cell_T": cell_T + 8, "config": at_config + 20, "attribute": at_ledger + 2, "seal": 30,
            "middle": len(raw) // 2, "last": len(raw) - 1}


def test_a_byte_changed_anywhere_in_a_checkpoint_is_caught(tmp_path, glaze_cli):
    """One flipped byte (in a field, the config, an attribute, the seal, the middle, the end) is refused on
    resume (exit 2) naming the checkpoint; the older intact one is used only with --fallback, saying so."""
    scene = scene_file(tmp_path, "disc", "c")
    doc = json.loads(open(scene).read())
    doc["simulation"]["steps"] = 8
    (tmp_path / "c.json").write_text(json.dumps(doc))
    assert glaze_cli("run", "c.json", cwd=tmp_path).returncode == 0
    folder = tmp_path / "c/run.h5.ckpt"
    newest = folder / "ckpt_000008.h5"
    pristine = newest.read_bytes()
    for where, offset in _offsets(newest).items():
        newest.write_bytes(pristine)
        _flip(newest, offset)
        res = glaze_cli("run", "c.json", "--steps", "10", "--resume", "c/run.h5", cwd=tmp_path)
        assert res.returncode == 2, (where, res.stderr[-2000:])
        assert "ckpt_000008.h5 is damaged" in res.stderr and "--fallback" in res.stderr, (where, res.stderr)
        assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, (where, res.stderr)
        if where == "fields/cell_T":
            assert "changed: fields/cell_T" in res.stderr, res.stderr
    res = glaze_cli("run", "c.json", "--steps", "10", "--resume", "c/run.h5", "--fallback", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "resuming from the older checkpoint" in res.stderr and "ckpt_000004.h5" in res.stderr

    newest.write_bytes(pristine[: len(pristine) // 3])  # truncated: no silent fall-back either
    (folder / "ckpt_000010.h5").unlink()
    res = glaze_cli("run", "c.json", "--steps", "10", "--resume", "c/run.h5", cwd=tmp_path)
    assert res.returncode == 2 and "ckpt_000008.h5 is damaged" in res.stderr, res.stderr[-2000:]


def test_a_resume_whose_run_folder_is_gone_is_refused(tmp_path, glaze_cli):
    import shutil

    scene = scene_file(tmp_path, "disc", "g")
    doc = json.loads(open(scene).read())
    doc["simulation"]["steps"] = 8
    (tmp_path / "g.json").write_text(json.dumps(doc))
    assert glaze_cli("run", "g.json", cwd=tmp_path).returncode == 0
    for run in (tmp_path / "g/run.h5.d").iterdir():
        shutil.rmtree(run)
    res = glaze_cli("run", "g.json", "--steps", "12", "--resume", "g/run.h5", cwd=tmp_path)
    assert res.returncode == 2 and "run folder is gone" in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not list((tmp_path / "g/run.h5.d").iterdir())  # nothing resumed into it
