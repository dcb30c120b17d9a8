"""glaze plugin: backward-Euler cell conduction by fixed weighted-Jacobi sweeps.

Solves (I − dt·a·L) T' = T (L the 7-point Laplacian over cells, held cells keep their
value, domain walls insulated) with ``sweeps`` weighted-Jacobi iterations started from
T. Always stable (each sweep is a convex combination), cheap and capturable (a fixed
launch count), but only converged when dt·a/h² is small relative to ``sweeps``.
"""

from __future__ import annotations

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams, hookimpl


class JacobiParams(StageParams):
    sweeps: int = Field(20, ge=1, le=10_000, description="Jacobi sweeps per step [1]")
    weight: float = Field(0.8, gt=0.0, le=1.0, description="Jacobi relaxation weight ω [1]")
    diffusivity: float | None = Field(None, gt=0.0, le=1.0,
                                      description="thermal diffusivity a [m²/s]; default: the medium's")


@wp.kernel
def jacobi_sweep(T_old: wp.array3d(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8),
                 x: wp.array3d(dtype=wp.float32), s: float, w: float, x_out: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    if fixed[i, j, k] != wp.uint8(0):
        x_out[i, j, k] = T_old[i, j, k]
        return
    nx, ny, nz = x.shape[0], x.shape[1], x.shape[2]
    acc = float(0.0)
    n = float(0.0)
    if i > 0:
        acc += x[i - 1, j, k]
        n += 1.0
    if i < nx - 1:
        acc += x[i + 1, j, k]
        n += 1.0
    if j > 0:
        acc += x[i, j - 1, k]
        n += 1.0
    if j < ny - 1:
        acc += x[i, j + 1, k]
        n += 1.0
    if k > 0:
        acc += x[i, j, k - 1]
        n += 1.0
    if k < nz - 1:
        acc += x[i, j, k + 1]
        n += 1.0
    jac = (T_old[i, j, k] + s * acc) / (1.0 + s * n)
    x_out[i, j, k] = (1.0 - w) * x[i, j, k] + w * jac


class JacobiConduction(Stage):
    """Backward-Euler conduction by a fixed number of weighted-Jacobi sweeps (approximate, cheap)."""

    slot = "conduction"
    name = "jacobi"
    Params = JacobiParams
    reads = ("cell_T", "cell_T_fixed")
    writes = ("cell_T",)

    def setup(self, state) -> None:
        a = self.params.diffusivity or self.ctx.materials.medium.diffusivity
        self.s = self.ctx.dt * a / self.ctx.grid.cell_size**2
        shape, dev = self.ctx.grid.shape, self.ctx.device
        self.T_old = wp.zeros(shape, dtype=wp.float32, device=dev)
        self.buf = wp.zeros(shape, dtype=wp.float32, device=dev)

    def step(self, state) -> None:
        dev, shape = self.ctx.device, self.ctx.grid.shape
        wp.copy(self.T_old, state.cell_T)
        src, dst = state.cell_T, self.buf
        for _ in range(self.params.sweeps):
            wp.launch(jacobi_sweep, dim=shape, inputs=[self.T_old, state.cell_T_fixed, src, self.s,
                                                       self.params.weight, dst], device=dev)
            src, dst = dst, src
        if src is not state.cell_T:
            wp.copy(state.cell_T, src)


@hookimpl
def glaze_stages():
    return [JacobiConduction]
