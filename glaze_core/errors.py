r"""Errors that glaze reports to a user.

Every error a user can cause (a bad config, an unknown stage, a plugin that fails)
is a :class:`GlazeError`; the CLI prints its message and exits with status 2. A run
that starts and then fails (a stage raises, a field turns NaN, a store overflows) is a
:class:`SimulationError`, exit status 3. Messages name the thing at fault: the file
and field path, the plugin and its distribution, or the stage.

Messages are data: every user-supplied string in them goes through :func:`visible`, so
control characters (an escape sequence, a newline in a key's name) are shown as
``\x1b``/``\n`` and never reach a terminal raw.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def visible(text: str) -> str:
    r"""``text`` with every control, format or separator character written as an escape
    (``\x1b``, ``\n``, ``\u202e``), so it prints as one line of inert text."""
    out = []
    for c in str(text):
        if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp", "Cs", "Co"):
            out.append(_ESCAPES.get(c) or (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"))
        else:
            out.append(c)
    return "".join(out)


class GlazeError(Exception):
    """Base class of user-facing errors (the CLI exits with ``exit_code``, 2)."""

    exit_code = 2


def format_loc(loc: Sequence[str | int]) -> str:
    """Render a pydantic location tuple as ``pipeline[2].params.kappa``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


class ConfigError(GlazeError):
    """A scene config is malformed or inconsistent.

    ``problems`` is a list of ``(location, message)``; ``source`` names the file
    (or ``<python>`` for a config built in code).
    """

    def __init__(self, source: str, problems: Sequence[tuple[str, str]]):
        self.source = source
        self.problems = list(problems)
        lines = [f"{visible(source)}: {visible(loc)}: {visible(msg)}" for loc, msg in self.problems]
        super().__init__("\n".join(lines))


class UnsafeWrite(GlazeError):
    """A write glaze refuses (it would replace or delete a file glaze did not write, or the input of the
    command) or that failed (a full disk); names the path (``glaze_core.safe_files``); exit 2."""


class PluginError(GlazeError):
    """A plugin failed to load, registered something twice or implemented an unknown hook."""

    def __init__(self, plugin: str, distribution: str, message: str):
        self.plugin = plugin
        self.distribution = distribution
        super().__init__(f"plugin {plugin!r} (distribution {distribution}): {message}")


class SimulationError(GlazeError):
    """A run stopped because its state became invalid (NaN, a particle store overflow...);
    the CLI exits with status 3, and the snapshots written so far are kept."""

    exit_code = 3


class StageFault(SimulationError):
    """A stage (``slot/impl``) or an observer raised during the run; names it and what it raised."""

    def __init__(self, what: str, exc: BaseException):
        self.what = what
        self.cause = exc
        super().__init__(f"{what} raised {type(exc).__name__}: {exc}")


@contextmanager
def named_fault(what: str) -> Iterator[None]:
    """Re-raise anything but a GlazeError from the block as a :class:`StageFault` naming ``what``."""
    try:
        yield
    except GlazeError:
        raise
    except Exception as exc:
        raise StageFault(what, exc) from exc
