"""HDF5 output that survives a kill at any moment and never loses an earlier run.

Layout for ``run.h5``:

- ``run.h5`` (the index): attributes ``format`` (``glaze-snapshots-2``), ``config`` (the
  resolved scene as JSON), ``glaze_version``, ``device``, ``run`` (this run's id); group
  ``snapshots`` holding one HDF5 *external link* per completed snapshot,
  ``step_000010 -> run.h5.d/<run>/step_000010.h5:/``; dataset ``steps`` (int64, the
  linked steps in order). The index holds no field data.
- ``run.h5.d/<run>/step_NNNNNN.h5``: one file per snapshot, attributes ``step`` and
  ``time`` [s], one dataset per stored field (particle fields hold the live particles
  only; each dataset's attributes give ``unit``, ``location`` and ``description``).

What is guaranteed:

- Every file is first written (``safe_files.atomic_file``) as an unnamed file in its target folder (``O_TMPFILE``;
  where the file system lacks it, an ``O_EXCL`` file with a random name) and given its
  name only when complete, so a reader always sees a valid index whose links all point
  at complete files, and a killed run leaves no temporary file behind. Two exceptions,
  both removed by the next run to the same path: a named fallback, and a kill in the
  instant between naming a new index and renaming it over the old one (two system calls).
- A new run writes beside the previous one (its own ``<run>`` folder, holding the marker
  ``.glaze-run``) and replaces the previous index only when its first snapshot is complete;
  only then is the previous run's folder removed. Only marked run folders are ever removed
  (``safe_files.prune_run_folder``): a user's own ``RUN.h5.d`` folder, or the folder a
  symlink ``RUN.h5.d`` points at, keeps everything glaze did not put there. A run that
  fails before its first snapshot leaves the previous run byte-identical.
- Each snapshot appends one link to the index (the index is copied and extended, never
  rebuilt from its list of steps) and the extended index replaces the old one atomically.
- ``keep_last = N`` keeps the N newest snapshots: older ones are unlinked from the index,
  then deleted.
- Two runs cannot write to the same index at once (an ``flock`` on ``run.h5.d``).

h5py follows the links transparently: ``h5py.File("run.h5")["snapshots/step_000010/cell_T"]``;
:func:`read_snapshots` reads an index it did not write safely (see there).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import secrets
import time
from collections.abc import Mapping
from pathlib import Path

import h5py
import numpy as np
from pydantic import Field

from .errors import GlazeError
from .model import StageParams
from .observers import Observer
from .safe_files import TMP_MARK, atomic_file  # noqa: F401  (re-exported: checkpoint.py and tests import them here)
from .safe_files import (HDF5_SIGNATURE, glaze_kind, is_run_folder, mark_run_folder, name_problem, open_unnamed,
                         prune_run_folder, remove_stale_temporaries)

FORMAT = "glaze-snapshots-2"
RUN_PREFIX = "run-"

def is_glaze_index(path: Path) -> bool:
    """True when ``path`` is an HDF5 file whose ``format`` attribute names a glaze snapshot index."""
    try:
        with open(path, "rb") as f:
            if f.read(8) != HDF5_SIGNATURE:
                return False
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format", "")
    except OSError:
        return False
    return isinstance(fmt, str) and fmt.startswith("glaze-snapshots-")


# -- checks done before a run -----------------------------------------------------------------------

def _probe_writable(folder: Path) -> str | None:
    """Why files cannot be created in ``folder`` (None if they can); leaves nothing behind."""
    try:
        fd, named = open_unnamed(folder)
    except OSError as exc:
        return f"cannot create files in {str(folder)!r}: {exc.strerror or exc}"
    os.close(fd)
    if named is not None:
        with contextlib.suppress(OSError):
            os.unlink(named)
    return None


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        p = p.parent
    return p


def _same(a: Path, b: Path | None) -> bool:
    if b is None:
        return False
    try:
        return os.path.realpath(a) == os.path.realpath(b) or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def check_target(path: Path, kind: str, suffixes: tuple[str, ...] = (), protect: tuple[Path, ...] = (),
                 force: bool = False) -> str | None:
    """Why ``path`` cannot be written by a run (None when it can).

    ``kind`` is ``"file"`` or ``"dir"``. The name must be one glaze can write
    (``safe_files.name_problem``). A file must end in one of ``suffixes`` (when given), must
    not be a directory, one of ``protect`` (the scene file) or a file glaze did not write
    (``safe_files.glaze_kind``; ``force`` allows one), and its folder must be creatable and
    writable; a folder must not be a file.
    """
    if (why := name_problem(path)) is not None:
        return why
    if kind == "file":
        if path.is_dir():
            return f"{str(path)!r} is a directory"
        if suffixes and path.suffix.lower() not in suffixes:
            return f"{str(path)!r} must end in {' or '.join(suffixes)}"
        if os.path.lexists(path) and not path.is_file():
            return f"{str(path)!r} exists and is not a regular file"
    elif os.path.lexists(path) and not path.is_dir():
        return f"{str(path)!r} exists and is not a directory"
    for other in protect:
        if _same(path, other):
            return f"{str(path)!r} is the scene file itself; refusing to overwrite it"
    if kind == "file" and not force and os.path.lexists(path) and glaze_kind(path) is None:
        return f"{str(path)!r} exists and glaze did not write it; refusing to replace it (--force replaces it)"
    folder = path.parent if kind == "file" else path
    base = _nearest_existing(folder)
    if not base.is_dir():
        return f"{str(base)!r} is not a directory, so {str(path)!r} cannot be created below it"
    return _probe_writable(base)


def check_output_index(path: Path, protect: tuple[Path, ...] = (), force: bool = False) -> str | None:
    """Why ``path`` cannot be a run's index (None when it can): :func:`check_target`, plus an
    existing file must be a glaze index (another glaze file, a checkpoint say, is never replaced;
    a file glaze did not write only with ``force``), and ``path.d`` must not be a file."""
    if name_problem(path) is None and path.is_file() and not is_glaze_index(path) and not any(
            _same(path, p) for p in protect) and (not force or glaze_kind(path) is not None):
        return f"{str(path)!r} exists and is not a glaze snapshot index; refusing to replace it"
    why = check_target(path, "file", (".h5",), protect, force)
    if why:
        return why
    snap_dir = path.with_name(path.name + ".d")
    if os.path.lexists(snap_dir) and not snap_dir.is_dir():
        return f"{str(snap_dir)!r} (the snapshot folder) exists and is not a directory"
    return None


# -- the writer ------------------------------------------------------------------------------------

class HDF5WriterParams(StageParams):
    path: str = Field(min_length=1, description="index file path (.h5)")
    every: int = Field(1, ge=1, le=100_000_000, description="snapshot every N steps [1]")
    fields: list[str] = Field(default_factory=list, max_length=256,
                              description="fields to store (empty: all allocated)")
    keep_last: int = Field(0, ge=0, le=100_000_000, description="keep only the newest N snapshots (0: all) [1]")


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
        self.run_id = f"{RUN_PREFIX}{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(3)}"
        self.run_folder = self.snap_dir / self.run_id
        self._index: bytes | None = None
        self._lock_fd: int | None = None

    # lifecycle
    def on_start(self, sim) -> None:
        self._choose_fields(sim)
        self.snap_dir.mkdir(parents=True, exist_ok=True)
        self._lock()
        remove_stale_temporaries(self.path.parent)
        remove_stale_temporaries(self.snap_dir)
        keep = self._indexed_run()
        for p in self.snap_dir.iterdir():  # runs killed before their first snapshot (marked run folders only)
            if p.name.startswith(RUN_PREFIX) and p.name != keep:
                prune_run_folder(p)
        mark_run_folder(self.run_folder, self.run_id)

    def _choose_fields(self, sim) -> None:
        self.device = str(sim.device)
        self.fields = list(self.params.fields) or list(sim.state.fields)
        for name in ("particle_id", "particle_next_id"):  # ids always travel with the particles (exports, resume)
            if sim.state.has(name) and name not in self.fields:
                self.fields.append(name)

    def state_dict(self) -> dict:
        """For a checkpoint: this run's id and the steps its index lists."""
        return {"run_id": self.run_id, "steps": list(self.steps)}

    def on_resume(self, sim, data: dict) -> None:
        """Continue a checkpointed run in its own folder: the index again lists the snapshots up
        to the checkpoint's step (those that exist), and any written after it are deleted."""
        self._choose_fields(sim)
        self.snap_dir.mkdir(parents=True, exist_ok=True)
        self._lock()
        remove_stale_temporaries(self.path.parent)
        remove_stale_temporaries(self.snap_dir)
        self.run_id = str(data.get("run_id", self.run_id))
        self.run_folder = self.snap_dir / self.run_id
        mark_run_folder(self.run_folder, self.run_id)
        for old in self.run_folder.glob("step_*.h5"):
            if int(old.stem.split("_")[1]) > sim.step_index:
                old.unlink()
        kept = [int(s) for s in data.get("steps", [])
                if s <= sim.step_index and (self.run_folder / f"step_{int(s):06d}.h5").is_file()]
        self.steps, self._index = [], None
        if kept:
            self.steps = kept
            self._append_index(kept, [])
            self._drop_other_runs()

    def on_step(self, sim, step: int) -> None:
        st = sim.state
        with atomic_file(self.run_folder / f"step_{step:06d}.h5", replace=False) as raw, h5py.File(raw, "w") as f:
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
        first = self._index is None
        self.steps.append(step)
        dropped = self.steps[: -self.params.keep_last] if self.params.keep_last else []
        self._append_index([step], dropped)
        for s in dropped:
            self.steps.remove(s)
            with contextlib.suppress(FileNotFoundError):
                (self.run_folder / f"step_{s:06d}.h5").unlink()
        if first:  # this run now owns the index: the previous run goes
            self._drop_other_runs()

    def on_end(self, sim, summary: dict) -> None:
        summary["output"] = str(self.path)
        summary["snapshots"] = len(self.steps)

    def close(self) -> None:
        """Release the lock; an empty run folder (no snapshot written) is removed."""
        if not self.steps:
            prune_run_folder(self.run_folder)
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # helpers
    def _lock(self) -> None:
        fd = os.open(self.snap_dir, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise GlazeError(f"output.path: another glaze run is writing to {str(self.path)!r}") from None
        self._lock_fd = fd

    def _indexed_run(self) -> str | None:
        if not self.path.is_file() or not is_glaze_index(self.path):
            return None
        with h5py.File(self.path, "r") as f:
            run = f.attrs.get("run", None)
        return run if isinstance(run, str) else None

    def _drop_other_runs(self) -> None:
        """Delete the earlier runs' folders: marked run folders only (``safe_files.is_run_folder``), so a
        user's files in ``RUN.h5.d`` (or in the folder it links to) are never touched."""
        for p in self.snap_dir.iterdir():
            if p.name != self.run_id and is_run_folder(p):
                prune_run_folder(p)

    def _append_index(self, new: list[int], dropped: list[int]) -> None:
        """Add links to the snapshots of ``new`` (and unlink ``dropped``) in a copy of the index,
        which then replaces it; the first call creates the index."""
        with atomic_file(self.path) as raw:
            if self._index is None:
                with h5py.File(raw, "w") as f:
                    f.attrs["format"] = FORMAT
                    f.attrs["config"] = self.config_json
                    f.attrs["glaze_version"] = self.version
                    f.attrs["device"] = self.device
                    f.attrs["run"] = self.run_id
                    f.create_group("snapshots")
                    f.create_dataset("steps", shape=(0,), maxshape=(None,), chunks=(1024,), dtype=np.int64)
            else:
                raw.write(self._index)
                raw.seek(0)
            with h5py.File(raw, "r+") as f:
                g = f["snapshots"]
                for step in new:
                    g[f"step_{step:06d}"] = h5py.ExternalLink(
                        f"{self.snap_dir.name}/{self.run_id}/step_{step:06d}.h5", "/")
                for s in dropped:
                    del g[f"step_{s:06d}"]
                steps = f["steps"]
                if dropped:
                    kept = [*(s for s in steps[()] if s not in dropped), *new]
                    steps.resize((len(kept),))
                    steps[:] = kept
                else:
                    steps.resize((steps.shape[0] + len(new),))
                    steps[-len(new):] = new
            raw.seek(0)
            self._index = raw.read()


# -- reading ---------------------------------------------------------------------------------------

def _contained(file: Path, what: str) -> list[str]:
    """The names of the datasets in a snapshot file; any member that is not a dataset stored in the file
    itself (an external or soft link, external raw storage, a virtual dataset) is refused."""
    names = []
    try:
        f = h5py.File(file, "r")
    except OSError as exc:
        raise GlazeError(f"{what}: {str(file)!r} is not a readable HDF5 snapshot ({exc})") from None
    with f:
        for name in f:
            link = f.get(name, getlink=True)
            if not isinstance(link, h5py.HardLink):
                raise GlazeError(f"{what}/{name} is a link ({type(link).__name__}); a snapshot holds its data itself")
            obj = f.get(name)
            if isinstance(obj, h5py.Dataset):
                if obj.external is not None or obj.is_virtual:
                    raise GlazeError(f"{what}/{name} keeps its data outside the snapshot file (external or virtual "
                                     "storage); refused")
                names.append(name)
        if "time" not in f.attrs:
            raise GlazeError(f"{what}: {str(file)!r} has no 'time' attribute; not a glaze snapshot")
    return names


class Snapshot(Mapping):
    """One snapshot, read lazily: ``snap["cell_T"]`` reads that dataset when asked for;
    ``snap["step"]`` and ``snap["time"]`` [s] come from the file's attributes; ``snap.attrs`` holds
    the file's attributes (``step``, ``time``, ``particle_count``)."""

    def __init__(self, file: Path, step: int, what: str = ""):
        self.file = file
        self.step = step
        self._names = _contained(file, what or str(file))
        with h5py.File(file, "r") as f:
            self.attrs = dict(f.attrs)
        self.time = float(self.attrs["time"])

    def __getitem__(self, key: str):
        if key == "step":
            return self.step
        if key == "time":
            return self.time
        if key not in self._names:
            raise KeyError(key)
        with h5py.File(self.file, "r") as f:
            return f[key][()]

    def __iter__(self):
        return iter([*self._names, "step", "time"])

    def __len__(self) -> int:
        return len(self._names) + 2


def read_snapshots(path: str | Path) -> tuple[dict, list[Snapshot]]:
    """A run's config and its snapshots (lazy :class:`Snapshot` mappings), oldest first: the one
    reader of run files (``glaze mesh``, ``export`` and ``render`` read through it too).

    Safe on a file from elsewhere: it must be a glaze index whose ``config`` is a JSON object,
    with a ``snapshots`` group and a ``steps`` dataset; every listed step must be an external
    link to an existing file inside this index's own ``.d`` folder (no absolute path, no
    ``..``, no symlink out of it); a snapshot's members must be datasets stored in it (no
    link, no external raw storage, no virtual dataset). Anything else is refused with a
    :class:`GlazeError` naming the index and the link or dataset.
    """
    path = Path(path)
    if not path.is_file():
        raise GlazeError(f"{str(path)!r}: no such run index (the file `glaze run` writes, e.g. glaze-out/default.h5)")
    if not is_glaze_index(path):
        raise GlazeError(f"{str(path)!r}: not a glaze snapshot index")
    root = os.path.realpath(path.with_name(path.name + ".d"))
    out = []
    with h5py.File(path, "r") as f:
        try:
            config = json.loads(f.attrs["config"])
        except (KeyError, TypeError, ValueError):
            raise GlazeError(f"{str(path)!r}: its 'config' attribute is missing or not JSON") from None
        if not isinstance(config, dict):
            raise GlazeError(f"{str(path)!r}: its 'config' attribute is not a JSON object")
        g = f.get("snapshots", getlink=True)
        if not isinstance(g, h5py.HardLink) or not isinstance(f.get("snapshots"), h5py.Group):
            raise GlazeError(f"{str(path)!r}: no 'snapshots' group")
        g = f["snapshots"]
        steps = f.get("steps") if isinstance(f.get("steps", getlink=True), h5py.HardLink) else None
        if not isinstance(steps, h5py.Dataset) or steps.ndim != 1 or steps.dtype.kind not in "iu":
            raise GlazeError(f"{str(path)!r}: no 'steps' dataset (1-D, integers)")
        for s in steps[()]:
            name = f"step_{int(s):06d}"
            what = f"{str(path)!r}: snapshots/{name}"
            link = g.get(name, getlink=True)
            if not isinstance(link, h5py.ExternalLink) or link.path != "/":
                raise GlazeError(f"{what} is not an external link to a snapshot file")
            rel = Path(link.filename)
            target = os.path.realpath(path.parent / rel)
            if rel.is_absolute() or ".." in rel.parts or not target.startswith(root + os.sep):
                raise GlazeError(f"{what} points outside {str(path)!r}.d: {link.filename!r}")
            if not os.path.isfile(target):
                raise GlazeError(f"{what} points at {link.filename!r}, which does not exist (a dangling link)")
            out.append(Snapshot(Path(target), int(s), what))
    return config, out
