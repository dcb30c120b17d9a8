"""Scene builder of the disc validation."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from glaze_core import SceneBuilder, StageParams
from glaze_core.model import Length
from glaze_core.phases import SOLID


class DiscParams(StageParams):
    radius: Length(100.0) = Field( description="disc radius R0 [m]")
    T_disc: float = Field(gt=0.0, le=2000.0, description="initial disc temperature T0 [K]")
    T_boundary: float = Field(gt=0.0, le=2000.0, description="temperature held outside the disc T_b [K]")
    particles: int = Field(0, ge=0, le=10_000_000,
                           description="particles sampled in the disc (0: grid-only method) [1]")


class DiscScene(SceneBuilder):
    """2-D disc in a square, held outside at T_boundary; optional particles carrying the disc's heat."""

    name = "disc"
    Params = DiscParams

    def __init__(self, params: DiscParams):
        super().__init__(params)
        self.provides = ("cell_T", "cell_T_fixed", "cell_phi") + (
            ("particle_x", "particle_T", "particle_phase") if params.particles else ())

    def particle_count(self, ctx) -> int:
        return self.params.particles

    def centre(self, grid) -> np.ndarray:
        return np.asarray(grid.origin) + 0.5 * np.asarray(grid.extent)

    def particle_positions(self, grid) -> np.ndarray:
        """Vogel (sunflower) spiral: deterministic, near-uniform samples of the disc [m], shape (n, 3)."""
        n = self.params.particles
        k = np.arange(n) + 0.5
        rad = self.params.radius * np.sqrt(k / n)
        ang = k * np.pi * (3.0 - np.sqrt(5.0))
        c = self.centre(grid)
        return np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang), np.full(n, c[2])], axis=1)

    def build(self, state, ctx) -> None:
        grid = ctx.grid
        xc = grid.cell_centres()
        c = self.centre(grid)
        r = np.hypot(xc[..., 0] - c[0], xc[..., 1] - c[1])
        inside = r < self.params.radius
        state.set_field("cell_T", np.where(inside, self.params.T_disc, self.params.T_boundary))
        state.set_field("cell_T_fixed", (~inside).astype(np.uint8))
        state.set_field("cell_phi", r - self.params.radius)
        n = self.params.particles
        if n:
            state.set_particles(particle_x=self.particle_positions(grid),
                                particle_T=np.full(n, self.params.T_disc),
                                particle_phase=np.full(n, int(SOLID)))
