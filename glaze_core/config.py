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
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from .errors import ConfigError, format_loc
from .materials import Materials
from .model import StrictModel

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Vec3 = tuple[float, float, float]


class SimulationConfig(StrictModel):
    """Time stepping and device."""

    device: str = Field("auto", pattern=r"^(auto|cpu|cuda(:\d+)?)$",
                        description="'auto' (CUDA when present, else CPU), 'cpu', 'cuda' or 'cuda:N'")
    dt: float = Field(gt=0.0, le=1.0e6, description="time step [s] (0 < dt ≤ 1e6)")
    substeps: int = Field(1, ge=1, le=100_000, description="substeps per step; the stages advance by dt/substeps")
    steps: int = Field(ge=0, le=100_000_000, description="number of steps to run")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="base seed of every random stream (deterministic runs)")
    cuda_graph: bool = Field(True, description="capture the substep as a CUDA graph on CUDA devices")
    timing: bool = Field(False, description="time every stage (device-synchronised; slows the run)")
    check_every: int = Field(10, ge=1, le=100_000_000,
                             description="check every float field for NaN/inf every N steps (one host sync)")


class GridConfig(StrictModel):
    """The Eulerian grid. A 2-D scene is one cell thick: shape [nx, ny, 1]."""

    shape: tuple[int, int, int] = Field(description="cells per axis [nx, ny, nz], each 1..2048")
    cell_size: float = Field(gt=0.0, le=100.0, description="cell edge length h [m]")
    origin: Vec3 = Field((0.0, 0.0, 0.0), description="lower corner of the domain [m]")

    @field_validator("shape")
    @classmethod
    def _shape_bounds(cls, v: tuple[int, int, int]) -> tuple[int, int, int]:
        if any(n < 1 or n > 2048 for n in v):
            raise ValueError(f"every axis must have 1..2048 cells, got {list(v)}")
        if v[0] * v[1] * v[2] > 2**31 - 1:
            raise ValueError("more than 2^31-1 cells")
        return v

    @field_validator("origin")
    @classmethod
    def _origin_bounds(cls, v: Vec3) -> Vec3:
        if any(abs(x) > 1.0e4 for x in v):
            raise ValueError("origin components must lie within ±1e4 m")
        return v


class ParticlesConfig(StrictModel):
    """The particle store."""

    capacity: int = Field(0, ge=0, le=500_000_000,
                          description="particle slots allocated once; emission beyond it stops with an error")
    radius: float = Field(1.0e-3, gt=0.0, le=1.0, description="particle radius r_d [m]")


class PluginRef(StrictModel):
    """A scene builder or observer selected by name, with its parameters."""

    name: str = Field(min_length=1, description="registered name")
    params: dict[str, Any] = Field(default_factory=dict, description="validated by the plugin's own model")


class SceneRef(StrictModel):
    """The scene builder that fills the initial state."""

    builder: str = Field(min_length=1, description="registered scene-builder name")
    params: dict[str, Any] = Field(default_factory=dict, description="validated by the builder's own model")


class StageEntry(StrictModel):
    """One stage of the pipeline, in execution order."""

    slot: str = Field(min_length=1, description="what the stage does: exchange, conduction, p2g, ...")
    impl: str = Field(min_length=1, description="registered implementation name within the slot")
    params: dict[str, Any] = Field(default_factory=dict, description="validated by the stage's own model")


class OutputConfig(StrictModel):
    """HDF5 snapshots."""

    path: str = Field(min_length=1, description="output index file (.h5); a relative path is relative to the working directory")
    every: int = Field(1, ge=1, le=100_000_000, description="write a snapshot every N steps (and the initial state)")
    fields: list[str] = Field(default_factory=list, description="fields to store; empty = every allocated field")
    format: Literal["hdf5"] = "hdf5"


class CheckpointConfig(StrictModel):
    """Checkpoints: the whole state, every N steps, for ``glaze run --resume`` (glaze_core.checkpoint)."""

    every: int = Field(ge=1, le=100_000_000, description="write a checkpoint every N steps (and after the last)")
    keep: int = Field(2, ge=1, le=10_000, description="keep the newest K checkpoints, delete older ones")
    path: str = Field("", description="folder of the checkpoint files; '' = the output index path + '.ckpt'")


class SceneConfig(StrictModel):
    """A whole scene: the document a config file holds."""

    title: str = Field("", description="free text")
    simulation: SimulationConfig
    grid: GridConfig
    particles: ParticlesConfig = ParticlesConfig()
    materials: Materials = Materials()
    scene: SceneRef
    pipeline: list[StageEntry] = Field(default_factory=list, description="stages in execution order")
    observers: list[PluginRef] = Field(default_factory=list, description="step observers")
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
    """(location, message) pairs of a pydantic error, locations prefixed (``pipeline[2].params``)."""
    return [(format_loc(prefix + tuple(e["loc"])), e["msg"]) for e in exc.errors()]


def parse_document(data: Any, source: str = "<python>") -> SceneConfig:
    """Validate a parsed document (dict) as a :class:`SceneConfig`."""
    if not isinstance(data, dict):
        raise ConfigError(source, [("<root>", "the document must be a table/object")])
    if (loc := _non_finite(data)) is not None:
        raise ConfigError(source, [(format_loc(loc), "NaN and infinity are not allowed")])
    try:
        return validate_strict(SceneConfig, data)
    except ValidationError as exc:
        raise ConfigError(source, pydantic_problems(exc)) from None


def read_document(path: str | Path) -> dict:
    """Parse a TOML (``.toml``) or JSON (``.json``) file into a dict; errors name the file."""
    p = Path(path)
    source = str(path)
    if not p.is_file():
        raise ConfigError(source, [("<file>", "no such file")])
    try:
        raw = p.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, [("<file>", f"cannot read: {exc}")]) from None
    try:
        if p.suffix.lower() == ".json":
            return json.loads(raw, parse_constant=lambda c: float(c))
        return tomllib.loads(raw)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, [("<toml>", f"invalid TOML: {exc}")]) from None
    except json.JSONDecodeError as exc:
        raise ConfigError(source, [("<json>", f"invalid JSON: {exc}")]) from None


def load_config(path: str | Path) -> SceneConfig:
    """Read and validate a scene file (the plugin-specific ``params`` are checked at assembly)."""
    return parse_document(read_document(path), str(path))
