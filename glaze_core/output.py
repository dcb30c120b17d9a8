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

- Every file is first written as an unnamed file in its target folder (``O_TMPFILE``;
  where the file system lacks it, an ``O_EXCL`` file with a random name) and given its
  name only when complete, so a reader always sees a valid index whose links all point
  at complete files, and a killed run leaves no temporary file behind. Two exceptions,
  both removed by the next run to the same path: a named fallback, and a kill in the
  instant between naming a new index and renaming it over the old one (two system calls).
- A new run writes beside the previous one (its own ``<run>`` folder) and replaces the
  previous index only when its first snapshot is complete; only then is the previous
  run's folder removed. A run that fails before its first snapshot leaves the previous
  run byte-identical.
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
import errno
import fcntl
import io
import json
import os
import secrets
import shutil
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import h5py
import numpy as np
from pydantic import Field

from .errors import GlazeError
from .model import StageParams
from .observers import Observer

FORMAT = "glaze-snapshots-2"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
TMP_MARK = ".tmp-"  # named temporaries: ".<target name>.tmp-<random hex>"
RUN_PREFIX = "run-"


# -- atomic files -----------------------------------------------------------------------------------

_AT_FDCWD, _AT_EMPTY_PATH = -100, 0x1000
_unnamed_works: bool | None = None  # probed once: O_TMPFILE and a way to name such a file


def _link_unnamed(fd: int, dest: Path) -> None:
    """Give the unnamed file ``fd`` the name ``dest`` (fails if it exists): linkat(AT_EMPTY_PATH),
    else through /proc/self/fd."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.linkat(fd, b"", _AT_FDCWD, os.fsencode(dest), _AT_EMPTY_PATH) == 0:
        return
    err = ctypes.get_errno()
    if err == errno.EEXIST:
        raise FileExistsError(err, os.strerror(err), str(dest))
    os.link(f"/proc/self/fd/{fd}", dest, follow_symlinks=True)


def _unnamed_supported(folder: Path) -> bool:
    global _unnamed_works
    if _unnamed_works is None:
        try:
            fd = os.open(folder, os.O_TMPFILE | os.O_RDWR, 0o600)
        except (AttributeError, OSError):
            _unnamed_works = False
        else:
            probe = folder / f".probe{TMP_MARK}{secrets.token_hex(8)}"
            try:
                _link_unnamed(fd, probe)
                os.unlink(probe)
                _unnamed_works = True
            except OSError:
                _unnamed_works = False
            finally:
                os.close(fd)
    return _unnamed_works


def _open_unnamed(folder: Path) -> tuple[int, Path | None]:
    """An fd of a new file in ``folder``: unnamed (O_TMPFILE), else named at random with O_EXCL."""
    if _unnamed_supported(folder):
        try:
            return os.open(folder, os.O_TMPFILE | os.O_RDWR, 0o666), None
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL):
                raise
    name = folder / f".tmp{TMP_MARK}{secrets.token_hex(8)}"
    return os.open(name, os.O_CREAT | os.O_EXCL | os.O_RDWR | getattr(os, "O_NOFOLLOW", 0), 0o666), name


@contextlib.contextmanager
def atomic_file(target: str | Path, replace: bool = True, durable: bool = False) -> Iterator[io.BufferedRandom]:
    """Write ``target`` all at once: yields a binary file in the target's folder that gets the
    target's name only when the block ends without an exception (an existing target is
    replaced atomically when ``replace``; else it must not exist). On any exception the
    unfinished file is gone. ``durable`` also fsyncs the file and then its folder (survives
    a power cut, not only a kill). Snapshots, the index and checkpoints use it.
    """
    target = Path(target)
    fd, named = _open_unnamed(target.parent)
    f = os.fdopen(fd, "w+b")
    try:
        yield f
        f.flush()
        if durable:
            os.fsync(fd)
        if named is None:  # give the unnamed file a name: straight to a new target, else beside it and rename
            if not replace:
                _link_unnamed(fd, target)
            else:
                named = target.with_name(f".{target.name}{TMP_MARK}{secrets.token_hex(8)}")
                _link_unnamed(fd, named)
        if named is not None:
            if replace:
                os.replace(named, target)
            else:
                os.link(named, target)  # fails if the target exists
                os.unlink(named)
            named = None
        if durable:
            dfd = os.open(target.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
    finally:
        f.close()
        if named is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(named)


def remove_stale_temporaries(folder: Path) -> None:
    """Delete named temporaries (``.*.tmp-*``) a killed run left in ``folder``."""
    with contextlib.suppress(FileNotFoundError):
        for p in folder.iterdir():
            if p.name.startswith(".") and TMP_MARK in p.name and p.is_file():
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()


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
        fd, named = _open_unnamed(folder)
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


def check_target(path: Path, kind: str, suffixes: tuple[str, ...] = (), protect: tuple[Path, ...] = ()
                 ) -> str | None:
    """Why ``path`` cannot be written by a run (None when it can).

    ``kind`` is ``"file"`` or ``"dir"``. A file must end in one of ``suffixes`` (when
    given), must not be a directory or one of ``protect`` (the scene file), and its folder
    must be creatable and writable; a folder must not be a file.
    """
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
    folder = path.parent if kind == "file" else path
    base = _nearest_existing(folder)
    if not base.is_dir():
        return f"{str(base)!r} is not a directory, so {str(path)!r} cannot be created below it"
    return _probe_writable(base)


def check_output_index(path: Path, protect: tuple[Path, ...] = ()) -> str | None:
    """Why ``path`` cannot be a run's index (None when it can): :func:`check_target`, plus an
    existing file must be a glaze index (any other file, HDF5 or not, is never replaced),
    and ``path.d`` must not be a file."""
    why = check_target(path, "file", (".h5",), protect)
    if why:
        return why
    if path.is_file() and not is_glaze_index(path):
        return f"{str(path)!r} exists and is not a glaze snapshot index; refusing to replace it"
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
        for p in self.snap_dir.iterdir():  # runs killed before their first snapshot
            if p.is_dir() and p.name.startswith(RUN_PREFIX) and p.name != keep:
                shutil.rmtree(p, ignore_errors=True)
        self.run_folder.mkdir()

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
        self.run_folder.mkdir(exist_ok=True)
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
        if not self.steps and self.run_folder.is_dir():
            shutil.rmtree(self.run_folder, ignore_errors=True)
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
        for p in self.snap_dir.iterdir():
            if p.name != self.run_id:
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)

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

class Snapshot(Mapping):
    """One snapshot, read lazily: ``snap["cell_T"]`` reads that dataset when asked for;
    ``snap["step"]`` and ``snap["time"]`` [s] come from the file's attributes."""

    def __init__(self, file: Path, step: int):
        self.file = file
        self.step = step
        with h5py.File(file, "r") as f:
            self.time = float(f.attrs["time"])
            self._names = []
            for name in f:
                link = f.get(name, getlink=True)
                obj = f.get(name) if isinstance(link, h5py.HardLink) else None
                if isinstance(obj, h5py.Dataset) and obj.external is None and not obj.is_virtual:
                    self._names.append(name)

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
    """A run's config and its snapshots (lazy :class:`Snapshot` mappings), oldest first.

    Safe on a file from elsewhere: it must be a glaze index, every link must be an
    external link to a file inside this index's own ``.d`` folder (no absolute path, no
    ``..``, no symlink out of it), and datasets with external or virtual storage are
    skipped. Anything else is refused with :class:`GlazeError` naming the link.
    """
    path = Path(path)
    if not is_glaze_index(path):
        raise GlazeError(f"{str(path)!r}: not a glaze snapshot index")
    root = os.path.realpath(path.with_name(path.name + ".d"))
    out = []
    with h5py.File(path, "r") as f:
        config = json.loads(f.attrs["config"])
        g = f["snapshots"]
        for s in f["steps"][()]:
            name = f"step_{int(s):06d}"
            link = g.get(name, getlink=True)
            if not isinstance(link, h5py.ExternalLink) or link.path != "/":
                raise GlazeError(f"{str(path)!r}: snapshots/{name} is not an external link to a snapshot file")
            rel = Path(link.filename)
            target = os.path.realpath(path.parent / rel)
            if rel.is_absolute() or ".." in rel.parts or not target.startswith(root + os.sep):
                raise GlazeError(f"{str(path)!r}: snapshots/{name} points outside {str(path)!r}.d: "
                                 f"{link.filename!r}")
            out.append(Snapshot(Path(target), int(s)))
    return config, out
