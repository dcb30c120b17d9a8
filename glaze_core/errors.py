"""Errors that glaze reports to a user.

Every error a user can cause (a bad config, an unknown stage, a plugin that fails)
is a :class:`GlazeError`; the CLI prints its message and exits with status 2.
Messages name the thing at fault: the file and field path, or the plugin and its
distribution.
"""

from __future__ import annotations

from collections.abc import Sequence


class GlazeError(Exception):
    """Base class of user-facing errors (the CLI exits with status 2)."""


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
        lines = [f"{source}: {loc}: {msg}" for loc, msg in self.problems]
        super().__init__("\n".join(lines))


class PluginError(GlazeError):
    """A plugin failed to load, registered something twice or implemented an unknown hook."""

    def __init__(self, plugin: str, distribution: str, message: str):
        self.plugin = plugin
        self.distribution = distribution
        super().__init__(f"plugin {plugin!r} (distribution {distribution}): {message}")


class SimulationError(GlazeError):
    """A run stopped because its state became invalid (NaN, a particle store overflow...)."""
