"""Particle ↔ cell heat exchange by Fourier's law (paper eqs. 5–6).

Each particle i exchanges heat with the cell c it lies in at the conductance
g_i = k_i·A_i/r = 4π·k_i·r (A = 4πr² its surface, r its radius, k_i its phase's
conductivity), so ΔQ_i = −g_i·(T_c − T_i)·dt and ΔT_i = ΔQ_i/(m_i c_i) (eq. 6), and the
cell (heat capacity C_c = ρc_medium·h³) receives −ΔQ_i, so energy is conserved. The
particle's heat capacity is C_i = m_i·c_i with its own mass (``particle_mass``, when a
plugin declares it: a rain particle carries its share of a drop, not ρ·4/3·π·r³), else
ρ_i c_i·4/3·π·r³.

The coupled system of a cell and all its particles is solved by backward Euler in closed
form, which is unconditionally stable and monotone at any dt (the paper's explicit form
overshoots once dt·g/(m c) > 2; for water drops of 1 mm that is dt > 5 s):

    w_i  = g_i dt C_i / (C_i + g_i dt)
    T_c' = (C_c T_c + Σ w_i T_i) / (C_c + Σ w_i)         (held cells keep T_c)
    T_i' = (C_i T_i + g_i dt T_c') / (C_i + g_i dt)

Cell temperatures marked held (``cell_T_fixed``) act as a reservoir; the heat the
particles draw from held cells is tallied (``reservoir_heat_J`` in the diagnostics, the
energy ledger's exchange term).

Under a storm time-lapse k (the scene's ``time_lapse`` fact) every conductance is k·g: the
exchange runs k times faster with the rain and the surface heat fluxes (docs/ice.md).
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


@wp.func
def heat_capacity(i: int, ph: int, C_by_phase: wp.array(dtype=wp.float32), c_by_phase: wp.array(dtype=wp.float32),
                  mass: wp.array(dtype=wp.float32), use_mass: int) -> float:
    """C_i [J/K]: m_i·c of the particle's phase, or the sphere's ρc·4/3·π·r³ without a mass field."""
    if use_mass != 0:
        return mass[i] * c_by_phase[ph]
    return C_by_phase[ph]


@wp.kernel
def gather_particle_heat(x: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
                         phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                         g_by_phase: wp.array(dtype=wp.float32), C_by_phase: wp.array(dtype=wp.float32),
                         c_by_phase: wp.array(dtype=wp.float32), mass: wp.array(dtype=wp.float32), use_mass: int,
                         dt: float, origin: wp.vec3, inv_h: float,
                         cell_w: wp.array3d(dtype=wp.float32), cell_wT: wp.array3d(dtype=wp.float32)):
    i = wp.tid()
    if i >= count[0]:
        return
    c = cell_of(x[i], origin, inv_h, cell_w.shape[0], cell_w.shape[1], cell_w.shape[2])
    g = g_by_phase[phase[i]]
    C = heat_capacity(i, phase[i], C_by_phase, c_by_phase, mass, use_mass)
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
                     c_by_phase: wp.array(dtype=wp.float32), mass: wp.array(dtype=wp.float32), use_mass: int,
                     dt: float, origin: wp.vec3, inv_h: float, cell_T: wp.array3d(dtype=wp.float32),
                     fixed: wp.array3d(dtype=wp.uint8), reservoir: wp.array(dtype=wp.float64)):
    i = wp.tid()
    if i >= count[0]:
        return
    c = cell_of(x[i], origin, inv_h, cell_T.shape[0], cell_T.shape[1], cell_T.shape[2])
    g = g_by_phase[phase[i]]
    C = heat_capacity(i, phase[i], C_by_phase, c_by_phase, mass, use_mass)
    T_old = T[i]
    T_new = (C * T_old + g * dt * cell_T[c[0], c[1], c[2]]) / (C + g * dt)
    T[i] = T_new
    if fixed[c[0], c[1], c[2]] != wp.uint8(0) and T_new != T_old:
        wp.atomic_add(reservoir, 0, wp.float64(C) * (wp.float64(T_new) - wp.float64(T_old)))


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
        self.time_lapse = ctx.scene.lapse
        k = self.params.conductance_scale * self.time_lapse
        g = [k * 4.0 * math.pi * m.conductivity * r for m in mats]  # W/K
        C = [m.volumetric_heat_capacity * 4.0 / 3.0 * math.pi * r**3 for m in mats]  # J/K
        self.g = wp.array(np.asarray(g, np.float32), dtype=wp.float32, device=ctx.device)
        self.C = wp.array(np.asarray(C, np.float32), dtype=wp.float32, device=ctx.device)
        self.c = wp.array(np.asarray([m.specific_heat for m in mats], np.float32), dtype=wp.float32,
                          device=ctx.device)
        self.use_mass = int(state.has("particle_mass"))
        self.mass = state.particle_mass if self.use_mass else wp.zeros(1, dtype=wp.float32, device=ctx.device)
        self.C_cell = ctx.materials.medium.volumetric_heat_capacity * ctx.grid.cell_volume
        self.cell_w = wp.zeros(ctx.grid.shape, dtype=wp.float32, device=ctx.device)
        self.cell_wT = wp.zeros(ctx.grid.shape, dtype=wp.float32, device=ctx.device)
        self.origin = wp.vec3(*ctx.grid.origin)
        self.inv_h = 1.0 / ctx.grid.cell_size
        self.reservoir = wp.zeros(1, dtype=wp.float64, device=ctx.device)  # heat drawn from held cells [J]

    def step(self, state) -> None:
        dev, dt = self.ctx.device, self.ctx.dt
        self.cell_w.zero_()
        self.cell_wT.zero_()
        particles = [state.particle_x, state.particle_T, state.particle_phase, state.particle_count, self.g, self.C,
                     self.c, self.mass, self.use_mass, dt, self.origin, self.inv_h]
        wp.launch(gather_particle_heat, dim=state.capacity, inputs=[*particles, self.cell_w, self.cell_wT],
                  device=dev)
        wp.launch(update_cells, dim=self.ctx.grid.shape,
                  inputs=[state.cell_T, state.cell_T_fixed, self.cell_w, self.cell_wT, self.C_cell], device=dev)
        wp.launch(update_particles, dim=state.capacity,
                  inputs=[*particles, state.cell_T, state.cell_T_fixed, self.reservoir], device=dev)

    def diagnostics(self, state) -> dict[str, float]:
        return {"reservoir_heat_J": float(self.reservoir.numpy()[0]), "time_lapse": self.time_lapse}
