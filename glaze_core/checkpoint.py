"""Exact checkpoints of a run, and resuming from them (``glaze run SCENE --resume OUT``).

A checkpoint is one HDF5 file ``ckpt_NNNNNN.h5`` (NNNNNN the step) in the checkpoint
folder (``checkpoint.path``, default the output index path + ``.ckpt``), holding the whole
state of the run after step NNNNNN:

- a 512-byte HDF5 user block: ``glaze-checkpoint-2 sha256 <hex>``, the SHA-256 of every
  byte after the block, then zeros (so one changed byte anywhere in the file is found);
- attributes: ``format`` (``glaze-checkpoint-2``), ``glaze_version``, ``scene_digest``
  (SHA-256 of the scene less what a resume may change, see :func:`scene_digest`),
  ``config`` (the scene as JSON), ``step``, ``time`` [s], ``device``;
- ``fields/NAME``: every allocated field, every slot (free particle slots too: their
  contents are part of the state a bitwise resume reproduces), with its dtype;
- ``particle_count``: int32, shape (1,);
- ``stages/KKK_slot_name`` and ``observers/KKK_name``: each stage's and observer's
  ``state_dict()`` (RNG counters, the emitter's mass account, solver warm starts,
  observers' rows and running sums), stored by ``glaze_core.statedict.encode`` as a JSON
  attribute ``data`` plus datasets ``a0, a1, ...``;
- ``checksums``: a JSON attribute, the SHA-256 of each dataset (dtype, shape and bytes) and
  of the ``config`` and ``data`` attributes, computed from the host copies the writer
  already holds (no extra read-back). It names the part that changed when the file's
  hash does not match.

Resuming verifies the file's hash first (:func:`damage`). A damaged newest checkpoint is
refused, named in the message; an older intact one is used only with ``--fallback``
(``locate(..., fallback=True)``), and the message says which one and why.

The file is written with ``glaze_core.output.atomic_file`` (unnamed until complete,
fsynced, then named), so a kill at any moment leaves only complete checkpoints and no
temporary file; the newest
``checkpoint.keep`` are kept. A resumed run on the CPU is bitwise identical to the
uninterrupted one (tests/test_checkpoint.py kills runs with SIGKILL and compares every
dataset); a checkpoint from another scene or another glaze version is refused, and so is
a resume whose run folder (the snapshots its index lists) is gone (``glaze_core.runner``).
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

FORMAT = "glaze-checkpoint-2"
USERBLOCK = 512  # bytes HDF5 leaves to the user at the start of the file: the seal
SEAL = FORMAT.encode() + b" sha256 "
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


def _digest(data: np.ndarray | str) -> str:
    """SHA-256 of a dataset's dtype, shape and bytes, or of an attribute's text."""
    h = hashlib.sha256()
    if isinstance(data, str):
        h.update(b"str:" + data.encode("utf-8", "surrogatepass"))
    else:
        data = np.ascontiguousarray(data)
        h.update(f"{data.dtype.str}{data.shape}:".encode())
        h.update(data.tobytes())
    return h.hexdigest()


def _write_group(g: h5py.Group, data, sums: dict[str, str]) -> None:
    text, arrays = encode(data)
    g.attrs["data"] = text
    sums[f"{g.name}@data"] = _digest(text)
    for i, a in enumerate(arrays):
        _dataset(g, f"a{i}", a, sums)


def _dataset(g: h5py.Group, name: str, data: np.ndarray, sums: dict[str, str]) -> None:
    """Lossless LZF compression for arrays of some size (free particle slots compress to little);
    its checksum goes to ``sums``."""
    big = data.size >= 4096 and data.ndim > 0
    ds = g.create_dataset(name, data=data, **({"compression": "lzf", "chunks": True} if big else {}))
    sums[ds.name] = _digest(data)


def _file_hash(f, start: int = USERBLOCK) -> str:
    """SHA-256 of the bytes of open binary file ``f`` from ``start`` to its end."""
    h = hashlib.sha256()
    f.seek(start)
    while chunk := f.read(1 << 20):
        h.update(chunk)
    return h.hexdigest()


def _seal(f) -> None:
    """Write the hash of everything after the user block into the user block of ``f``."""
    seal = SEAL + _file_hash(f).encode() + b"\n"
    f.seek(0)
    f.write(seal.ljust(USERBLOCK, b"\0"))


def damage(path: Path) -> str | None:
    """Why checkpoint ``path`` is not the file glaze wrote (None when intact): truncated,
    unreadable, or a byte changed anywhere (the seal's hash), naming the parts whose
    checksums no longer match where the file can still be read."""
    try:
        with open(path, "rb") as f:
            head = f.read(USERBLOCK)
            digest = _file_hash(f)
    except OSError as exc:
        return f"cannot read it: {exc.strerror or exc}"
    if not head.startswith(SEAL):
        return "its seal (the first bytes) is damaged or missing: not a complete glaze checkpoint"
    want = head[len(SEAL):len(SEAL) + 65]
    if len(head) < USERBLOCK or want != digest.encode() + b"\n" or head[len(SEAL) + 65:].strip(b"\0"):
        parts = _changed_parts(path)
        return ("its bytes do not match the SHA-256 written with it (truncated or changed"
                + (f"; changed: {', '.join(parts)}" if parts else "") + ")")
    return None


def _changed_parts(path: Path, most: int = 5) -> list[str]:
    """The datasets and attributes of ``path`` whose checksums do not match (as far as it reads)."""
    try:
        with h5py.File(path, "r") as f:
            sums = json.loads(f.attrs["checksums"])
            bad = []
            for name, want in sums.items():
                obj_name, _, attr = name.partition("@")
                try:
                    value = f[obj_name].attrs[attr] if attr else f[obj_name][()]
                    ok = _digest(value if attr else np.asarray(value)) == want
                except Exception:  # noqa: BLE001 - unreadable counts as changed
                    ok = False
                if not ok:
                    bad.append(name.lstrip("/"))
            return bad[:most] + ([f"{len(bad) - most} more"] if len(bad) > most else [])
    except Exception:  # noqa: BLE001 - a damaged file: the seal's verdict stands without names
        return []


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
    sums = {"/@config": _digest(config_json)}
    with atomic_file(target, durable=True) as raw:
        with h5py.File(raw, "w", userblock_size=USERBLOCK) as f:
            f.attrs.update(format=FORMAT, glaze_version=version, scene_digest=scene_digest(config_json),
                           config=config_json, step=step, time=sim.time, device=str(sim.device))
            fg = f.create_group("fields")
            for name, arr in st.fields.items():
                _dataset(fg, name, np.ascontiguousarray(arr.numpy()), sums)
            _dataset(f, "particle_count", st.particle_count.numpy(), sums)
            sg = f.create_group("stages")
            for i, stage in enumerate(sim.stages):
                _write_group(sg.create_group(f"{i:03d}_{stage.slot}_{stage.name}"), stage.state_dict(st), sums)
            og = f.create_group("observers")
            for i, ob in enumerate(sim.observers):
                if not isinstance(ob, CheckpointWriter):
                    _write_group(og.create_group(f"{i:03d}_{ob.name}"), ob.state_dict(), sums)
            f.attrs["checksums"] = json.dumps(sums, sort_keys=True)
        raw.flush()
        _seal(raw)
    return target


def checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """(step, path) of the checkpoint files in ``folder``, oldest first."""
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := NAME.match(p.name))]
    return sorted(found)


def _refusal(path: Path, version: str) -> str | None:
    """Why ``path`` is a checkpoint this glaze must not resume (another format or version), if readable."""
    try:
        with h5py.File(path, "r") as f:
            fmt, ver = f.attrs.get("format"), f.attrs.get("glaze_version")
    except Exception:  # noqa: BLE001 - unreadable: damage() says so
        return None
    if fmt != FORMAT:
        return f"checkpoint {path}: not a glaze checkpoint of format {FORMAT} (format {fmt!r}, glaze {ver})"
    if ver != version:
        return f"checkpoint {path} was written by glaze {ver}, this is glaze {version}: resume it with that version"
    return None


def verify(path: Path, version: str) -> None:
    """Refuse (CheckpointError, naming ``path``) a checkpoint of another format or version, or a damaged one."""
    if why := _refusal(path, version):
        raise CheckpointError(why)
    if why := damage(path):
        raise CheckpointError(f"checkpoint {path} is damaged: {why}")


def locate(resume: str | Path, folder: Path | None, version: str, fallback: bool = False
           ) -> tuple[Path, list[str]]:
    """The newest checkpoint for ``--resume RESUME``, verified, and notes of the ones passed over.

    ``RESUME`` is a checkpoint file, a checkpoint folder, or the run's output index (whose
    checkpoints are in ``folder``, from the scene's ``[checkpoint]``). A damaged newest
    checkpoint is refused, naming it and the newest intact older one; with ``fallback``
    that older one is returned, and the notes say which were passed over and why.
    """
    r = Path(resume)
    if r.is_file() and NAME.match(r.name):
        verify(r, version)
        return r, []
    where = r if r.is_dir() and checkpoints(r) else folder if folder is not None else r.with_name(r.name + ".ckpt")
    found = checkpoints(where)
    if not found:
        raise CheckpointError(f"--resume {resume}: no complete checkpoint in {where} "
                              f"(a run writes them when its scene has a [checkpoint] section or --checkpoint-every)")
    damaged: list[str] = []
    for _, path in reversed(found):
        if why := _refusal(path, version):
            raise CheckpointError(why)
        if why := damage(path):
            damaged.append(f"checkpoint {path} is damaged: {why}")
            continue
        if damaged and not fallback:
            raise CheckpointError(f"{damaged[0]}; the older checkpoint {path} is intact: add --fallback to resume "
                                  f"from it (the steps after it are run again)")
        return path, [f"{d}; passed over (--fallback)" for d in damaged] + (
            [f"resuming from the older checkpoint {path}"] if damaged else [])
    raise CheckpointError(f"{damaged[0]}" + (f"; and the {len(damaged) - 1} older ones too" if len(damaged) > 1 else
                                              "; no older checkpoint in " + str(where)))


def saved_settings(path: Path) -> dict | None:
    """The ``[checkpoint]`` settings of the run that wrote checkpoint ``path`` (None if unreadable)."""
    try:
        with h5py.File(path, "r") as f:
            return json.loads(f.attrs["config"]).get("checkpoint")
    except (OSError, KeyError, ValueError):
        return None


def restore(sim, path: Path, config_json: str, version: str, verified: bool = False) -> int:
    """Load checkpoint ``path`` into a freshly allocated ``sim``; return its step.

    Refuses (CheckpointError) a damaged checkpoint (unless ``verified`` by :func:`locate`
    already), or one of another format, glaze version or scene.
    Observers' saved states go to ``sim.resume_states``: ``Simulation.run`` hands them to
    ``on_resume``.
    """
    if not verified:
        verify(path, version)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise CheckpointError(f"checkpoint {path}: cannot read: {exc}") from None
    with f:
        a = f.attrs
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
