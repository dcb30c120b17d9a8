"""Hook specifications of glaze (pluggy project name ``"glaze"``).

A plugin is a module (or object) with functions marked ``@glaze_core.hookimpl`` whose
names are among the specs below; it is found through the ``glaze`` entry-point group
(built-in plugins take the same path). Every hook is called once, when the plugin
registry is built or a pipeline is assembled, never per step.
"""

from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("glaze")
hookimpl = pluggy.HookimplMarker("glaze")


@hookspec
def glaze_fields():
    """Return a list of :class:`glaze_core.fields.FieldSpec` this plugin's stages use.

    A field name may be declared by one plugin only.
    """


@hookspec
def glaze_stages():
    """Return a list of :class:`glaze_core.stage.Stage` subclasses this plugin provides.

    Each is selected in a config by ``slot`` and ``impl`` (its ``name``); two plugins
    providing the same ``(slot, name)`` is an error naming both.
    """


@hookspec
def glaze_scene_builders():
    """Return a list of :class:`glaze_core.scene.SceneBuilder` subclasses.

    A builder fills the initial state (particles, cell temperatures, held boundary
    cells) of a scene selected by ``scene.builder`` in a config.
    """


@hookspec
def glaze_observers():
    """Return a list of :class:`glaze_core.observers.Observer` subclasses.

    Observers run between steps (writers, validators, loggers) and are selected in a
    config's ``[[observers]]`` by name.
    """


@hookspec
def glaze_scenes():
    """Return a dict ``name -> path`` of scene files this plugin ships.

    ``glaze run NAME`` runs a shipped scene; ``glaze run`` with no argument runs ``default``.
    """


@hookspec
def glaze_commands(app):
    """Add subcommands to the ``glaze`` command line.

    ``app`` is the core's :class:`typer.Typer`; a plugin calls ``app.command()(fn)`` or
    ``app.add_typer(...)`` on it. Called once, when the command line starts, so that the
    core never imports a tool package (``glaze_lab`` adds ``bench`` and ``study`` this way).
    Pattern: datasette's ``register_commands(cli)``.
    """
