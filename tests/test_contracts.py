"""Declared contracts between the core and its plugins, checked on the installed registry."""

from __future__ import annotations

from collections import defaultdict

from glaze_core.plugins import Registry


def builtin_registry() -> Registry:
    reg = Registry()
    reg.load_entry_points(autoload=False)
    return reg


def test_fields_shared_by_plugins_are_declared_by_the_core():
    """A field two built-in plugins use (or that one plugin uses but another declares) belongs to the core."""
    reg = builtin_registry()
    users: dict[str, set[str]] = defaultdict(set)
    for (slot, name), cls in reg.stages.items():
        for f in (*cls.reads, *cls.writes):
            users[f].add(reg.stage_owner(slot, name))
    for name, cls in reg.builders.items():
        for f in cls.provides:
            users[f].add(reg.builder_owner(name))
    for f, who in users.items():
        owner = reg.field_owner(f)
        assert owner == "core" or who == {owner}, f"field {f!r} declared by {owner!r} is used by {sorted(who)}"


def test_scene_facts_are_typed_and_validated():
    import pytest
    from pydantic import ValidationError

    from glaze_core import SceneFacts

    assert SceneFacts(rain_rate=1e-5).rain_rate == 1e-5 and SceneFacts().T_air is None
    for bad in ({"rain_rate": -1.0}, {"T_air": "cold"}, {"rain_mm_per_h": 25.0}):
        with pytest.raises(ValidationError):
            SceneFacts(**bad)


def test_weather_scene_publishes_its_facts_to_the_stages():
    from glaze_core import SceneBuilderAPI

    sim = (SceneBuilderAPI(dt=0.01, steps=1, grid=(4, 4, 4), cell_size=0.002, device="cpu")
           .particles(64, 1.0e-4).scene("rain_box", T_air=265.0, rain_rate=2.0e-6, wind=(1.0, 0.0, 0.0))
           .stage("emit", "marshall_palmer").build())
    facts = sim.plan.context.scene
    assert (facts.T_air, facts.T_rain, facts.rain_rate, facts.wind) == (265.0, 265.0, 2.0e-6, (1.0, 0.0, 0.0))
    assert sim.stages[0].rain_rate == 2.0e-6


def _imported_modules(package_dir):
    import ast

    for path in sorted(package_dir.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                yield path, [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                yield path, [node.module]


def test_core_imports_no_plugin_and_no_tool():
    """The engine knows no plugin: glaze_core imports only itself among glaze packages (AST scan, so an
    import inside a function counts too)."""
    from pathlib import Path

    import glaze_core

    bad = [(p.name, m) for p, mods in _imported_modules(Path(glaze_core.__file__).parent) for m in mods
           if m.split(".")[0].startswith("glaze_") and m.split(".")[0] != "glaze_core"]
    assert not bad, bad


def test_tools_reach_plugins_only_through_the_registry():
    """glaze_lab imports the core and itself, never a plugin package, and loads no file by path."""
    from pathlib import Path

    import glaze_lab

    root = Path(glaze_lab.__file__).parent
    bad = [(p.name, m) for p, mods in _imported_modules(root) for m in mods
           if m.split(".")[0].startswith("glaze_") and m.split(".")[0] not in ("glaze_core", "glaze_lab")]
    assert not bad, bad
    assert not [p.name for p in root.rglob("*.py") if "spec_from_file_location" in p.read_text()]
