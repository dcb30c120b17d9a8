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
