"""Hook specifications of glaze (pluggy project name ``"glaze"``).

A plugin is a module (or object) with functions marked ``@glaze_core.hookimpl`` whose
names are among the specs below; it is found through the ``glaze`` entry-point group
(built-in plugins take the same path). The registry calls each hook through pluggy
(``pm.hook.<name>``), once per plugin when the plugin is registered (``glaze_commands``:
once, when the command line starts), never per step. A hook implementation may take
fewer arguments than its spec names (pluggy passes only those it asks for).

A tool package above the engine adds hook specs of its own through
:func:`glaze_addhooks` (``glaze_lab`` adds ``glaze_bench_cases`` and
``glaze_study_problems`` that way), as pytest plugins do with ``pytest_addhooks``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    import typer

    from .fields import FieldSpec
    from .observers import Observer
    from .scene import SceneBuilder
    from .stage import Stage

hookspec = pluggy.HookspecMarker("glaze")
hookimpl = pluggy.HookimplMarker("glaze")


@hookspec(historic=True)
def glaze_addhooks(pluginmanager: pluggy.PluginManager) -> None:
    """Add hook specifications of a tool package to the plugin manager.

    :param pluginmanager: the registry's :class:`pluggy.PluginManager`; call
        ``pluginmanager.add_hookspecs(module)`` with a module of ``@hookspec`` functions.

    Historic: a plugin registered after this one still sees it called, and hook
    implementations of the new specs registered earlier are validated when the specs arrive.
    """


@hookspec
def glaze_fields() -> Sequence[FieldSpec]:
    """Declare the fields this plugin's stages use and no other plugin does.

    :return: :class:`glaze_core.fields.FieldSpec` objects, each with its unit, location
        (hence shape) and dtype. A field name may be declared once; a field that two plugins
        share belongs to the core (``glaze_core.fields.CORE_FIELDS``).
    """


@hookspec
def glaze_stages() -> Sequence[type[Stage]]:
    """Provide stage implementations.

    :return: :class:`glaze_core.stage.Stage` subclasses, each with ``slot`` and ``name``.
        A config selects one by ``slot`` and ``impl`` (its ``name``); two plugins providing
        the same ``(slot, name)`` is an error naming both.
    """


@hookspec
def glaze_scene_builders() -> Sequence[type[SceneBuilder]]:
    """Provide scene builders.

    :return: :class:`glaze_core.scene.SceneBuilder` subclasses, each with a ``name``. A
        builder fills the initial state (particles, cell temperatures, held boundary cells)
        of a scene selected by ``scene.builder`` in a config, and publishes its
        :class:`glaze_core.facts.SceneFacts`.
    """


@hookspec
def glaze_observers() -> Sequence[type[Observer]]:
    """Provide observers.

    :return: :class:`glaze_core.observers.Observer` subclasses, each with a ``name``.
        Observers run between steps (writers, validators, loggers) and are selected in a
        config's ``[[observers]]`` by name.
    """


@hookspec
def glaze_scenes() -> Mapping[str, str | PathLike]:
    """Ship scene files.

    :return: ``name -> path`` of TOML scene files inside the plugin's package.
        ``glaze run NAME`` runs a shipped scene; ``glaze run`` with no argument runs ``default``.
    """


@hookspec
def glaze_commands(app: typer.Typer) -> None:
    """Add subcommands to the ``glaze`` command line.

    :param app: the core's :class:`typer.Typer`; call ``app.command()(fn)`` or
        ``app.add_typer(...)`` on it.

    Called once, when the command line starts, so that the core never imports a tool
    package (``glaze_lab`` adds ``bench`` and ``study`` this way). Pattern: datasette's
    ``register_commands(cli)``.
    """
