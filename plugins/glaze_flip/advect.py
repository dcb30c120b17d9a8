"""Advection of the liquid particles through the grid velocity, with collisions and outflow.

Each liquid particle moves through the (frozen) grid velocity of the substep with an
explicit Runge–Kutta scheme (``rk2``: midpoint; ``rk3``: Ralston's third order), in
``n`` inner steps fixed at assembly from a stated velocity bound: every sampled velocity
and the particle velocity are clamped to ``max_speed`` on the device, so an inner step
moves a particle at most ``cfl`` cells, with n = ⌈max_speed·dt/(cfl·h)⌉. No host
read-back is needed; if n exceeds ``max_substeps`` the stage refuses at assembly and
names the ``simulation.substeps`` that would do.

After every inner step:

- a particle beyond a closed domain wall is put back inside (10⁻³·h from the wall) and
  its velocity component into the wall is zeroed; beyond an open wall it is removed
  (``ParticleCompactor``: the store is compacted on the device and ``particles_removed``
  counts it);
- a particle inside a SOLID cell (a cell holding ICE or SOLID particles, see P2G) is
  pushed through the nearest face of that cell into a non-solid neighbour (10⁻³·h past
  the face), its velocity component into the solid zeroed; with no such neighbour it
  returns to where the inner step started. A particle that ends in a solid anyway
  (only possible when a solid appeared around it this substep) is counted in
  ``diagnostics()["stuck_in_solid"]``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.particles import REMOVED_COUNT, REMOVED_MASS, ParticleCompactor
from glaze_core.phases import is_liquid

from .common import axis_step, kind_at, sample_velocity, wall_open
from .fields import FACE_FIELDS, FACE_MASS_FIELDS, SOLID_CELL


class AdvectParams(StageParams):
    scheme: Literal["rk2", "rk3"] = Field("rk2", description="Runge–Kutta scheme of the particle paths")
    max_speed: float = Field(20.0, gt=0.0, le=1.0e3,
                             description="velocity bound: particle and sampled grid speeds are clamped to it [m/s]")
    cfl: float = Field(1.0, gt=0.0, le=5.0, description="most cells a particle crosses per inner step [1]")
    max_substeps: int = Field(64, ge=1, le=10_000, description="most inner steps per substep before refusing [1]")


@wp.func
def clamp_speed(v: wp.vec3, vmax: float) -> wp.vec3:
    s = wp.length(v)
    if s > vmax:
        return v * (vmax / s)
    return v


@wp.kernel
def advect_particles(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                     count: wp.array(dtype=wp.int32), u: wp.array3d(dtype=wp.float32),
                     vv: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
                     mu: wp.array3d(dtype=wp.float32), mv: wp.array3d(dtype=wp.float32),
                     mw: wp.array3d(dtype=wp.float32), kind: wp.array3d(dtype=wp.int32),
                     open_walls: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float, dt: float, inner: int,
                     vmax: float, rk3: int, keep: wp.array(dtype=wp.int32), stuck: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]):
        return
    ow = open_walls[0]
    h = 1.0 / inv_h
    eps = 1.0e-3 * h
    nx = kind.shape[0]
    ny = kind.shape[1]
    nz = kind.shape[2]
    hi = origin + wp.vec3(float(nx), float(ny), float(nz)) * h
    p = x[i]
    vel = clamp_speed(v[i], vmax)
    for _s in range(inner):
        k1 = clamp_speed(sample_velocity(p, vel, u, vv, w, mu, mv, mw, origin, inv_h), vmax)
        pn = p
        if rk3 != 0:
            k2 = clamp_speed(sample_velocity(p + 0.5 * dt * k1, k1, u, vv, w, mu, mv, mw, origin, inv_h),
                             vmax)
            k3 = clamp_speed(sample_velocity(p + 0.75 * dt * k2, k2, u, vv, w, mu, mv, mw, origin, inv_h),
                             vmax)
            pn = p + dt * ((2.0 / 9.0) * k1 + (1.0 / 3.0) * k2 + (4.0 / 9.0) * k3)
        else:
            k2 = clamp_speed(sample_velocity(p + 0.5 * dt * k1, k1, u, vv, w, mu, mv, mw, origin, inv_h),
                             vmax)
            pn = p + dt * k2
        # domain walls
        leaves = False
        for axis in range(3):
            if pn[axis] < origin[axis]:
                if wall_open(ow, axis, 0):
                    leaves = True
                else:
                    pn[axis] = origin[axis] + eps
                    if vel[axis] < 0.0:
                        vel[axis] = 0.0
            elif pn[axis] > hi[axis]:
                if wall_open(ow, axis, 1):
                    leaves = True
                else:
                    pn[axis] = hi[axis] - eps
                    if vel[axis] > 0.0:
                        vel[axis] = 0.0
        if leaves:
            x[i] = pn
            v[i] = vel
            keep[i] = 0
            return
        # solid cells: push out through the nearest face into a non-solid neighbour
        qn = (pn - origin) * inv_h
        c = wp.vec3i(wp.clamp(int(wp.floor(qn[0])), 0, nx - 1), wp.clamp(int(wp.floor(qn[1])), 0, ny - 1),
                     wp.clamp(int(wp.floor(qn[2])), 0, nz - 1))
        if kind[c[0], c[1], c[2]] == SOLID_CELL:
            best_axis = int(-1)
            best_side = int(0)
            best_d = float(1.0e30)
            for axis in range(3):
                for side in range(2):
                    d = 2 * side - 1
                    n = c + axis_step(axis, d)
                    inside = n[0] >= 0 and n[0] < nx and n[1] >= 0 and n[1] < ny and n[2] >= 0 and n[2] < nz
                    if inside:
                        if kind_at(kind, ow, n[0], n[1], n[2]) != SOLID_CELL:
                            face = origin[axis] + float(c[axis] + side) * h
                            dist = wp.abs(pn[axis] - face)
                            if dist < best_d:
                                best_d = dist
                                best_axis = axis
                                best_side = side
            if best_axis >= 0:
                face = origin[best_axis] + float(c[best_axis] + best_side) * h
                dd = float(2 * best_side - 1)
                pn[best_axis] = face + dd * eps
                if vel[best_axis] * dd < 0.0:
                    vel[best_axis] = 0.0
            else:
                pn = p
        p = pn
    qe = (p - origin) * inv_h
    ce = wp.vec3i(wp.clamp(int(wp.floor(qe[0])), 0, nx - 1), wp.clamp(int(wp.floor(qe[1])), 0, ny - 1),
                  wp.clamp(int(wp.floor(qe[2])), 0, nz - 1))
    if kind[ce[0], ce[1], ce[2]] == SOLID_CELL:
        wp.atomic_add(stuck, 0, 1)
    x[i] = p
    v[i] = vel


class RungeKuttaAdvection(Stage):
    """RK2/RK3 particle advection with wall and solid-cell collisions, outflow removal, CFL inner steps."""

    slot = "advect"
    name = "rk"
    Params = AdvectParams
    reads = ("particle_x", "particle_v", "particle_phase", "cell_kind", "grid_open_walls", *FACE_FIELDS,
             *FACE_MASS_FIELDS)
    writes = ("particle_x", "particle_v", REMOVED_COUNT, REMOVED_MASS)

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        h = ctx.grid.cell_size
        self.inner = max(1, math.ceil(params.max_speed * ctx.dt / (params.cfl * h) - 1e-9))
        if self.inner > params.max_substeps:
            dt_ok = params.max_substeps * params.cfl * h / params.max_speed
            raise ValueError(
                f"max_speed = {params.max_speed:g} m/s over the substep dt = {ctx.dt:.4g} s crosses "
                f"{params.max_speed * ctx.dt / h:.4g} cells: {self.inner} inner steps at cfl = {params.cfl:g} exceed "
                f"max_substeps = {params.max_substeps}; use substeps of at most {dt_ok:.4g} s "
                f"(raise simulation.substeps), a larger max_substeps or a lower max_speed")

    def setup(self, state) -> None:
        self.origin = wp.vec3(*self.ctx.grid.origin)
        self.inv_h = 1.0 / self.ctx.grid.cell_size
        self.compactor = ParticleCompactor(state)
        self.stuck = wp.zeros(1, dtype=wp.int32, device=self.ctx.device)

    def step(self, state) -> None:
        self.stuck.zero_()
        wp.launch(advect_particles, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_count,
                          state.face_u, state.face_v, state.face_w, state.face_mass_u, state.face_mass_v,
                          state.face_mass_w, state.cell_kind, state.grid_open_walls, self.origin, self.inv_h,
                          self.ctx.dt / self.inner, self.inner, self.params.max_speed,
                          1 if self.params.scheme == "rk3" else 0, self.compactor.keep, self.stuck],
                  device=self.ctx.device)
        self.compactor.compact()

    def diagnostics(self, state) -> dict[str, float]:
        v = state.live_particles("particle_v")
        return {"inner_steps": self.inner, "particles_removed": int(state.particles_removed.numpy()[0]),
                "stuck_in_solid": int(self.stuck.numpy()[0]),
                "max_particle_speed_m_per_s": float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0}
