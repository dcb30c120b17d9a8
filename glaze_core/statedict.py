"""What a stage or an observer holds across steps beyond the state's fields, for checkpoints.

A checkpoint (``glaze_core.checkpoint``) saves every allocated field itself; this module
finds and restores the rest:

- :func:`owned_arrays`: every Warp array a stage holds, directly or inside the helper
  objects, dicts, lists and tuples it keeps (a ``ParticleCompactor``, cell bins, a dict of
  solver vectors), keyed by its attribute path (``compactor.keep``, ``_work.delta``), less
  the arrays that *are* state fields (saved with the state). This is the default
  ``Stage.state_dict``: RNG counters, mass accounts, solver warm starts and flags all live
  in such arrays, because ``step()`` may only launch kernels. Arrays borrowed from the
  state's scratch pool (``glaze_core.scratch``) are left out: they hold nothing across steps.
- :func:`plain_attributes`: every attribute of an observer that is plain data (numbers,
  strings, ``None``, NumPy arrays, and lists/tuples/str-keyed dicts of them): the default
  ``Observer.state_dict``, which covers running sums and recorded rows.
- :func:`encode` / :func:`decode`: plain data <-> (JSON text, list of NumPy arrays), how a
  checkpoint file stores a state dict exactly (floats round-trip through ``repr``).
"""

from __future__ import annotations

import json
import types
from typing import Any

import numpy as np
import warp as wp
from pydantic import BaseModel

_LEAVES = (bool, int, float, str, type(None), np.generic)
_NO_DESCENT = (BaseModel, types.ModuleType, types.FunctionType, types.MethodType, type, wp.Device)


def _walk(obj: Any, path: str, skip: set[int], seen: set[tuple[str, int]], out: dict[str, wp.array]) -> None:
    if isinstance(obj, wp.array):
        if obj.ptr is not None and obj.ptr not in skip and ("ptr", obj.ptr) not in seen:
            seen.add(("ptr", obj.ptr))
            out[path] = obj
        return
    if isinstance(obj, _LEAVES + _NO_DESCENT) or ("obj", id(obj)) in seen:
        return
    seen.add(("obj", id(obj)))
    if isinstance(obj, dict):
        for i, (k, v) in enumerate(obj.items()):
            _walk(v, f"{path}.{k}" if isinstance(k, str) else f"{path}[{i}]", skip, seen, out)
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _walk(v, f"{path}[{i}]", skip, seen, out)
    elif hasattr(obj, "__dict__") and not type(obj).__module__.startswith(("warp", "numpy", "pathlib")):
        for k, v in vars(obj).items():
            _walk(v, f"{path}.{k}" if path else k, skip, seen, out)


def owned_arrays(holder: Any, state=None, exclude: tuple[str, ...] = ("params", "ctx")) -> dict[str, wp.array]:
    """Warp arrays reachable from ``holder``'s attributes, by attribute path, less the state's own arrays.

    An array shared by two paths is listed once (the first path). Objects of the ``State``
    class (a ``ParticleCompactor`` keeps one) are not entered: their arrays belong to the
    state.
    """
    skip: set[int] = set()
    seen: set[tuple[str, int]] = set()
    if state is not None:
        seen.add(("obj", id(state)))
        skip = {a.ptr for a in (*state.fields.values(), state.particle_count) if a.ptr is not None}
    out: dict[str, wp.array] = {}
    for k, v in vars(holder).items():
        if k in exclude:
            continue
        if state is not None and type(v) is type(state):
            continue
        _walk(v, k, skip, seen, out)
    pool = getattr(state, "scratch", None)
    if pool is not None:  # borrowed scratch carries nothing across steps (glaze_core.scratch): not saved
        out = {k: a for k, a in out.items() if not pool.holds(a)}
    return out


def arrays_to_host(arrays: dict[str, wp.array]) -> dict[str, np.ndarray]:
    """Host copies (between steps: one device read-back each)."""
    return {k: np.array(a.numpy(), copy=True) for k, a in arrays.items()}


def assign_arrays(arrays: dict[str, wp.array], data: dict[str, Any], owner: str) -> None:
    """Copy saved host arrays back into the same Warp arrays (in place: captured graphs stay valid)."""
    missing = sorted(set(arrays) - set(data))
    extra = sorted(set(data) - set(arrays))
    if missing or extra:
        raise ValueError(f"{owner}: the checkpoint holds arrays {extra or '-'} that this run lacks and lacks "
                         f"{missing or '-'}")
    for k, arr in arrays.items():
        host = np.asarray(data[k])
        want = arr.numpy().shape
        if host.shape != want:
            raise ValueError(f"{owner}: array {k!r} has shape {host.shape} in the checkpoint, {want} in this run")
        arr.assign(host.astype(arr.numpy().dtype, copy=False))


def is_plain(value: Any) -> bool:
    """Numbers, strings, None, NumPy arrays, and lists/tuples/str-keyed dicts of those."""
    if isinstance(value, _LEAVES) or (isinstance(value, np.ndarray) and value.dtype != object):
        return True
    if isinstance(value, list | tuple):
        return all(is_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and is_plain(v) for k, v in value.items())
    return False


def plain_attributes(obj: Any, exclude: tuple[str, ...] = ("params",)) -> dict[str, Any]:
    """The attributes of ``obj`` that are plain data (see :func:`is_plain`)."""
    return {k: v for k, v in vars(obj).items() if k not in exclude and is_plain(v)}


def encode(data: Any) -> tuple[str, list[np.ndarray]]:
    """Plain data -> (JSON text, arrays); arrays become ``{"__nd__": i}``, tuples ``{"__tuple__": [...]}``."""
    arrays: list[np.ndarray] = []

    def enc(v):
        if isinstance(v, np.ndarray):
            arrays.append(v)
            return {"__nd__": len(arrays) - 1}
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, tuple):
            return {"__tuple__": [enc(x) for x in v]}
        if isinstance(v, list):
            return [enc(x) for x in v]
        if isinstance(v, dict):
            return {k: enc(x) for k, x in v.items()}
        return v

    return json.dumps(enc(data), allow_nan=True), arrays


def decode(text: str, arrays: list[np.ndarray]) -> Any:
    """The inverse of :func:`encode`."""

    def dec(v):
        if isinstance(v, dict):
            if set(v) == {"__nd__"}:
                return arrays[v["__nd__"]]
            if set(v) == {"__tuple__"}:
                return tuple(dec(x) for x in v["__tuple__"])
            return {k: dec(x) for k, x in v.items()}
        if isinstance(v, list):
            return [dec(x) for x in v]
        return v

    return dec(json.loads(text))
