"""The Eulerian grid shared by all stages."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grid:
    """A uniform grid of cubic cells.

    ``shape``: cells per axis ``(nx, ny, nz)``; a 2-D scene is one cell thick (``nz == 1``)
    so that every kernel is 3-D. ``cell_size``: edge length h [m]. ``origin``: the
    lower corner of cell (0, 0, 0) [m].
    """

    shape: tuple[int, int, int]
    cell_size: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def cell_count(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def extent(self) -> tuple[float, float, float]:
        """Domain edge lengths [m]."""
        return tuple(n * self.cell_size for n in self.shape)  # type: ignore[return-value]

    @property
    def cell_volume(self) -> float:
        """Volume of one cell [m³]."""
        return self.cell_size**3

    def cell_centres(self) -> np.ndarray:
        """Cell-centre coordinates [m], shape (nx, ny, nz, 3), float64 (host helper for scene builders)."""
        axes = [self.origin[d] + (np.arange(self.shape[d]) + 0.5) * self.cell_size for d in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
