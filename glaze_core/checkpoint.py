"""Exact checkpoints of a run, and resuming from them (``glaze run SCENE --resume OUT``).

A checkpoint is one HDF5 file ``ckpt_NNNNNN.h5`` (NNNNNN the step) in the checkpoint
folder (``checkpoint.path``, default the output index path + ``.ckpt``), holding the whole
state of the run after step NNNNNN:

- attributes: ``format`` (``glaze-checkpoint-1``), ``glaze_version``, ``scene_digest``
  (SHA-256 of the scene less what a resume may change, see :func:`scene_digest`),
  ``config`` (the scene as JSON), ``step``, ``time`` [s], ``device``;
- ``fields/NAME``: every allocated field, every slot (free particle slots too: their
  contents are part of the state a bitwise resume reproduces), with its dtype;
- ``particle_count``: int32, shape (1,);
- ``stages/KKK_slot_name`` and ``observers/KKK_name``: each stage's and observer's
  ``state_dict()`` (RNG counters, the emitter's mass account, solver warm starts,
  observers' rows and running sums), stored by ``glaze_core.statedict.encode`` as a JSON
  attribute ``data`` plus datasets ``a0, a1, ...``.

The file is written with ``glaze_core.output.atomic_file`` (unnamed until complete,
fsynced, then named), so a kill at any moment leaves only complete checkpoints and no
temporary file; the newest
``checkpoint.keep`` are kept. A resumed run on the CPU is bitwise identical to the
uninterrupted one (tests/test_checkpoint.py kills runs with SIGKILL and compares every
dataset); a checkpoint from another scene or another glaze version is refused.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import h5py
import numpy as np

from .errors import GlazeError
from .observers import Observer
from .output import atomic_file, remove_stale_temporaries
from .statedict import decode, encode

FORMAT = "glaze-checkpoint-1"
NAME = re.compile(r"^ckpt_(\d+)\.h5$")
# What a resume may change without changing the run: its length, device, timing, debugging, where it writes.
RESUMABLE_CHANGES = {"title": None, "output": None, "checkpoint": None,
                     "simulation": ("steps", "device", "timing", "cuda_graph", "check_every", "poison_scratch")}


class CheckpointError(GlazeError):
    """A checkpoint is missing, unreadable, or from another scene or glaze version."""


def scene_digest(config_json: str) -> str:
    """SHA-256 of the scene as JSON, less the keys in ``RESUMABLE_CHANGES``."""
    doc = json.loads(config_json)
    for key, sub in RESUMABLE_CHANGES.items():
        if sub is None:
            doc.pop(key, None)
        elif isinstance(doc.get(key), dict):
            for k in sub:
                doc[key].pop(k, None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _differences(a: str, b: str) -> list[str]:
    """Top-level scene sections (and simulation keys) that differ between two configs as JSON."""
    da, db = json.loads(a), json.loads(b)
    out = []
    for k in sorted(set(da) | set(db)):
        if k in RESUMABLE_CHANGES and RESUMABLE_CHANGES[k] is None:
            continue
        va, vb = da.get(k), db.get(k)
        if isinstance(va, dict) and isinstance(vb, dict) and k == "simulation":
            out += [f"simulation.{kk}" for kk in sorted(set(va) | set(vb))
                    if kk not in RESUMABLE_CHANGES["simulation"] and va.get(kk) != vb.get(kk)]
        elif va != vb:
            out.append(k)
    return out


def _write_group(g: h5py.Group, data) -> None:
    text, arrays = encode(data)
    g.attrs["data"] = text
    for i, a in enumerate(arrays):
        _dataset(g, f"a{i}", a)


def _dataset(g: h5py.Group, name: str, data: np.ndarray) -> None:
    """Lossless LZF compression for arrays of some size (free particle slots compress to little)."""
    big = data.size >= 4096 and data.ndim > 0
    g.create_dataset(name, data=data, **({"compression": "lzf", "chunks": True} if big else {}))


def _read_group(g: h5py.Group):
    n = sum(1 for k in g if k.startswith("a"))
    return decode(g.attrs["data"], [g[f"a{i}"][()] for i in range(n)])


def write_checkpoint(sim, folder: Path, config_json: str, version: str) -> Path:
    """Write the whole state of ``sim`` after its current step to ``folder/ckpt_NNNNNN.h5`` (atomic)."""
    folder.mkdir(parents=True, exist_ok=True)
    step = sim.step_index
    target = folder / f"ckpt_{step:06d}.h5"
    st = sim.state
    remove_stale_temporaries(folder)  # a named fallback temporary of a killed run
    with atomic_file(target, durable=True) as raw, h5py.File(raw, "w") as f:
        f.attrs.update(format=FORMAT, glaze_version=version, scene_digest=scene_digest(config_json),
                       config=config_json, step=step, time=sim.time, device=str(sim.device))
        fg = f.create_group("fields")
        for name, arr in st.fields.items():
            _dataset(fg, name, np.ascontiguousarray(arr.numpy()))
        f.create_dataset("particle_count", data=st.particle_count.numpy())
        sg = f.create_group("stages")
        for i, stage in enumerate(sim.stages):
            _write_group(sg.create_group(f"{i:03d}_{stage.slot}_{stage.name}"), stage.state_dict(st))
        og = f.create_group("observers")
        for i, ob in enumerate(sim.observers):
            if not isinstance(ob, CheckpointWriter):
                _write_group(og.create_group(f"{i:03d}_{ob.name}"), ob.state_dict())
    return target


def checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """(step, path) of the checkpoint files in ``folder``, oldest first."""
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := NAME.match(p.name))]
    return sorted(found)


def locate(resume: str | Path, folder: Path | None) -> Path:
    """The newest complete checkpoint for ``--resume RESUME``.

    ``RESUME`` is a checkpoint file, a checkpoint folder, or the run's output index (whose
    checkpoints are in ``folder``, from the scene's ``[checkpoint]``).
    """
    r = Path(resume)
    if r.is_file() and NAME.match(r.name):
        return r
    where = r if r.is_dir() and checkpoints(r) else folder if folder is not None else r.with_name(r.name + ".ckpt")
    found = checkpoints(where)
    for _, path in reversed(found):
        try:
            with h5py.File(path, "r") as f:
                if f.attrs.get("format") == FORMAT:
                    return path
        except OSError:
            continue  # unreadable (a damaged disk): try the one before
    raise CheckpointError(f"--resume {resume}: no complete checkpoint in {where} "
                          f"(a run writes them when its scene has a [checkpoint] section or --checkpoint-every)")


def saved_settings(path: Path) -> dict | None:
    """The ``[checkpoint]`` settings of the run that wrote checkpoint ``path`` (None if unreadable)."""
    try:
        with h5py.File(path, "r") as f:
            return json.loads(f.attrs["config"]).get("checkpoint")
    except (OSError, KeyError, ValueError):
        return None


def restore(sim, path: Path, config_json: str, version: str) -> int:
    """Load checkpoint ``path`` into a freshly allocated ``sim``; return its step.

    Refuses (CheckpointError) a checkpoint of another format, glaze version or scene.
    Observers' saved states go to ``sim.resume_states``: ``Simulation.run`` hands them to
    ``on_resume``.
    """
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise CheckpointError(f"checkpoint {path}: cannot read: {exc}") from None
    with f:
        a = f.attrs
        if a.get("format") != FORMAT:
            raise CheckpointError(f"checkpoint {path}: not a glaze checkpoint (format {a.get('format')!r})")
        if a["glaze_version"] != version:
            raise CheckpointError(f"checkpoint {path} was written by glaze {a['glaze_version']}, this is glaze "
                                  f"{version}: resume it with that version")
        if a["scene_digest"] != scene_digest(config_json):
            diff = ", ".join(_differences(a["config"], config_json)) or "its content"
            raise CheckpointError(f"checkpoint {path} is of another scene (differs in: {diff})")
        st = sim.state
        saved = set(f["fields"])
        if saved != set(st.fields):
            raise CheckpointError(f"checkpoint {path}: fields {sorted(saved ^ set(st.fields))} are not in both "
                                  "the checkpoint and this run")
        for name, arr in st.fields.items():
            host = f["fields"][name][()]
            if host.shape != arr.numpy().shape:
                raise CheckpointError(f"checkpoint {path}: field {name!r} has shape {host.shape}, "
                                      f"this run {arr.numpy().shape}")
            arr.assign(host)
        st.particle_count.assign(f["particle_count"][()])
        try:
            for i, stage in enumerate(sim.stages):
                stage.load_state_dict(_read_group(f["stages"][f"{i:03d}_{stage.slot}_{stage.name}"]), st)
        except (KeyError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {path}: {exc}") from None
        og = f["observers"]
        sim.resume_states = {i: _read_group(og[f"{i:03d}_{ob.name}"]) for i, ob in enumerate(sim.observers)
                             if f"{i:03d}_{ob.name}" in og}
        sim.step_index = int(a["step"])
    return sim.step_index


class CheckpointWriter(Observer):
    """Writes a checkpoint every ``every`` steps and after the last one; keeps the newest ``keep``.

    The scheduler runs it after every other observer, so a checkpoint holds their state
    after the same step.
    """

    name = "checkpoint"

    def __init__(self, every: int, keep: int, folder: Path, config_json: str, version: str):
        super().__init__(None)
        self._every, self.keep, self.folder = every, keep, folder
        self.config_json, self.version = config_json, version
        self.last = -1

    @property
    def every(self) -> int:
        return self._every

    def on_step(self, sim, step: int) -> None:
        if step > 0:
            self._write(sim)

    def on_resume(self, sim, data) -> None:
        self.last = sim.step_index

    def on_end(self, sim, summary: dict) -> None:
        if self.last != sim.step_index:
            self._write(sim)
        summary["checkpoint"] = str(self.folder / f"ckpt_{self.last:06d}.h5")

    def _write(self, sim) -> None:
        write_checkpoint(sim, self.folder, self.config_json, self.version)
        self.last = sim.step_index
        for _, old in checkpoints(self.folder)[:-self.keep]:
            old.unlink(missing_ok=True)
