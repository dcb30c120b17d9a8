"""Ctrl-C in the ``glaze`` command: exit status 130, one line, no traceback, no crash at exit.

Where a SIGINT lands decides what it may break, so the command handles it in three ways:

- **While glaze starts** (the Python imports, Warp's above all, before ``cli.main`` runs):
  nothing is open or written yet, so the process says so and ends at once
  (:func:`quiet_start_if_command`, called first thing by ``glaze_core/__init__``, only in the
  ``glaze`` process itself: a notebook keeps Python's ``KeyboardInterrupt``).
- **While a command runs** (:func:`install`): the handler raises :class:`Interrupted`, a
  ``BaseException`` that neither ``except Exception`` nor click's own ``KeyboardInterrupt``
  handling catches, so ``with`` blocks unwind (an unfinished atomic file is dropped) and
  ``cli.main`` prints one line. Inside :func:`shielded` blocks (every observer call: an HDF5
  snapshot, the index, a checkpoint, a CSV; and closing them) the signal only marks itself
  pending and is raised when the block ends, so h5py never sees an exception half-way
  through writing or closing a file (what left "seek of closed file" and a segfault at exit).
  A second Ctrl-C, while the first one unwinds, ends the process at once (status 130).
- **At exit** (:func:`finish`): open HDF5 files are closed, then Warp's device work is
  waited for, streams are flushed and the process ends with ``os._exit``: Python's
  finalisation, which tore down h5py and Warp in no set order (a segfault after a clean
  message, after Ctrl-C or a full disk), does not run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a job ended by Ctrl-C


class Interrupted(BaseException):
    """Ctrl-C while a glaze command runs (raised by the handler :func:`install` sets)."""


class _State:
    installed = False
    depth = 0  # nesting of shielded blocks
    pending = False


def _is_glaze_command() -> bool:
    """True in the ``glaze`` process: the console script, or ``python -m glaze_core[.cli]``."""
    argv = getattr(sys, "orig_argv", sys.argv)
    if sys.argv and os.path.basename(sys.argv[0]) == "glaze":
        return True
    return any(a == "-m" and b in ("glaze_core", "glaze_core.cli") for a, b in zip(argv, argv[1:]))


def _ours_to_handle() -> bool:
    """Only the main thread sets handlers, and a SIGINT the caller ignores (``cmd &`` in a script) stays ignored."""
    return threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN


def _end_at_start(signum, frame) -> None:  # pragma: no cover - exercised in a subprocess
    os.write(2, b"glaze: interrupted while starting; nothing was written\n")
    os._exit(INTERRUPTED)


def quiet_start_if_command() -> None:
    """In the ``glaze`` process, make Ctrl-C during start-up end it at once with status 130 and one line."""
    if _is_glaze_command() and _ours_to_handle():
        signal.signal(signal.SIGINT, _end_at_start)


def _quit_now(signum, frame) -> None:  # pragma: no cover - exercised in a subprocess
    os.write(2, b"glaze: interrupted again; quitting at once\n")
    os._exit(INTERRUPTED)


def _raise_or_defer(signum, frame) -> None:
    """The first Ctrl-C: raise (or, in a shielded block, mark pending); a second one quits at once."""
    signal.signal(signal.SIGINT, _quit_now)
    if _State.depth:
        _State.pending = True
        return
    raise Interrupted


def install() -> None:
    """Ctrl-C raises :class:`Interrupted` (deferred to the end of :func:`shielded` blocks)."""
    if _ours_to_handle():
        signal.signal(signal.SIGINT, _raise_or_defer)
        _State.installed = True


@contextlib.contextmanager
def shielded() -> Iterator[None]:
    """A block Ctrl-C does not cut: a SIGINT during it is raised as :class:`Interrupted` when it ends
    (only where :func:`install` set the handler, i.e. in the ``glaze`` command)."""
    if not _State.installed or threading.current_thread() is not threading.main_thread():
        yield
        return
    _State.depth += 1
    try:
        yield
    finally:
        _State.depth -= 1
    if _State.depth == 0 and _State.pending:
        _State.pending = False
        raise Interrupted


def _close_hdf5_files() -> None:
    """Close every HDF5 file still open (a snapshot a fault left open), before anything else goes."""
    h5py = sys.modules.get("h5py")
    if h5py is None:
        return
    with contextlib.suppress(Exception):
        for fid in h5py.h5f.get_obj_ids(types=h5py.h5f.OBJ_FILE):
            for _ in range(8):  # an id held more than once closes once per holder
                if not fid.valid:
                    break
                with contextlib.suppress(Exception):
                    fid.close()


def _wait_for_warp() -> None:
    """Let queued device work finish (only if Warp was started: never start it here)."""
    ctx = sys.modules.get("warp._src.context")
    if ctx is not None and getattr(ctx, "runtime", None) is not None:
        with contextlib.suppress(Exception):
            sys.modules["warp"].synchronize()


def finish(code: int) -> None:
    """End the process with ``code``: HDF5 files closed, then Warp's work waited for, streams flushed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C now would only interrupt the tidying up
    _close_hdf5_files()
    _wait_for_warp()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)
