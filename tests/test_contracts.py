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
