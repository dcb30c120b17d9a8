"""Particle ↔ cell heat exchange by Fourier's law (paper eqs. 5–6).

Each particle i exchanges heat with the cell c it lies in at the conductance
g_i = k_i·A_i/r = 4π·k_i·r (A = 4πr² its surface, r its radius, k_i its phase's
conductivity), so ΔQ_i = −g_i·(T_c − T_i)·dt and ΔT_i = ΔQ_i/(m_i c_i) (eq. 6), and the
cell (heat capacity C_c = ρc_medium·h³) receives −ΔQ_i, so energy is conserved.

The coupled system of a cell and all its particles is solved by backward Euler in closed
form, which is unconditionally stable and monotone at any dt (the paper's explicit form
overshoots once dt·g/(m c) > 2; for water drops of 1 mm that is dt > 5 s):

    w_i  = g_i dt C_i / (C_i + g_i dt)
    T_c' = (C_c T_c + Σ w_i T_i) / (C_c + Σ w_i)         (held cells keep T_c)
    T_i' = (C_i T_i + g_i dt T_c') / (C_i + g_i dt)

Cell temperatures marked held (``cell_T_fixed``) act as a reservoir.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.phases import PHASE_COUNT

from glaze_core.gridfuncs import cell_of


class FourierParams(StageParams):
    conductance_scale: float = Field(1.0, gt=0.0, le=1.0e6,
                                     description="factor on every particle's conductance g = 4πkr [1]")


@wp.kernel
def gather_particle_heat(x: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
                         phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                         g_by_phase: wp.array(dtype=wp.float32), C_by_phase: wp.array(dtype=wp.float32),
                         dt: float, origin: wp.vec3, inv_h: float,
                         cell_w: wp.array3d(dtype=wp.float32), cell_wT: wp.array3d(dtype=wp.float32)):
    i = wp.tid()
    if i >= count[0]:
        return
    c = cell_of(x[i], origin, inv_h, cell_w.shape[0], cell_w.shape[1], cell_w.shape[2])
    g = g_by_phase[phase[i]]
    C = C_by_phase[phase[i]]
    w = g * dt * C / (C + g * dt)
    wp.atomic_add(cell_w, c[0], c[1], c[2], w)
    wp.atomic_add(cell_wT, c[0], c[1], c[2], w * T[i])


@wp.kernel
def update_cells(cell_T: wp.array3d(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8),
                 cell_w: wp.array3d(dtype=wp.float32), cell_wT: wp.array3d(dtype=wp.float32), C_cell: float):
    i, j, k = wp.tid()
    w = cell_w[i, j, k]
    if fixed[i, j, k] == wp.uint8(0) and w > 0.0:
        cell_T[i, j, k] = (C_cell * cell_T[i, j, k] + cell_wT[i, j, k]) / (C_cell + w)


@wp.kernel
def update_particles(x: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
                     phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     g_by_phase: wp.array(dtype=wp.float32), C_by_phase: wp.array(dtype=wp.float32),
                     dt: float, origin: wp.vec3, inv_h: float, cell_T: wp.array3d(dtype=wp.float32)):
    i = wp.tid()
    if i >= count[0]:
        return
    c = cell_of(x[i], origin, inv_h, cell_T.shape[0], cell_T.shape[1], cell_T.shape[2])
    g = g_by_phase[phase[i]]
    C = C_by_phase[phase[i]]
    T[i] = (C * T[i] + g * dt * cell_T[c[0], c[1], c[2]]) / (C + g * dt)


class FourierExchange(Stage):
    """Particle↔cell heat exchange by Fourier's law (eqs. 5–6), energy-conserving, stable at any dt."""

    slot = "exchange"
    name = "fourier"
    Params = FourierParams
    reads = ("particle_x", "particle_T", "particle_phase", "cell_T", "cell_T_fixed")
    writes = ("particle_T", "cell_T")

    def setup(self, state) -> None:
        ctx = self.ctx
        r = ctx.particle_radius
        mats = ctx.materials.by_phase()
        assert len(mats) == PHASE_COUNT
        g = [self.params.conductance_scale * 4.0 * math.pi * m.conductivity * r for m in mats]  # W/K
        C = [m.volumetric_heat_capacity * 4.0 / 3.0 * math.pi * r**3 for m in mats]  # J/K
        self.g = wp.array(np.asarray(g, np.float32), dtype=wp.float32, device=ctx.device)
        self.C = wp.array(np.asarray(C, np.float32), dtype=wp.float32, device=ctx.device)
        self.C_cell = ctx.materials.medium.volumetric_heat_capacity * ctx.grid.cell_volume
        self.cell_w = wp.zeros(ctx.grid.shape, dtype=wp.float32, device=ctx.device)
        self.cell_wT = wp.zeros(ctx.grid.shape, dtype=wp.float32, device=ctx.device)
        self.origin = wp.vec3(*ctx.grid.origin)
        self.inv_h = 1.0 / ctx.grid.cell_size

    def step(self, state) -> None:
        dev, dt = self.ctx.device, self.ctx.dt
        self.cell_w.zero_()
        self.cell_wT.zero_()
        particles = [state.particle_x, state.particle_T, state.particle_phase, state.particle_count, self.g, self.C,
                     dt, self.origin, self.inv_h]
        wp.launch(gather_particle_heat, dim=state.capacity, inputs=[*particles, self.cell_w, self.cell_wT],
                  device=dev)
        wp.launch(update_cells, dim=self.ctx.grid.shape,
                  inputs=[state.cell_T, state.cell_T_fixed, self.cell_w, self.cell_wT, self.C_cell], device=dev)
        wp.launch(update_particles, dim=state.capacity, inputs=[*particles, state.cell_T], device=dev)
