"""The committed JSON Schemas match the models (regenerate with `glaze schema`)."""

from __future__ import annotations

import json

from glaze_core import schema
from glaze_core.plugins import Registry

from .conftest import ROOT


def test_committed_schemas_are_current():
    reg = Registry()
    reg.load_entry_points(autoload=False)
    for name, text in schema.render(reg).items():
        committed = (ROOT / "schemas" / name).read_text()
        assert committed == text, f"schemas/{name} is stale: run `glaze schema`"


def test_scene_schema_documents_units():
    s = json.loads((ROOT / "schemas" / "scene.schema.json").read_text())
    dt = s["$defs"]["SimulationConfig"]["properties"]["dt"]
    assert "[s]" in dt["description"] and dt["exclusiveMinimum"] == 0.0
    assert s["additionalProperties"] is False
