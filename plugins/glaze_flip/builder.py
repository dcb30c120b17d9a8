"""Scene builder of the FLIP tests and examples: boxes of liquid, boxes of solid, single drops.

``flip_blocks`` fills axis-aligned boxes [m] with particles on a regular sub-lattice of
the grid (``particles_per_axis`` per cell and axis, so 8 per cell in 3-D and 4 in a
one-cell-thick 2-D scene at the default 2), optionally jittered; solid boxes get SOLID
particles at the same spacing (their cells become solid boundaries in P2G); ``drops``
adds single liquid particles. Liquid samples that fall inside a solid box are skipped.
Examples: a tank at rest (one box at the bottom), a dam break (one column against the
x− wall), a box full of liquid (the whole domain). In a 2-D scene (one cell thick) a box
counts when it overlaps the layer, whatever its z extent.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from glaze_core import ConfigError, SceneBuilder, SceneFacts, StageParams
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER
from glaze_core.physics import T_MELT

from glaze_core.model import Position, Velocity

Box = tuple[Position, Position]


def _check_boxes(v):
    for lo, hi in v:
        if any(b <= a for a, b in zip(lo, hi)):
            raise ValueError(f"box {list(lo)}..{list(hi)}: each upper corner must exceed the lower one")
        if any(abs(c) > 1.0e4 for c in (*lo, *hi)):
            raise ValueError("box corners must lie within ±1e4 m")
    return v


class BlocksParams(StageParams):
    liquid: list[Box] = Field(default_factory=list, max_length=1000, description="boxes [[x0,y0,z0],[x1,y1,z1]] filled with liquid [m]")
    solid: list[Box] = Field(default_factory=list, max_length=1000, description="boxes filled with fixed particles [m]")
    solid_phase: Literal["solid", "ice"] = Field("solid", description="phase of the fixed particles")
    drops: list[Position] = Field(default_factory=list, max_length=100_000, description="single liquid particles at these positions [m]")
    particles_per_axis: int = Field(2, ge=1, le=8, description="particles per cell along each axis [1]")
    jitter: float = Field(0.0, ge=0.0, lt=1.0, description="random displacement, fraction of the particle spacing [1]")
    velocity: Velocity = Field((0.0, 0.0, 0.0), description="initial liquid velocity [m/s]")
    liquid_phase: Literal["water", "supercooled"] = Field("water", description="phase of the liquid particles")
    temperature: float = Field(T_MELT, gt=0.0, le=2000.0, description="initial particle temperature [K]")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seed of the jitter [1]")
    particle_mass: float | None = Field(None, gt=0.0, le=1.0e3,
                                        description="when set, the scene provides the particle_mass field with this "
                                                    "mass for every particle [kg] (for p2g mass = 'field')")

    _liq = field_validator("liquid")(classmethod(lambda cls, v: _check_boxes(v)))
    _sol = field_validator("solid")(classmethod(lambda cls, v: _check_boxes(v)))


def lattice_in_boxes(grid, boxes, per_axis: int, what: str = "", limit: int = 2**31) -> np.ndarray:
    """Sub-lattice points [m] of the grid inside any of the boxes, shape (n, 3), float64.

    Only the index ranges the boxes cover are generated (a small block in a large grid
    costs what the block holds); points of overlapping boxes are counted once. A box that
    holds no point (it lies outside the domain) or more than ``limit`` points is refused,
    naming ``what[i]``."""
    if not boxes:
        return np.zeros((0, 3))
    counts = [grid.shape[d] * (per_axis if grid.shape[d] > 1 else 1) for d in range(3)]
    steps = [grid.cell_size * grid.shape[d] / counts[d] for d in range(3)]
    blocks = []
    for i, (lo, hi) in enumerate(boxes):
        ranges = []
        for d in range(3):
            if grid.shape[d] == 1:  # the one layer of a 2-D scene: any overlap with it counts
                top = grid.origin[d] + grid.cell_size
                ranges.append(np.arange(1 if lo[d] < top and hi[d] > grid.origin[d] else 0))
                continue
            # points origin + (m + ½)·step with lo ≤ point < hi
            m0 = max(0, int(np.ceil((lo[d] - grid.origin[d]) / steps[d] - 0.5)))
            m1 = min(counts[d], int(np.ceil((hi[d] - grid.origin[d]) / steps[d] - 0.5)))
            ranges.append(np.arange(m0, max(m0, m1)))
        n = int(np.prod([len(r) for r in ranges], dtype=np.float64))
        if n == 0 or n > limit:
            why = "lies outside the domain" if n == 0 else f"holds {n} particles, more than {limit}"
            raise ConfigError("<scene>", [(f"scene.params.{what}[{i}]", f"the box {list(lo)}..{list(hi)} {why}")])
        idx = np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, 3)
        blocks.append(idx)
    idx = np.concatenate(blocks)
    if len(boxes) > 1:
        idx = np.unique(idx, axis=0)
    return np.asarray(grid.origin) + (idx + 0.5) * np.asarray(steps)


class FlipBlocksScene(SceneBuilder):
    """Boxes of liquid and of solid particles, plus single drops (tank, dam break, full box, obstacles)."""

    name = "flip_blocks"
    Params = BlocksParams
    provides = ("particle_x", "particle_v", "particle_phase", "particle_T")

    @classmethod
    def refined_params(cls, params: dict, k: int) -> dict:
        """A given particle mass is K³ times smaller for particles K times smaller (``glaze_core.refine``)."""
        if params.get("particle_mass") is None:
            return params
        return {**params, "particle_mass": float(params["particle_mass"]) / k**3}

    def __init__(self, params):
        super().__init__(params)
        if params.particle_mass is not None:
            self.provides = (*type(self).provides, "particle_mass")

    def _points(self, grid, capacity: int = 2**29):
        p = self.params
        lo, hi = np.asarray(grid.origin), np.asarray(grid.origin) + np.asarray(grid.extent)
        for i, d in enumerate(p.drops):
            if np.any(np.asarray(d) < lo) or np.any(np.asarray(d) > hi):
                raise ConfigError("<scene>", [(f"scene.params.drops[{i}]", f"{list(d)} lies outside the domain "
                                                                           f"{lo.tolist()}..{hi.tolist()} [m]")])
        limit = max(4 * capacity, 50_000)
        solid = lattice_in_boxes(grid, p.solid, p.particles_per_axis, "solid", limit)
        liquid = lattice_in_boxes(grid, p.liquid, p.particles_per_axis, "liquid", limit)
        if len(liquid) and p.solid:
            in_solid = np.zeros(len(liquid), dtype=bool)
            axes = [d for d in range(3) if grid.shape[d] > 1]  # a 2-D scene's layer is not tested in z
            for lo, hi in p.solid:
                inside = (liquid >= np.asarray(lo)) & (liquid < np.asarray(hi))
                in_solid |= np.all(inside[:, axes], axis=1)
            liquid = liquid[~in_solid]
        if p.jitter > 0 and len(liquid):
            rng = np.random.default_rng(p.seed)
            spacing = grid.cell_size / p.particles_per_axis
            j = (rng.random(liquid.shape) - 0.5) * p.jitter * spacing
            for d in range(3):
                if grid.shape[d] == 1:
                    j[:, d] = 0.0
            liquid = liquid + j
        drops = np.asarray(p.drops, dtype=np.float64).reshape(-1, 3)
        return np.concatenate([liquid, drops]), solid

    def particle_count(self, ctx) -> int:
        liquid, solid = self._points(ctx.grid, ctx.capacity)
        return len(liquid) + len(solid)


    def facts(self) -> SceneFacts:
        return SceneFacts(particles_per_axis=self.params.particles_per_axis)

    def build(self, state, ctx) -> None:
        p = self.params
        liquid, solid = self._points(ctx.grid, ctx.capacity)
        x = np.concatenate([liquid, solid])
        n = len(x)
        v = np.zeros((n, 3))
        v[: len(liquid)] = p.velocity
        phase = np.full(n, int(WATER if p.liquid_phase == "water" else SUPERCOOLED), dtype=np.int32)
        phase[len(liquid):] = int(SOLID if p.solid_phase == "solid" else ICE)
        extra = {}
        if p.particle_mass is not None:
            extra["particle_mass"] = np.full(n, p.particle_mass, dtype=np.float32)
        state.set_particles(particle_x=x.astype(np.float32), particle_v=v.astype(np.float32),
                            particle_phase=phase, particle_T=np.full(n, p.temperature, dtype=np.float32),
                            particle_in_flight=np.zeros(n, dtype=np.int32), **extra)
