"""The units a person reads on a sweep's plots: °C, mm/h and g where the scene stores K, m/s and kg.

glaze keeps SI inside and in its tables (``results.csv``, ``results.parquet``); only the
plots convert. A parameter's SI unit comes from the description of the field it sets
(``scene.params.T_air`` -> the builder's ``T_air`` -> "[K]"); a metric's from the end of its
name or summary key (``ice_kg``, ``ledger.ice_kg`` -> kg).
"""

from __future__ import annotations

import re
import typing
from collections.abc import Callable

from pydantic import BaseModel

from glaze_core.config import SceneConfig
from glaze_core.physics import T_MELT

_UNIT = re.compile(r"\[([^\]]+)\]")
_SUFFIX = {"kg": "kg", "K": "K", "s": "s", "m": "m"}
MM_PER_H_PER_M_PER_S = 3.6e6  # 1 m/s = 1000 mm × 3600 s/h


def _unit_of(description: str | None) -> str | None:
    m = _UNIT.search(description or "")
    return m.group(1) if m else None


def _model_of(annotation) -> type[BaseModel] | None:
    """The pydantic model a field holds (also inside ``X | None``)."""
    for t in (annotation, *typing.get_args(annotation)):
        if isinstance(t, type) and issubclass(t, BaseModel):
            return t
    return None


def parameter_unit(doc: dict, parts: list, registry) -> str | None:
    """The SI unit of the setting at path ``parts`` (``glaze_lab.sweep.parse_path``) of scene ``doc``
    (None when no model describes it)."""
    try:
        if parts[:2] == ["scene", "params"] and len(parts) == 3:
            model = registry.builders[doc["scene"]["builder"]].Params
            return _unit_of(model.model_fields[parts[2]].description)
        if parts[0] in ("pipeline", "observers") and len(parts) == 4 and parts[2] == "params":
            entries, sel = doc[parts[0]], parts[1]
            entry = entries[sel] if isinstance(sel, int) else next(
                e for e in entries if sel[0] in (e.get("slot"), e.get("impl"), e.get("name")))
            cls = (registry.stages[(entry["slot"], entry["impl"])] if parts[0] == "pipeline"
                   else registry.observers[entry["name"]])
            return _unit_of(cls.Params.model_fields[parts[3]].description)
        model: type[BaseModel] | None = SceneConfig
        for i, part in enumerate(parts):
            field = model.model_fields[part]
            if i == len(parts) - 1:
                return _unit_of(field.description)
            model = _model_of(field.annotation)
    except (KeyError, IndexError, TypeError, AttributeError, StopIteration):
        return None
    return None


def metric_unit(name: str, spec) -> str | None:
    """The SI unit of a metric, from the end of its name, its summary key or its CSV column (``_kg``)."""
    for text in (name, spec if isinstance(spec, str) else spec.get("column", "")):
        tail = str(text).rsplit("_", 1)[-1] if "_" in str(text) else ""
        if tail in _SUFFIX:
            return _SUFFIX[tail]
    return None


def shown(unit: str | None, name: str) -> tuple[str, Callable[[float], float]]:
    """The unit to show for a quantity ``name`` stored in SI ``unit``, and the conversion to it."""
    if unit == "K":
        return "°C", lambda v: v - float(T_MELT)
    if unit == "kg":
        return "g", lambda v: v * 1e3
    if unit and unit.split()[0] == "m/s" and "rain" in name:  # "[m/s of water]"
        return "mm/h", lambda v: v * MM_PER_H_PER_M_PER_S
    return unit or "", lambda v: v
