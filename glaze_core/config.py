"""Scene configuration files (TOML or JSON), validated by strict pydantic models.

Every physical number is in SI units (its field description says which) and bounded;
unknown keys, a string where a number belongs, NaN and infinity are rejected. Stage,
builder and observer ``params`` tables are validated by the selected plugin's own model
when the pipeline is assembled, with their full path in messages
(``pipeline[2].params.kappa``).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from .errors import ConfigError, format_loc
from .materials import Materials
from .model import Coordinate, StrictModel

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Cells = Annotated[int, Field(ge=1, le=2048)]
Name = Annotated[str, Field(min_length=1, max_length=128)]


class SimulationConfig(StrictModel):
    """Time stepping and device."""

    device: str = Field("auto", pattern=r"^(auto|cpu|cuda(:\d+)?)$",
                        description="'auto' (CUDA when present, else CPU), 'cpu', 'cuda' or 'cuda:N'")
    dt: float = Field(gt=0.0, le=1.0e6, description="time step [s] (0 < dt ≤ 1e6)")
    substeps: int = Field(1, ge=1, le=100_000, description="substeps per step; the stages advance by dt/substeps [1]")
    steps: int = Field(ge=0, le=100_000_000, description="number of steps to run [1]")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="base seed of every random stream (deterministic runs) [1]")
    cuda_graph: bool = Field(True, description="capture the substep as a CUDA graph on CUDA devices")
    timing: bool = Field(False, description="time every stage (device-synchronised; slows the run)")
    check_every: int = Field(10, ge=1, le=100_000_000,
                             description="check every float field for NaN/inf every N steps (one host sync) [1]")
    poison_scratch: bool = Field(False, description="debugging: fill each stage's borrowed scratch with NaN right "
                                                    "after its step, so a stage reading scratch it did not write in "
                                                    "the same step shows up as NaN (glaze_core.scratch; slows the run)")


class GridConfig(StrictModel):
    """The Eulerian grid. A 2-D scene is one cell thick: shape [nx, ny, 1]."""

    shape: tuple[Cells, Cells, Cells] = Field(description="cells per axis [nx, ny, nz], each 1..2048 [1]")
    cell_size: float = Field(ge=1.0e-6, le=100.0, description="cell edge length h [m] (1 µm .. 100 m)")
    origin: Vec3 = Field((0.0, 0.0, 0.0), description="lower corner of the domain [m], each within ±1e4 m")

    @field_validator("shape")
    @classmethod
    def _shape_bounds(cls, v: tuple[int, int, int]) -> tuple[int, int, int]:
        if any(n < 1 or n > 2048 for n in v):
            raise ValueError(f"every axis must have 1..2048 cells, got {list(v)}")
        if v[0] * v[1] * v[2] > 2**31 - 1:
            raise ValueError("more than 2^31-1 cells")
        return v


class ParticlesConfig(StrictModel):
    """The particle store."""

    capacity: int = Field(0, ge=0, le=500_000_000,
                          description="particle slots allocated once; emission beyond it stops with an error [1]")
    radius: float = Field(1.0e-3, ge=1.0e-7, le=1.0, description="particle radius r_d [m] (0.1 µm .. 1 m)")
    sort_every: int = Field(0, ge=0, le=100_000_000,
                            description="sort the particle store by cell on the device at the start of every N-th "
                                        "step (0: never): every particle field, ids included, is permuted alike, "
                                        "so the physics is the same up to the rounding of order-dependent sums; "
                                        "the particle kernels' memory accesses become local (glaze_core.particles."
                                        "ParticleSorter) [1]")


class PluginRef(StrictModel):
    """A scene builder or observer selected by name, with its parameters."""

    name: Name = Field(description="registered name")
    params: dict[str, Any] = Field(default_factory=dict, description="validated by the plugin's own model")


class SceneRef(StrictModel):
    """The scene builder that fills the initial state."""

    builder: Name = Field(description="registered scene-builder name")
    params: dict[str, Any] = Field(default_factory=dict, description="validated by the builder's own model")


class StageEntry(StrictModel):
    """One stage of the pipeline, in execution order."""

    slot: Name = Field(description="what the stage does: exchange, conduction, p2g, ...")
    impl: Name = Field(description="registered implementation name within the slot")
    params: dict[str, Any] = Field(default_factory=dict, description="validated by the stage's own model")


class OutputConfig(StrictModel):
    """HDF5 snapshots."""

    path: str = Field(min_length=1, max_length=4096,
                      description="output index file (.h5); '~' is expanded, a relative path is relative to the "
                                  "working directory; its folder is the run's folder, where observers' relative "
                                  "paths go too")
    every: int = Field(1, ge=1, le=100_000_000, description="write a snapshot every N steps (and the initial state) [1]")
    fields: list[Name] = Field(default_factory=list, max_length=256,
                               description="fields to store; empty = every allocated field")
    keep_last: int = Field(0, ge=0, le=100_000_000,
                           description="keep only the newest N snapshots, deleting older ones (0 = keep all) [1]")
    format: Literal["hdf5"] = "hdf5"


class CheckpointConfig(StrictModel):
    """Checkpoints: the whole state, every N steps, for ``glaze run --resume`` (glaze_core.checkpoint)."""

    every: int = Field(ge=1, le=100_000_000, description="write a checkpoint every N steps (and after the last) [1]")
    keep: int = Field(2, ge=1, le=10_000, description="keep the newest K checkpoints, delete older ones [1]")
    path: str = Field("", max_length=4096,
                      description="folder of the checkpoint files; '' = the output index path + '.ckpt'")


class SceneConfig(StrictModel):
    """A whole scene: the document a config file holds."""

    title: str = Field("", max_length=1000, description="free text")
    simulation: SimulationConfig
    grid: GridConfig
    particles: ParticlesConfig = ParticlesConfig()
    materials: Materials = Materials()
    scene: SceneRef
    pipeline: list[StageEntry] = Field(default_factory=list, max_length=256, description="stages in execution order")
    observers: list[PluginRef] = Field(default_factory=list, max_length=64, description="step observers")
    output: OutputConfig | None = None
    checkpoint: CheckpointConfig | None = None

    @model_validator(mode="after")
    def _checkpoint_folder(self):
        if self.checkpoint is not None and not self.checkpoint.path and self.output is None:
            raise ValueError("checkpoint.path: give a folder, or an [output] whose path the checkpoints sit beside")
        return self


def _non_finite(obj: Any, loc: tuple = ()) -> tuple | None:
    """Location of the first NaN/inf float anywhere in a parsed document (TOML accepts 'nan' and 'inf')."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return loc
    if isinstance(obj, dict):
        for k, v in obj.items():
            if (hit := _non_finite(v, loc + (k,))) is not None:
                return hit
    if isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            if (hit := _non_finite(v, loc + (i,))) is not None:
                return hit
    return None


def validate_strict(model, data: Any):
    """Validate plain data (as parsed from TOML/JSON) against a strict model.

    Validation runs in pydantic's JSON mode, where strictness still refuses a string for
    a number but accepts an array for a tuple, as a file can only hold arrays.
    """
    return model.model_validate_json(json.dumps(data, default=str))


def pydantic_problems(exc: ValidationError, prefix: tuple = ()) -> list[tuple[str, str]]:
    """(location, message) pairs of a pydantic error, locations prefixed (``pipeline[2].params``); a
    validator's own message is shown without pydantic's "Value error, " in front."""
    return [(format_loc(prefix + tuple(e["loc"])), e["msg"].removeprefix("Value error, ")) for e in exc.errors()]


def parse_document(data: Any, source: str = "<python>") -> SceneConfig:
    """Validate a parsed document (dict) as a :class:`SceneConfig`."""
    if not isinstance(data, dict):
        raise ConfigError(source, [("<root>", "the document must be a table/object")])
    if _tree_depth(data) > MAX_DEPTH:
        raise ConfigError(source, [("<root>", f"nested deeper than {MAX_DEPTH} levels")])
    if (loc := _non_finite(data)) is not None:
        raise ConfigError(source, [(format_loc(loc), "NaN and infinity are not allowed")])
    try:
        return validate_strict(SceneConfig, data)
    except ValidationError as exc:
        raise ConfigError(source, pydantic_problems(exc)) from None


MAX_DEPTH = 32  # tables/arrays; the deepest built-in structure (polylines in scene.params) is 6 deep
MAX_BYTES = 16 * 2**20


def _bracket_depth(text: str, toml: bool) -> int:
    """Deepest nesting of ``[``/``{`` outside strings and comments, scanned without recursion
    (stops counting past MAX_DEPTH): checked before a parser can recurse on it."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > MAX_DEPTH:
                return deepest
        elif c in "]}":
            depth = max(0, depth - 1)
        elif toml and c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif c == '"' or (toml and c == "'"):
            quote = c * 3 if toml and text.startswith(c * 3, i) else c
            i += len(quote)
            while i < n and not text.startswith(quote, i):
                i += 2 if c == '"' and text[i] == "\\" else 1
            i += len(quote) - 1
        i += 1
    return deepest


def _tree_depth(obj: Any) -> int:
    """Nesting depth of parsed data (dotted TOML keys nest without brackets), without recursion."""
    deepest, stack = 0, [(obj, 0)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, dict | list):
            deepest = max(deepest, d)
            if deepest > MAX_DEPTH:
                return deepest
            stack.extend((v, d + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    """JSON object hook: a key given twice is an error (TOML refuses it by itself)."""
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = v
    return out


def read_document(path: str | Path) -> dict:
    """Parse a TOML (``.toml``) or JSON (``.json``) file into a dict; errors name the file.

    Refused before parsing: a file over 16 MiB, nesting deeper than ``MAX_DEPTH``; after:
    a JSON key given twice, a top level that is not a table/object.
    """
    p = Path(path)
    source = str(path)
    if not p.is_file():
        raise ConfigError(source, [("<file>", "no such file")])
    try:
        if p.stat().st_size > MAX_BYTES:
            raise ConfigError(source, [("<file>", f"larger than {MAX_BYTES >> 20} MiB; not a scene file")])
        raw = p.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, [("<file>", f"cannot read: {exc}")]) from None
    is_json = p.suffix.lower() == ".json"
    kind = "<json>" if is_json else "<toml>"
    if _bracket_depth(raw, toml=not is_json) > MAX_DEPTH:
        raise ConfigError(source, [(kind, f"tables or arrays nested deeper than {MAX_DEPTH} levels")])
    try:
        data = (json.loads(raw, parse_constant=lambda c: float(c), object_pairs_hook=_unique_keys) if is_json
                else tomllib.loads(raw))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, [("<toml>", f"invalid TOML: {exc}")]) from None
    except (json.JSONDecodeError, ValueError) as exc:
        raise ConfigError(source, [("<json>", f"invalid JSON: {exc}")]) from None
    except RecursionError:
        raise ConfigError(source, [(kind, "nested too deeply")]) from None
    if not isinstance(data, dict):
        raise ConfigError(source, [("<root>", f"the document must be a table/object, not {type(data).__name__}")])
    if _tree_depth(data) > MAX_DEPTH:
        raise ConfigError(source, [(kind, f"keys nested deeper than {MAX_DEPTH} levels")])
    return data


def load_config(path: str | Path) -> SceneConfig:
    """Read and validate a scene file (the plugin-specific ``params`` are checked at assembly)."""
    return parse_document(read_document(path), str(path))
