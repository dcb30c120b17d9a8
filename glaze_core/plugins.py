"""The plugin registry: loads plugins through pluggy and indexes what they provide.

Loading order (as in pytest/tox/conda): every entry point of the ``glaze`` group, the
built-in ones of the ``glazesim`` distribution included, is imported and registered under
its entry-point name; then ``check_pending()`` rejects hook implementations that match
no spec (a misspelled ``glaze_stagse``). Set ``GLAZE_DISABLE_PLUGIN_AUTOLOAD=1`` to load
only the built-in plugins (those of the ``glazesim`` distribution); plugins can still be
registered explicitly with :meth:`Registry.register`.
"""

from __future__ import annotations

import os
import types
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from . import hookspecs
from .errors import PluginError
from .fields import CORE_FIELDS, FieldSpec
from .observers import Observer
from .scene import SceneBuilder
from .stage import Stage

AUTOLOAD_ENV = "GLAZE_DISABLE_PLUGIN_AUTOLOAD"


def _builtin_distribution() -> str:
    """The distribution that installed ``glaze_core`` (``glazesim`` on PyPI; ``glaze`` is another project there)."""
    names = metadata.packages_distributions().get("glaze_core", [])
    return names[0] if names else "glazesim"


BUILTIN_DISTRIBUTION = _builtin_distribution()
GROUP = "glaze"


@dataclass
class PluginInfo:
    """A registered plugin: its name, distribution and version, and what it provides."""

    name: str
    distribution: str
    version: str
    stages: list[str] = field(default_factory=list)
    builders: list[str] = field(default_factory=list)
    observers: list[str] = field(default_factory=list)
    fields: list[str] = field(default_factory=list)
    scenes: list[str] = field(default_factory=list)


class Registry:
    """Everything the loaded plugins provide, keyed by the names configs use."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager("glaze")
        self.pm.add_hookspecs(hookspecs)
        # historic: a plugin registered later still gets to add its hook specs (pytest_addhooks)
        self.pm.hook.glaze_addhooks.call_historic(kwargs={"pluginmanager": self.pm})
        self.plugins: dict[str, PluginInfo] = {}
        self.fields: dict[str, FieldSpec] = {f.name: f for f in CORE_FIELDS}
        self._field_owner: dict[str, str] = {f.name: "core" for f in CORE_FIELDS}
        self.stages: dict[tuple[str, str], type[Stage]] = {}
        self._stage_owner: dict[tuple[str, str], str] = {}
        self.builders: dict[str, type[SceneBuilder]] = {}
        self.observers: dict[str, type[Observer]] = {}
        self.scenes: dict[str, str] = {}
        self._owner: dict[tuple[str, str], str] = {}

    # -- loading -------------------------------------------------------------------------
    def load_entry_points(self, autoload: bool | None = None) -> None:
        """Import and register every ``glaze`` entry point (only built-ins when autoload is off)."""
        if autoload is None:
            autoload = os.environ.get(AUTOLOAD_ENV, "") in ("", "0")
        for ep in sorted(metadata.entry_points(group=GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "<unknown>"
            version = ep.dist.version if ep.dist is not None else "?"
            if not autoload and dist != BUILTIN_DISTRIBUTION:
                continue
            if ep.name in self.plugins:
                other = self.plugins[ep.name].distribution
                raise PluginError(ep.name, dist, f"a plugin of that name is already registered by {other}")
            try:
                obj = ep.load()
            except Exception as exc:  # the plugin's own import failed: name it and why
                raise PluginError(ep.name, f"{dist} {version}",
                                  f"failed to import {ep.value!r}: {type(exc).__name__}: {exc}") from exc
            self.register(obj, ep.name, dist, version)
        self.check()

    def register(self, obj: Any, name: str, distribution: str = "<python>", version: str = "") -> None:
        """Register one plugin object (a module or instance with ``@hookimpl`` functions)."""
        if name in self.plugins:
            raise PluginError(name, distribution,
                              f"a plugin of that name is already registered by {self.plugins[name].distribution}")
        where = f"{distribution} {version}".strip()
        try:
            hash(obj)
        except TypeError:
            raise PluginError(name, where, f"a plugin must be a module or an instance of a hashable class "
                                           f"(pluggy keys plugins by object), not {type(obj).__name__}") from None
        try:
            self.pm.register(obj, name=name)
        except pluggy.PluginValidationError as exc:
            raise PluginError(name, where, str(exc)) from exc
        info = PluginInfo(name, distribution, version)
        self.plugins[name] = info
        try:
            self._index(obj, info)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(name, where, f"a hook raised {type(exc).__name__}: {exc}") from exc

    def check(self) -> None:
        """Reject hook implementations that match no hook spec (misspelled names)."""
        try:
            self.pm.check_pending()
        except pluggy.PluginValidationError as exc:
            name = self.pm.get_name(exc.plugin) or repr(exc.plugin)
            info = self.plugins.get(name)
            raise PluginError(name, info.distribution if info else "?", str(exc)) from exc

    # -- indexing ------------------------------------------------------------------------
    def _hook_of(self, obj: Any, hook: str, **kwargs: Any) -> list:
        """Results of hook ``hook`` of plugin ``obj`` alone, called through pluggy.

        ``pm.subset_hook_caller`` gives the hook's caller without every other plugin, so the
        call takes pluggy's path (hookwrappers, ordering, argument checks) while each result
        stays attributed to the plugin that returned it (for duplicate and type errors).
        """
        caller = getattr(self.pm.hook, hook)
        if not any(impl.plugin is obj for impl in caller.get_hookimpls()):
            return []
        others = [p for p in self.pm.get_plugins() if p is not obj]
        return self.pm.subset_hook_caller(hook, remove_plugins=others)(**kwargs)

    def call_each(self, hook: str, **kwargs: Any) -> list[tuple[str, Any]]:
        """``(plugin name, result)`` of every plugin implementing ``hook``, in registration order.

        For hooks that tools call later (``glaze_lab``'s ``glaze_bench_cases``...): a plugin
        whose implementation raises is named in the :class:`PluginError`.
        """
        out = []
        for impl in reversed(getattr(self.pm.hook, hook).get_hookimpls()):
            name = impl.plugin_name
            info = self.plugins.get(name)
            try:
                results = self._hook_of(impl.plugin, hook, **kwargs)
            except Exception as exc:
                raise PluginError(name, f"{info.distribution} {info.version}".strip() if info else "?",
                                  f"hook {hook} raised {type(exc).__name__}: {exc}") from exc
            out.extend((name, r) for r in results)
        return out

    def _index(self, obj: Any, info: PluginInfo) -> None:
        where = f"{info.distribution} {info.version}".strip()
        for specs in self._hook_of(obj, "glaze_fields"):
            for spec in specs:
                if not isinstance(spec, FieldSpec):
                    raise PluginError(info.name, where, f"glaze_fields returned {spec!r}, not a FieldSpec")
                if spec.name in self.fields:
                    raise PluginError(info.name, where, f"field {spec.name!r} is already declared by "
                                                        f"{self._field_owner[spec.name]}")
                self.fields[spec.name] = spec
                self._field_owner[spec.name] = info.name
                info.fields.append(spec.name)
        for classes in self._hook_of(obj, "glaze_stages"):
            for cls in classes:
                if not (isinstance(cls, type) and issubclass(cls, Stage)) or not cls.slot or not cls.name:
                    raise PluginError(info.name, where, f"glaze_stages returned {cls!r}, not a Stage subclass "
                                                        "with slot and name")
                key = (cls.slot, cls.name)
                if key in self.stages:
                    raise PluginError(info.name, where, f"stage {cls.slot}/{cls.name} is already provided by "
                                                        f"plugin {self._stage_owner[key]!r}")
                self.stages[key] = cls
                self._stage_owner[key] = info.name
                info.stages.append(f"{cls.slot}/{cls.name}")
        for kind, hook, table, base in (("scene builder", "glaze_scene_builders", self.builders, SceneBuilder),
                                        ("observer", "glaze_observers", self.observers, Observer)):
            for classes in self._hook_of(obj, hook):
                for cls in classes:
                    if not (isinstance(cls, type) and issubclass(cls, base)) or not cls.name:
                        raise PluginError(info.name, where,
                                          f"{hook} returned {cls!r}, not a named {base.__name__}")
                    if cls.name in table:
                        raise PluginError(info.name, where, f"{kind} {cls.name!r} is already provided by "
                                                            f"plugin {self._owner[(kind, cls.name)]!r}")
                    table[cls.name] = cls
                    self._owner[(kind, cls.name)] = info.name
                    (info.builders if base is SceneBuilder else info.observers).append(cls.name)
        for scenes in self._hook_of(obj, "glaze_scenes"):
            for scene, path in scenes.items():
                if scene in self.scenes:
                    raise PluginError(info.name, where, f"scene {scene!r} is already shipped by plugin "
                                                        f"{self._owner[('scene', scene)]!r}")
                self.scenes[scene] = str(path)
                self._owner[("scene", scene)] = info.name
                info.scenes.append(scene)

    # -- lookups -------------------------------------------------------------------------
    def stage_owner(self, slot: str, name: str) -> str:
        """Name of the plugin providing stage ``slot/name``."""
        return self._stage_owner[(slot, name)]

    def builder_owner(self, name: str) -> str:
        """Name of the plugin providing scene builder ``name``."""
        return self._owner[("scene builder", name)]

    def field_owner(self, name: str) -> str:
        """Name of the plugin declaring field ``name`` (``"core"`` for the core's own)."""
        return self._field_owner[name]

    def slots(self) -> dict[str, list[str]]:
        """slot -> sorted implementation names."""
        out: dict[str, list[str]] = {}
        for slot, name in self.stages:
            out.setdefault(slot, []).append(name)
        return {k: sorted(v) for k, v in sorted(out.items())}


def plugin_module(name: str = "glaze_plugin", **hooks: Any) -> types.ModuleType:
    """A plugin made in code: a module holding the given ``@hookimpl`` functions (tests, notebooks)."""
    mod = types.ModuleType(name)
    mod.__dict__.update(hooks)
    return mod


_default: Registry | None = None


def default_registry() -> Registry:
    """The registry of installed plugins, loaded once per process."""
    global _default
    if _default is None:
        reg = Registry()
        reg.load_entry_points()
        _default = reg
    return _default


def reset_default_registry() -> None:
    """Forget the cached registry (tests; after installing a plugin at run time)."""
    global _default
    _default = None
