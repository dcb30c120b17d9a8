"""The one rule for every file glaze writes: complete or absent, never over what glaze did not write.

1. **Complete or absent.** A file is written under a temporary name in its target folder
   (:func:`atomic_file`: an unnamed ``O_TMPFILE`` file; :func:`writing`: a hidden
   ``.<name>.tmp-<hex><suffix>``, for writers that need a path), flushed and fsynced, and
   renamed over the target only when complete. A kill at any moment leaves the previous file
   or the new one under the final name, never a part; an exception (``KeyboardInterrupt``
   included) removes the temporary; a named temporary left by a kill -9 is removed by the next
   write to the same target (or folder, :func:`remove_stale_temporaries`).
2. **Never over a file glaze did not write** (unless ``force``, the CLI's ``--force``). A
   file is glaze's when :func:`glaze_kind` recognises it:

   - by a mark inside it: an HDF5 file whose root attribute ``format`` starts with ``glaze-``
     (the run index ``glaze-snapshots-*``, checkpoints, ``glaze-surfaces-*``,
     ``glaze-vtkhdf-*``), a PLY whose header has a ``comment glaze ...`` line, an OBJ whose
     first line starts ``# glaze``, a JSON Schema (``$defs``) titled as glaze's (``glaze schema``);
   - else by the folder's manifest ``.glaze-files`` (JSON: file name -> kind, the run that
     wrote it, and the inode, size and mtime the file had when written; a file edited or
     replaced since no longer matches and is no longer glaze's). :func:`writing` records
     every file it writes there (USD stages, PNG and GIF images, CSV tables, and the rest).

   A glaze file of another kind (the run's index under ``export --to vtkhdf --out RUN.h5``)
   is never replaced (``force`` does not override it either), and neither is one that another
   run (whose index still exists) wrote: two runs into one folder do not overwrite each
   other's previews.
3. **Never deleting what glaze did not create.** A run folder (``RUN.h5.d/run-*``) holds a
   marker file ``.glaze-run`` (:func:`mark_run_folder`); only marked run folders, real
   directories, not symlinks, are pruned (:func:`prune_run_folder`).

Every refusal and every failed write (a full disk, a read-only folder) is a
``glaze_core.errors.UnsafeWrite`` (a ``GlazeError``: exit 2) naming the path.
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
import stat
from collections.abc import Iterator
from pathlib import Path

from .errors import UnsafeWrite

TMP_MARK = ".tmp-"  # named temporaries: ".<target name>.tmp-<random hex>[<suffix>]"
MANIFEST = ".glaze-files"
RUN_MARKER = ".glaze-run"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
#: the longest file name glaze writes (bytes): its temporaries add 22 + the suffix to the 255 of Linux file systems
NAME_MAX = 200
#: glaze file kinds marked inside the file (HDF5 ``format`` attribute prefix -> kind)
HDF5_KINDS = {"glaze-snapshots-": "index", "glaze-checkpoint-": "checkpoint", "glaze-surfaces-": "surfaces",
              "glaze-vtkhdf-": "vtkhdf"}
SCHEMA_TITLES = ("SceneConfig", "glaze built-in plugin parameters")
KIND_NAMES = {"index": "glaze run index", "checkpoint": "glaze checkpoint", "surfaces": "glaze surface file",
              "vtkhdf": "glaze VTKHDF export", "usd": "glaze USD export", "ply": "glaze PLY file",
              "obj": "glaze OBJ file", "png": "glaze image", "gif": "glaze animation", "mp4": "glaze movie",
              "csv": "glaze table",
              "schema": "glaze JSON Schema"}


def _q(path) -> str:
    return repr(str(path))


# -- names ------------------------------------------------------------------------------------------

def name_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot name a file glaze writes (None when it can): a NUL byte, text that is not
    UTF-8 (a lone surrogate from undecodable bytes), or a component longer than :data:`NAME_MAX` bytes."""
    text = str(path)
    if "\x00" in text:
        return f"{text!r} holds a NUL byte"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raw = os.fsencode(text)
        return f"{raw!r} is not valid UTF-8 (glaze keeps paths as UTF-8 text in its files)"
    for part in Path(text).parts:
        n = len(part.encode("utf-8"))
        if n > NAME_MAX:
            return f"the name {part[:40]!r}... is {n} bytes long; glaze writes names of at most {NAME_MAX} bytes"
    return None


# -- atomic files (unnamed until complete) ----------------------------------------------------------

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


def open_unnamed(folder: Path) -> tuple[int, Path | None]:
    """An fd of a new file in ``folder``: unnamed (O_TMPFILE), else named at random with O_EXCL."""
    if _unnamed_supported(folder):
        try:
            return os.open(folder, os.O_TMPFILE | os.O_RDWR, 0o666), None
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL):
                raise
    name = folder / f".tmp{TMP_MARK}{secrets.token_hex(8)}"
    return os.open(name, os.O_CREAT | os.O_EXCL | os.O_RDWR | getattr(os, "O_NOFOLLOW", 0), 0o666), name


def _fsync_folder(folder: Path) -> None:
    dfd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


@contextlib.contextmanager
def atomic_file(target: str | Path, replace: bool = True, durable: bool = False) -> Iterator[io.BufferedRandom]:
    """Write ``target`` all at once: yields a binary file in the target's folder that gets the
    target's name only when the block ends without an exception (an existing target is
    replaced atomically when ``replace``; else it must not exist). On any exception the
    unfinished file is gone. ``durable`` also fsyncs the file and then its folder (survives
    a power cut, not only a kill). Snapshots, the index and checkpoints use it; it does not
    check what it replaces (their callers do: ``output.check_output_index``).
    """
    target = Path(target)
    fd, named = open_unnamed(target.parent)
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
            _fsync_folder(target.parent)
    finally:
        f.close()
        if named is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(named)


def remove_stale_temporaries(folder: Path, name: str | None = None) -> None:
    """Delete named temporaries (``.*.tmp-*``; of the target ``name`` only, when given) a killed
    writer left in ``folder``."""
    start = f".{name}{TMP_MARK}" if name else "."
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        for p in folder.iterdir():
            if p.name.startswith(start) and TMP_MARK in p.name and p.is_file() and not p.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()


# -- what glaze wrote -------------------------------------------------------------------------------

def _hdf5_kind(path: Path) -> str | None:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format", "")
    except (OSError, ValueError):
        return None
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    return next((k for prefix, k in HDF5_KINDS.items() if isinstance(fmt, str) and fmt.startswith(prefix)), None)


def _sniff(path: Path) -> str | None:
    """The kind of glaze file ``path`` is by the mark inside it (module docs), None without one."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return None
    if head.startswith(HDF5_SIGNATURE):
        return _hdf5_kind(path)
    if head.startswith(b"ply\n"):
        header = head.split(b"end_header", 1)[0].split(b"\n")
        return "ply" if any(line.startswith(b"comment glaze") for line in header) else None
    if head.startswith(b"# glaze"):
        return "obj"
    if head.lstrip().startswith(b"{") and path.suffix == ".json":
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if isinstance(doc, dict) and "$defs" in doc and doc.get("title") in SCHEMA_TITLES:
            return "schema"
    return None


def _read_manifest(folder: Path) -> dict:
    try:
        with open(folder / MANIFEST, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError):
        return {}
    files = doc.get("files") if isinstance(doc, dict) else None
    return files if isinstance(files, dict) else {}


def _identity(st: os.stat_result) -> list[int]:
    return [st.st_ino, st.st_size, st.st_mtime_ns]


def recorded(path: Path) -> dict | None:
    """The manifest entry of ``path`` (``kind``, ``owner``) when the file there is still the one glaze wrote."""
    try:
        st = os.lstat(path)
    except OSError:
        return None
    entry = _read_manifest(path.parent).get(path.name)
    if isinstance(entry, dict) and entry.get("id") == _identity(st):
        return entry
    return None


def glaze_kind(path: str | Path) -> str | None:
    """The kind of glaze file at ``path`` (``"index"``, ``"ply"``, ...; see :data:`KIND_NAMES`), None
    when glaze did not write it (or it is not a regular file)."""
    path = Path(path)
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
    except OSError:
        return None
    entry = recorded(path)
    return str(entry["kind"]) if entry else _sniff(path)


def _record(target: Path, kind: str, owner: str | None, st: os.stat_result) -> None:
    """Add ``target`` to its folder's manifest (under an flock of the manifest; entries whose file has
    gone or changed are dropped)."""
    folder = target.parent
    fd = os.open(folder / MANIFEST, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
    with os.fdopen(fd, "r+", encoding="utf-8") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            doc = json.loads(f.read() or "{}")
            files = doc.get("files", {}) if isinstance(doc, dict) else {}
        except ValueError:
            files = {}
        kept = {}
        for name, entry in files.items() if isinstance(files, dict) else ():
            with contextlib.suppress(OSError, TypeError):
                if isinstance(entry, dict) and entry.get("id") == _identity(os.lstat(folder / name)):
                    kept[name] = entry
        kept[target.name] = {"kind": kind, "owner": owner, "id": _identity(st)}
        f.seek(0)
        f.write(json.dumps({"format": "glaze-files-1", "files": kept}, sort_keys=True))
        f.truncate()
        f.flush()


# -- checks -----------------------------------------------------------------------------------------

def _other_run(owner: str | None, entry_owner) -> bool:
    """True when ``entry_owner`` (an absolute path) is another run than ``owner`` whose index still exists."""
    return (bool(owner) and isinstance(entry_owner, str) and entry_owner != os.path.realpath(owner)
            and os.path.isfile(entry_owner))


def replace_problem(target: str | Path, kind: str, owner: str | None = None, force: bool = False,
                    protect: tuple = ()) -> str | None:
    """Why glaze must not write a ``kind`` file at ``target`` (None when it may): a directory or a
    non-regular file is there, one of ``protect`` (a command's input) is, a file glaze did not
    write (unless ``force``), a glaze file of another kind, or one another run wrote."""
    target = Path(target)
    if (why := name_problem(target)) is not None:
        return why
    for p in protect:
        with contextlib.suppress(OSError):
            if os.path.lexists(target) and os.path.lexists(p) and os.path.samefile(target, p):
                return f"{_q(target)} is {_q(p)}, which this command reads; refusing to replace it"
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"{_q(target)}: {exc.strerror or exc}"
    if stat.S_ISDIR(st.st_mode):
        return f"{_q(target)} is a directory"
    if not stat.S_ISREG(st.st_mode):
        what = "a symbolic link" if stat.S_ISLNK(st.st_mode) else "not a regular file"
        return None if force else f"{_q(target)} is {what}; refusing to replace it (--force replaces it)"
    entry = recorded(target)
    found = str(entry["kind"]) if entry else _sniff(target)
    if found is None:
        return None if force else (f"{_q(target)} exists and glaze did not write it; refusing to replace it "
                                   "(--force replaces it)")
    if found != kind:
        return (f"{_q(target)} is a {KIND_NAMES.get(found, found)}, not a {KIND_NAMES.get(kind, kind)}; "
                "refusing to replace it")
    if entry and not force and _other_run(owner, entry.get("owner")):
        return (f"{_q(target)} was written for the run {entry['owner']!r}; refusing to replace it (give this run "
                "its own folder or file name, or --force)")
    return None


def check_replace(target: str | Path, kind: str, owner: str | None = None, force: bool = False,
                  protect: tuple = ()) -> None:
    """:func:`replace_problem` as an :class:`UnsafeWrite`."""
    if (why := replace_problem(target, kind, owner, force, protect)) is not None:
        raise UnsafeWrite(why)


def check_folder(folder: str | Path, what: str = "folder") -> Path:
    """``folder`` if glaze may put its files there (it need not exist yet), else an :class:`UnsafeWrite`
    naming it: a bad name, a regular file (or another non-folder) at it or at a parent."""
    folder = Path(folder)
    if (why := name_problem(folder)) is not None:
        raise UnsafeWrite(f"{what} {why}")
    p = folder
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise UnsafeWrite(f"{what} {_q(folder)}: {_q(p)} exists and is not a directory")
    return folder


def ensure_folder(folder: str | Path, what: str = "folder") -> Path:
    """Create ``folder`` (and its parents) for glaze's files, or an :class:`UnsafeWrite` naming it: a
    regular file (or another non-folder) in the way, a bad name, no permission."""
    folder = check_folder(folder, what)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UnsafeWrite(f"cannot create the {what} {_q(folder)}: {exc.strerror or exc}") from None
    return folder


# -- writing ----------------------------------------------------------------------------------------

@contextlib.contextmanager
def writing(target: str | Path, kind: str, *, owner: str | None = None, force: bool = False,
            protect: tuple = (), record: bool = True) -> Iterator[Path]:
    """Write a ``kind`` file at ``target`` by the rule (module docs): checks the target
    (:func:`check_replace`), yields a temporary path in the target's folder (with the target's
    suffix, for writers that choose a format by it) for the caller to write, then fsyncs it,
    records it in the folder's manifest (unless ``record`` is off: kinds marked inside the file)
    and renames it over the target. Any exception removes the temporary and leaves the target as
    it was; an ``OSError`` (a full disk) becomes an :class:`UnsafeWrite` naming the target.
    ``owner``: the run the file is written for (its index path), so another run's file is not
    replaced.
    """
    target = Path(target)
    owner = os.path.realpath(owner) if owner else None
    check_replace(target, kind, owner, force, protect)
    ensure_folder(target.parent)
    remove_stale_temporaries(target.parent, target.name)
    tmp = target.with_name(f".{target.name}{TMP_MARK}{secrets.token_hex(8)}{target.suffix}")
    try:
        try:
            yield tmp
            fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
            try:
                os.fsync(fd)
                st = os.fstat(fd)
            finally:
                os.close(fd)
            check_replace(target, kind, owner, force, protect)  # nothing came in its place meanwhile
            if record:
                _record(target, kind, owner, st)
            os.replace(tmp, target)
            _fsync_folder(target.parent)
        except OSError as exc:
            raise UnsafeWrite(f"cannot write {_q(target)}: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def write_bytes(target: str | Path, data: bytes, kind: str, **rule) -> Path:
    """Write ``data`` to ``target`` by the rule (:func:`writing`); returns the target."""
    with writing(target, kind, **rule) as tmp, open(tmp, "xb") as f:
        f.write(data)
    return Path(target)


def write_hdf5(target: str | Path, kind: str, fill, **rule) -> Path:
    """Write an HDF5 file by the rule: ``fill(h5py.File)`` builds it in memory, then its bytes are written
    (:func:`write_bytes`). HDF5 writing to a file that fails (a full disk) reports late, from
    destructors, and can crash the process; bytes in memory fail as one clean ``OSError``."""
    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        fill(f)
    return write_bytes(target, buf.getvalue(), kind, **rule)


# -- run folders ------------------------------------------------------------------------------------

def mark_run_folder(folder: Path, run_id: str) -> None:
    """Create ``folder`` (a run's own folder of snapshots) holding the marker that lets glaze prune it."""
    folder.mkdir(exist_ok=True)
    marker = folder / RUN_MARKER
    if not is_run_folder(folder):
        with atomic_file(marker) as f:
            f.write(f"glaze run folder {run_id}\n".encode())


def is_run_folder(path: Path) -> bool:
    """True when ``path`` is a real directory (not a symlink) holding glaze's run marker (a regular file)."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode) and stat.S_ISREG(os.lstat(path / RUN_MARKER).st_mode)
    except OSError:
        return False


def prune_run_folder(path: Path) -> bool:
    """Delete ``path`` when it is a marked run folder (:func:`is_run_folder`); anything else is left alone.
    Returns whether it was deleted."""
    if not is_run_folder(path):
        return False
    shutil.rmtree(path, ignore_errors=True)
    return True
