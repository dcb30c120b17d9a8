"""Validation messages a user can act on: bounds with their unit, unknown keys with what is accepted.

Pydantic says ``Input should be greater than 150``; the field's description carries its SI unit in brackets
(``"air temperature [K]"``), so the bound is given with it (``150 K``), a temperature bound also in °C, and a
value that looks like degrees Celsius given for kelvin gets the kelvin it may have meant. A key a model does
not take lists the keys it does (and the closest one).
"""

from __future__ import annotations

import difflib
import re
from typing import Any

from pydantic import BaseModel

from .physics import T_MELT

BOUNDS = {"greater_than": "gt", "greater_than_equal": "ge", "less_than": "lt", "less_than_equal": "le"}
UNIT = re.compile(r"\[([^\]]+)\]")
CELSIUS_RANGE = (-90.0, 60.0)
"""Values read as a probable °C where kelvin was asked: air and water on Earth."""


def field_at(model: type | None, loc: tuple) -> Any:
    """The pydantic ``FieldInfo`` at ``loc`` inside ``model`` (nested models followed), or None."""
    info = None
    for part in loc:
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or not isinstance(part, str):
            return None
        info = model.model_fields.get(part)
        if info is None:
            return None
        model = info.annotation
    return info


def unit_of(info: Any) -> str | None:
    m = UNIT.search((getattr(info, "description", None) or "").strip())
    return m.group(1) if m else None


def _kelvin_hint(value: Any, bounds: dict) -> str:
    """``; 25 looks like °C: 25 °C is 298.15 K`` where that kelvin value would pass every bound."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return ""
    k = v + float(T_MELT)
    ok = all({"gt": k > b, "ge": k >= b, "lt": k < b, "le": k <= b}[op] for op, b in bounds.items())
    if CELSIUS_RANGE[0] <= v <= CELSIUS_RANGE[1] and ok:
        return f"; {v:g} looks like °C: {v:g} °C is {k:.2f} K"
    return ""


def explain(error: dict, model: type | None, who: str | None = None) -> str:
    """The message of one pydantic error of ``model``, with units on bounds and the accepted keys on an
    unknown one; ``who`` names what the model belongs to (``freeze/early (plugin 'mylaw')``). A validator's own
    message is shown without pydantic's "Value error, " in front."""
    msg, kind, loc = error["msg"].removeprefix("Value error, "), error["type"], tuple(error["loc"])
    if kind in BOUNDS:
        info = field_at(model, loc)
        unit = unit_of(info)
        if unit and unit != "1":
            bound = float(error["ctx"][BOUNDS[kind]])
            msg = f"{msg} {unit}"
            if unit == "K":
                bounds = {op: m for op in ("gt", "ge", "lt", "le")
                          for m in [next((getattr(x, op) for x in info.metadata if getattr(x, op, None) is not None),
                                         None)] if m is not None}
                msg += f" ({bound - float(T_MELT):g} °C), got {error['input']!r} K" + \
                    _kelvin_hint(error["input"], bounds)
    elif kind == "extra_forbidden" and isinstance(model, type) and issubclass(model, BaseModel):
        parent = model
        for part in loc[:-1]:
            info = field_at(parent, (part,))
            parent = info.annotation if info is not None else None
        if isinstance(parent, type) and issubclass(parent, BaseModel):
            keys = list(parent.model_fields)
            owner = f"{who} " if who and len(loc) == 1 else ""
            if keys:
                close = difflib.get_close_matches(str(loc[-1]), keys, n=1)
                msg += f": {owner}takes {', '.join(keys)}" + (f" (did you mean {close[0]!r}?)" if close else "")
            else:
                msg += f": {owner}takes no parameters (its Params is {parent.__module__}.{parent.__qualname__})"
    return msg
