"""Nothing lost beyond `glaze run` (issue 32): every file glaze writes follows glaze_core.safe_files.

A user's folder named OUT.h5.d, or linked there, keeps its files; exports never replace a file glaze did
not write (nor the run's own index); a kill -9 or a full disk during an export leaves the previous export
intact and nothing partial under a final name; the one reader refuses links and raw storage outside the
run and malformed indexes with exit 2 and one line.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from glaze_core import simulate
from glaze_core.safe_files import MANIFEST, TMP_MARK, UnsafeWrite, glaze_kind, writing

from .bad_inputs import TINY_BRANCH, TINY_DISC, scene
from .test_export import tiny_run_doc

FORMATS = {"usd": ".usdc", "vtkhdf": ".vtkhdf", "ply": "_ply", "obj": "_obj"}


def glaze(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The ``glaze`` command line in this process (plugin commands added), as a finished process."""
    from typer.testing import CliRunner

    from glaze_core.cli import add_plugin_commands, app

    add_plugin_commands()
    old = Path.cwd()
    try:
        os.chdir(cwd or old)
        r = CliRunner().invoke(app, list(args))
    finally:
        os.chdir(old)
    return subprocess.CompletedProcess(args, r.exit_code, r.stdout, r.stderr)


def refused(r: subprocess.CompletedProcess, *names: str) -> str:
    """Exit 2, one ``error:`` line naming every one of ``names``, no traceback."""
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1, r.stderr
    for name in names:
        assert name in errors[0], (name, r.stderr)
    return errors[0]


def tree(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def finals(folder: Path) -> list[Path]:
    """Files under final names (not glaze's temporaries or manifest)."""
    return [p for p in folder.rglob("*") if p.is_file() and TMP_MARK not in p.name and p.name != MANIFEST]


@pytest.fixture(scope="module")
def meshed_run(tmp_path_factory):
    """The tiny export run (3 snapshots), meshed once (``glaze mesh``) so exports read its surfaces."""
    path = tmp_path_factory.mktemp("run") / "tiny.h5"
    simulate(tiny_run_doc(path)).run(progress=False)
    r = glaze("mesh", str(path), "--smooth", "2")
    assert r.returncode == 0, r.stderr
    return path


@pytest.fixture
def run(tmp_path, meshed_run):
    """A private copy of the meshed run (index, snapshot folder, surface file)."""
    for p in meshed_run.parent.iterdir():
        (shutil.copytree if p.is_dir() else shutil.copy2)(p, tmp_path / p.name)
    os.utime(tmp_path / "tiny.surface.h5")  # newer than the index: read, not meshed again
    return tmp_path / "tiny.h5"


# -- the rule itself --------------------------------------------------------------------------------

def test_writing_is_complete_or_absent_and_knows_its_own_files(tmp_path):
    target = tmp_path / "t.csv"
    with writing(target, "csv") as tmp:
        tmp.write_text("a\n")
    assert glaze_kind(target) == "csv" and target.read_text() == "a\n"
    for exc in (KeyboardInterrupt, ZeroDivisionError):
        with pytest.raises(exc), writing(target, "csv") as tmp:
            tmp.write_text("partial")
            raise exc
        assert target.read_text() == "a\n" and sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST, "t.csv"]
    target.write_text("edited by hand\n")  # no longer the file glaze wrote
    with pytest.raises(UnsafeWrite, match="glaze did not write it"), writing(target, "csv") as tmp:
        tmp.write_text("b\n")
    assert target.read_text() == "edited by hand\n"
    with writing(target, "csv", force=True) as tmp:
        tmp.write_text("b\n")
    with pytest.raises(UnsafeWrite, match="is a glaze table, not a glaze image"), writing(target, "png"):
        pass


def _disc_run(out: Path, steps: int = 2):
    doc = json.loads(json.dumps(TINY_DISC))
    doc["simulation"]["steps"] = steps
    doc["output"]["path"] = str(out)
    return simulate(doc).run(progress=False)


def test_a_user_folder_named_out_h5_d_keeps_its_files(tmp_path):
    mine = tmp_path / "out.h5.d"
    (mine / "run-notes").mkdir(parents=True)  # named like a run folder, but not marked as one
    (mine / "run-notes" / "a.txt").write_text("mine")
    (mine / "data.csv").write_text("1,2\n")
    before = tree(mine)
    _disc_run(tmp_path / "out.h5")
    _disc_run(tmp_path / "out.h5", steps=1)  # the second run prunes the first run's (marked) folder only
    after = tree(mine)
    assert {k: v for k, v in after.items() if k in before} == before
    assert len([p for p in mine.iterdir() if p.name.startswith("run-2")]) == 1


def test_a_symlinked_run_folder_does_not_empty_its_target(tmp_path):
    data = tmp_path / "mydata"
    data.mkdir()
    (data / "thesis.tex").write_text("years of work")
    (data / "sub").mkdir()
    (data / "sub" / "x.bin").write_bytes(b"\0" * 10)
    (tmp_path / "l.h5.d").symlink_to(data)
    before = tree(data)
    _disc_run(tmp_path / "l.h5")
    _disc_run(tmp_path / "l.h5")
    assert {k: v for k, v in tree(data).items() if k in before} == before


# -- exports ----------------------------------------------------------------------------------------

def test_export_over_a_user_file_is_refused_and_force_replaces_it(run):
    mine = run.with_name("mine.toml")
    mine.write_text("[precious]\n")
    refused(glaze("export", str(run), "--to", "usd", "--out", str(mine)), "mine.toml", "--force")
    user_h5 = run.with_name("A.h5")
    with h5py.File(user_h5, "w") as f:
        f["data"] = np.arange(4)
    refused(glaze("export", str(run), "--to", "vtkhdf", "--out", str(user_h5)), "A.h5", "glaze did not write")
    assert mine.read_text() == "[precious]\n" and h5py.File(user_h5, "r")["data"].shape == (4,)
    r = glaze("export", str(run), "--to", "vtkhdf", "--out", str(user_h5), "--force")
    assert r.returncode == 0, r.stderr
    assert glaze_kind(user_h5) == "vtkhdf"


def test_export_at_the_runs_own_index_is_refused_even_with_force(run):
    before = tree(run.parent)
    for extra in ((), ("--force",)):
        refused(glaze("export", str(run), "--to", "vtkhdf", "--out", str(run), *extra), "tiny.h5")
    assert tree(run.parent) == before


def test_export_usd_writes_no_surface_file_unasked(tmp_path):
    path = tmp_path / "t.h5"
    simulate(tiny_run_doc(path)).run(progress=False)
    r = glaze("export", str(path), "--to", "usd", "--frames", "last")
    assert r.returncode == 0, r.stderr
    assert path.with_name("t.usdc").is_file() and not path.with_name("t.surface.h5").exists()
    r = glaze("export", "t.h5", "--to", "usd", "--frames", "last", cwd=tmp_path)  # the run named another way
    assert r.returncode == 0, r.stderr


def test_mesh_over_a_user_file_is_refused(run):
    spath = run.with_name("tiny.surface.h5")
    spath.write_text("my notes")
    refused(glaze("mesh", str(run)), "tiny.surface.h5", "glaze did not write")
    assert spath.read_text() == "my notes"


@pytest.mark.parametrize("command", ["export", "render"])
def test_out_at_a_regular_file_where_a_folder_is_needed(run, command):
    f = run.with_name("afile")
    f.write_text("x")
    args = ("--to", "ply") if command == "export" else ()
    refused(glaze(command, str(run), *args, "--out", str(f)), "afile", "not a directory")
    assert f.read_text() == "x"


# -- the reader -------------------------------------------------------------------------------------

def _first_step_file(run: Path) -> Path:
    with h5py.File(run, "r") as f:
        link = f["snapshots"].get("step_000000", getlink=True)
    return run.parent / link.filename


def test_external_links_and_raw_storage_are_refused(run, tmp_path):
    secret = tmp_path / "secret.bin"
    secret.write_bytes(b"S" * 36)
    step = _first_step_file(run)
    with h5py.File(step, "r+") as f:
        del f["particle_x"]
        f.create_dataset("particle_x", shape=(3, 3), dtype="<f4", external=[(str(secret), 0, 36)])
    for to in ("ply", "usd"):
        refused(glaze("export", str(run), "--to", to, "--out", str(tmp_path / f"o_{to}")), "particle_x",
                "external")
    with h5py.File(run, "r+") as f:
        del f["snapshots/step_000000"]
        f["snapshots/step_000000"] = h5py.ExternalLink(str(step), "/")  # absolute: outside the run
    refused(glaze("export", str(run), "--to", "ply"), "points outside")
    assert not list(tmp_path.glob("o_*/*.ply"))


def _edit_index(run: Path, how: str) -> None:
    with h5py.File(run, "r+") as f:
        if how == "config":
            f.attrs["config"] = "{not json"
        elif how == "snapshots":
            del f["snapshots"]
        elif how == "steps":
            del f["steps"]
        elif how == "zero":
            f["steps"].resize((0,))
    if how == "dangling":
        _first_step_file(run).unlink()


@pytest.mark.parametrize("how, message", [("config", "not JSON"), ("snapshots", "no 'snapshots' group"),
                                          ("steps", "no 'steps' dataset"), ("dangling", "does not exist"),
                                          ("zero", "no snapshot")])
def test_a_malformed_index_is_one_clear_line(run, how, message):
    _edit_index(run, how)
    for args in (("export", str(run), "--to", "usd"), ("render", str(run), "--spp", "1")):
        refused(glaze(*args), "tiny.h5", message)
    assert not run.with_name("tiny.usdc").exists() and not run.with_name("tiny_render").exists()


# -- bad names, schema ------------------------------------------------------------------------------

def _scene_file(tmp_path: Path, out: str) -> Path:
    path = tmp_path / "good.json"
    path.write_text(json.dumps(scene(TINY_DISC, Path(out))))
    return path


@pytest.mark.parametrize("name, message", [("a\x00b.h5", "NUL"), ("n" * 280 + ".h5", "bytes long")])
def test_bad_names_in_output_path(tmp_path, name, message):
    path = tmp_path / "good.json"
    doc = scene(TINY_DISC, tmp_path / "x.h5")
    doc["output"]["path"] = str(tmp_path / name)
    path.write_text(json.dumps(doc))
    r = glaze("run", str(path))
    assert r.returncode == 2 and "Traceback" not in r.stderr and message in r.stderr and "output.path" in r.stderr


def test_invalid_utf8_in_output_is_named(tmp_path):
    path = _scene_file(tmp_path, str(tmp_path / "x.h5"))
    r = glaze("run", str(path), "--output", os.fsdecode(os.fsencode(str(tmp_path)) + b"/\xff.h5"))
    line = refused(r, "--output", "not valid UTF-8")
    assert "Invalid JSON" not in line


def test_schema_out_at_a_file_or_in_proc(tmp_path):
    f = tmp_path / "schemas"
    f.write_text("mine")
    refused(glaze("schema", "--out", str(f)), "schemas", "not a directory")
    assert f.read_text() == "mine"
    refused(glaze("schema", "--out", "/proc"), "/proc")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "scene.schema.json").write_text("{}")
    refused(glaze("schema", "--out", str(tmp_path / "d")), "scene.schema.json", "--force")
    r = glaze("schema", "--out", str(tmp_path / "d"), "--force")
    assert r.returncode == 0 and glaze_kind(tmp_path / "d" / "scene.schema.json") == "schema"
    assert glaze("schema", "--out", str(tmp_path / "d")).returncode == 0  # its own files: replaced


# -- observers --------------------------------------------------------------------------------------

def test_two_runs_into_one_folder_keep_their_previews(tmp_path):
    doc = scene(TINY_BRANCH, tmp_path / "a.h5")
    doc["observers"] = [{"name": "ice_preview", "params": {"every": 2, "montage": 0}}]
    simulate(doc).run(progress=False)
    before = tree(tmp_path)
    pngs = [p for p in before if p.suffix == ".png"]
    assert pngs
    b = tmp_path / "b.json"
    b.write_text(json.dumps({**doc, "output": {**doc["output"], "path": str(tmp_path / "b.h5")}}))
    refused(glaze("run", str(b)), "frame_000000.png", "a.h5")
    assert {k: v for k, v in tree(tmp_path).items() if k in before} == before
    simulate(doc).run(progress=False)  # the same run again replaces its own previews


def test_an_observer_table_over_a_user_file_is_refused_up_front(tmp_path):
    (tmp_path / "ledger.csv").write_text("my,table\n")
    path = tmp_path / "s.json"
    path.write_text(json.dumps(scene(TINY_BRANCH, tmp_path / "out.h5")))
    refused(glaze("run", str(path)), "ledger.csv", "glaze did not write")
    assert (tmp_path / "ledger.csv").read_text() == "my,table\n" and not (tmp_path / "out.h5").exists()
    assert glaze("run", str(path), "--force").returncode == 0
    assert glaze_kind(tmp_path / "ledger.csv") == "csv"


# -- kill -9 and a full disk during each export ------------------------------------------------------

def _export_cmd(run: Path, to: str, out: Path, killed_by_size: bool = False) -> list[str]:
    """``glaze export``; ``killed_by_size``: SIGXFSZ back at its default (Python ignores it), so that a write
    past the file-size limit kills the process mid-write."""
    args = ["export", str(run), "--to", to, "--out", str(out)]
    if not killed_by_size:
        return [sys.executable, "-m", "glaze_core.cli", *args]
    return [sys.executable, "-c", "import runpy, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_DFL); "
            f"sys.argv = ['glaze', *{args!r}]; runpy.run_module('glaze_core.cli', run_name='__main__')"]


def _check_intact(out: Path, before: dict, to: str) -> None:
    """Every file under a final name is the previous export's, byte for byte (the export is
    deterministic: a complete new file is the same bytes); none is missing."""
    if out.is_dir():
        now = {p.relative_to(out): p.read_bytes() for p in finals(out)}
    else:
        now = {Path(out.name): out.read_bytes()}
    assert now == before, to


def _previous(run: Path, to: str) -> tuple[Path, dict]:
    out = run.with_name("prev" + FORMATS[to])
    r = subprocess.run(_export_cmd(run, to, out), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    files = finals(out) if out.is_dir() else [out]
    base = out if out.is_dir() else out.parent
    return out, {p.relative_to(base): p.read_bytes() for p in files}


@pytest.mark.slow
@pytest.mark.parametrize("to", list(FORMATS))
def test_kill_9_during_each_export_keeps_the_previous_one(run, to):
    """Killed mid-write (the file-size limit's SIGXFSZ at half the largest file, a kill the writer cannot
    catch) and by SIGKILL at spread moments: the previous export is intact, nothing partial stands under a
    final name."""
    out, before = _previous(run, to)
    largest = max(len(v) for v in before.values())

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (largest // 2, largest // 2))

    p = subprocess.run(_export_cmd(run, to, out, killed_by_size=True), preexec_fn=limit, capture_output=True,
                       timeout=600)
    assert p.returncode == -signal.SIGXFSZ, p.stderr[-2000:]
    _check_intact(out, before, to)
    t0 = time.perf_counter()
    subprocess.run(_export_cmd(run, to, out), capture_output=True, timeout=600)
    full = time.perf_counter() - t0
    for frac in (0.6, 0.8, 0.9, 0.97):
        p = subprocess.Popen(_export_cmd(run, to, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(frac * full)
        p.send_signal(signal.SIGKILL)
        p.wait()
        _check_intact(out, before, to)


def _mount_tmpfs(folder: Path, size: str) -> bool:
    folder.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True)
    return r.returncode == 0


@pytest.mark.slow
def test_a_full_disk_during_each_export_keeps_the_previous_one(run, tmp_path):
    disk = tmp_path / "disk"
    if not shutil.which("mount") or not _mount_tmpfs(disk, "8m"):
        pytest.skip("cannot mount a tmpfs here (needs root and a kernel that allows it)")
    try:
        for to in FORMATS:
            out = disk / ("prev" + FORMATS[to])
            r = subprocess.run(_export_cmd(run, to, out), capture_output=True, text=True, timeout=600)
            assert r.returncode == 0, r.stderr
            before = tree(out) if out.is_dir() else {Path(out.name): out.read_bytes()}
            filler = disk / "filler"
            with open(filler, "wb") as f:  # fill the disk but a few kilobytes
                free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
                f.write(b"\0" * max(free - 4096, 0))
            r = subprocess.run(_export_cmd(run, to, out), capture_output=True, text=True, timeout=600)
            line = refused(r, out.name if not out.is_dir() else str(out))
            assert "No space left" in line
            _check_intact(out, {k: v for k, v in before.items() if k.name != MANIFEST}, to)
            assert not [p for p in disk.rglob("*") if TMP_MARK in p.name]
            filler.unlink()
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
