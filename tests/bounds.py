"""Schema walk for the bounds test: every number bounded with a unit, every list bounded, every length
[m] at least a nanometre."""

from __future__ import annotations

import re

from glaze_core.config import SceneConfig
from glaze_core.model import MIN_LENGTH
from glaze_core.plugins import BUILTIN_DISTRIBUTION

UNIT = re.compile(r"\[[^\]]+\]")
METRES = re.compile(r"\[m\]")


def _walk(schema: dict, defs: dict, path: str, out: list, desc: str | None = None) -> None:
    if "$ref" in schema:
        _walk(defs[schema["$ref"].split("/")[-1]], defs, path, out, schema.get("description", desc))
        return
    desc = schema.get("description", desc)
    for key in ("anyOf", "oneOf", "allOf"):
        for sub in schema.get(key, []):
            _walk(sub, defs, path, out, desc)
    low = schema.get("minimum", schema.get("exclusiveMinimum"))
    sized = schema.get("type") == "number" and desc and METRES.search(desc) and low is not None and low >= 0
    if sized and low < MIN_LENGTH:  # a size in metres (a coordinate may be negative) allowed below 1 nm
        out.append(f"{path}: a length [m] whose lower bound {low!r} is below {MIN_LENGTH:g} m "
                   "(use glaze_core.model.Length)")
    kind = schema.get("type")
    if kind == "object":
        for key, sub in schema.get("properties", {}).items():
            _walk(sub, defs, f"{path}.{key}", out)
    elif kind == "array":
        if "prefixItems" in schema:
            for i, sub in enumerate(schema["prefixItems"]):
                _walk(sub, defs, f"{path}[{i}]", out, desc)
        else:
            if "maxItems" not in schema:
                out.append(f"{path}: a list without a maximum length")
            if "items" in schema:
                _walk(schema["items"], defs, f"{path}[]", out, desc)
    elif kind in ("number", "integer"):
        if not ({"minimum", "exclusiveMinimum"} & set(schema) and {"maximum", "exclusiveMaximum"} & set(schema)):
            out.append(f"{path}: a {kind} without both bounds")
        if not desc or not UNIT.search(desc):
            out.append(f"{path}: no [unit] in its description {desc!r}")
    elif kind == "string" and not {"maxLength", "enum", "const", "pattern"} & set(schema):
        out.append(f"{path}: a string without a maximum length")


def unbounded(registry) -> list[str]:
    """Every unbounded number, list or string of the scene model and every built-in plugin's model
    (those of the ``glaze`` distribution)."""
    models = {"scene": SceneConfig}
    for info in registry.plugins.values():
        if info.distribution != BUILTIN_DISTRIBUTION:
            continue
        models.update({f"stage {k}": registry.stages[tuple(k.split("/"))].Params for k in info.stages})
        models.update({f"builder {n}": registry.builders[n].Params for n in info.builders})
        models.update({f"observer {n}": registry.observers[n].Params for n in info.observers})
    out = []
    for name, model in models.items():
        schema = model.model_json_schema()
        found: list = []
        _walk(schema, schema.get("$defs", {}), "", found)
        out.extend(f"{name}: {p}" for p in found)
    return out
