"""``advect/ballistic``: a particle-only mover for rain and surface water without a fluid grid.

For validation (the Jones 1998 cylinder) and for light scenes without FLIP. Each liquid
particle moves with its own velocity, with optional gravity (−y) and a linear drag
toward the wind, dv/dt = g + (U − v)/τ, integrated exactly over the substep. The move is
split into micro-moves of at most min(h/2, h − 2·r_d); each is swept against the ICE and SOLID
particles of the 3×3×3 cells around the current one (wider than the paper's N_i of 7 cells,
so that a move near a cell corner cannot miss a solid particle in a diagonal cell): the particle
stops at the first contact (centre distance 2·r_d), keeps only its tangential velocity
(times 1 − ``friction``) and continues along the surface within the substep, so
nothing tunnels through a solid at any dt. Particles that leave the domain are removed
(``glaze_core.particles.ParticleCompactor``; their mass goes to
``particles_removed_mass``).
"""

from __future__ import annotations

from typing import Literal

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.particles import ParticleCompactor, remove_particle
from glaze_core.physics import G, is_liquid

from glaze_core.neighbours import fall_velocity, first_contact, shared_bins

from glaze_core.model import Acceleration, Velocity


class BallisticParams(StageParams):
    gravity: Acceleration = Field((0.0, -G, 0.0), description="gravitational acceleration [m/s²]")
    drag_time: float = Field(0.7, ge=0.0, le=1.0e4,
                             description="τ of the linear drag toward the wind [s] (0: no drag, no gravity "
                                         "limit); τ·|g| is the terminal fall speed")
    wind: Velocity | None = Field(None, description="air velocity U the drag pulls toward [m/s]; default: scene wind")
    friction: float = Field(0.0, ge=0.0, le=1.0, description="fraction of tangential velocity lost at a contact [1]")
    impact_friction: float = Field(1.0, ge=0.0, le=10.0,
                                   description="Coulomb coefficient μ of an impact: the tangential speed drops by "
                                               "μ·(normal speed lost), so a drop hitting a bumpy particle surface "
                                               "is not flung sideways; only for impacts faster than 0.3 m/s, "
                                               "resting contact slides freely [1]")
    on_contact: Literal["slide", "stop"] = Field("slide", description="at a contact: slide on along the surface "
                                                                      "for the rest of the substep, or stop there")
    max_micro_moves: int = Field(100_000, ge=1, le=10_000_000,
                                 description="micro-moves per substep at most [1] (a particle that leaves the "
                                             "domain stops moving, so the count is bounded by the domain size)")


@wp.struct
class BallisticConstants:
    """What ``move_ballistic`` needs of the stage, fixed at setup (SI units)."""

    origin: wp.vec3  # lower corner of the domain [m]
    upper: wp.vec3  # upper corner of the domain [m]
    inv_h: float  # 1 / cell size [1/m]
    h: float  # cell size [m]
    dt: float  # substep [s]
    g: wp.vec3  # gravitational acceleration [m/s²]
    wind: wp.vec3  # air velocity the drag pulls toward [m/s]
    tau: float  # drag time τ [s] (0: no drag)
    contact: float  # contact distance 2·r_d [m]
    friction: float  # fraction of tangential velocity lost at a contact [1]
    mu: float  # Coulomb coefficient of an impact [1]
    planar: int  # 1: a 2-D scene (one cell in z), motion in x-y only
    max_moves: int  # micro-moves per substep at most [1]
    stop: int  # 1: stop at a contact; 0: slide on along the surface


@wp.kernel
def move_ballistic(c: BallisticConstants, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                   phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                   head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), keep: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]):
        return
    vi = v[i]
    v_mean = fall_velocity(vi, c.g, c.wind, c.tau, c.dt, 1)  # dv/dt = g + (U - v)/tau, exact
    v_end = fall_velocity(vi, c.g, c.wind, c.tau, c.dt, 0)
    xi = x[i]
    travel = wp.length(v_mean) * c.dt
    n_moves = wp.clamp(int(wp.ceil(travel / wp.min(0.5 * c.h, c.h - c.contact))), 1, c.max_moves)
    step = v_mean * (c.dt / float(n_moves))
    vcur = v_end
    stopped = int(0)
    s = int(0)
    while s < n_moves and stopped == 0:
        s += 1
        target = xi + step
        hit_j = first_contact(xi, target, c.contact, i, x, phase, phase, 0, head, nxt, c.origin, c.inv_h)
        best = hit_j[0]
        best_j = int(hit_j[1])
        if best_j >= 0:
            hit = xi + best * step
            nrm = hit - x[best_j]
            ln = wp.length(nrm)
            if c.planar != 0:
                nrm = wp.vec3(nrm[0], nrm[1], 0.0)
                ln = wp.length(nrm)
            if ln > 1.0e-12:
                nrm = nrm / ln
            else:
                nrm = wp.vec3(0.0, 1.0, 0.0)
            z_hit = hit[2]
            hit = x[best_j] + nrm * c.contact * 1.0001
            if c.planar != 0:
                hit = wp.vec3(hit[0], hit[1], z_hit)
            # the rest of the micro-move and the velocity lose their normal part
            vn = wp.dot(vcur, nrm)
            if vn < 0.0:
                vt = vcur - vn * nrm
                lt = wp.length(vt)
                keep_t = 1.0 - c.friction
                if lt > 0.0 and -vn > 0.3:
                    keep_t = keep_t * wp.max(0.0, 1.0 - c.mu * (-vn) / lt)
                vcur = vt * keep_t
                sn0 = wp.dot(step, nrm)
                if sn0 < 0.0 and -vn > 0.3:
                    st = step - sn0 * nrm
                    ls = wp.length(st)
                    if ls > 0.0:
                        step = st * wp.max(0.0, 1.0 - c.mu * (-sn0) / ls)
            sn = wp.dot(step, nrm)
            if sn < 0.0:
                step = (step - sn * nrm) * (1.0 - c.friction)
            rest = step * (1.0 - best)
            if c.stop != 0:
                xi = hit
                stopped = 1
            else:
                xi = hit + rest * (1.0 - c.friction)
        else:
            xi = target
        if xi[0] < c.origin[0] or xi[1] < c.origin[1] or xi[2] < c.origin[2] or xi[0] >= c.upper[0] or \
                xi[1] >= c.upper[1] or xi[2] >= c.upper[2]:
            stopped = 1
    if c.planar != 0:
        vcur = wp.vec3(vcur[0], vcur[1], 0.0)
    x[i] = xi
    v[i] = vcur
    if xi[0] < c.origin[0] or xi[1] < c.origin[1] or xi[2] < c.origin[2] or xi[0] >= c.upper[0] or xi[1] >= c.upper[1] \
            or xi[2] >= c.upper[2]:
        remove_particle(keep, i)


class BallisticAdvect(Stage):
    """Particle-only rain/water mover: gravity, drag to the wind, swept contact with solids, removal at walls."""

    slot = "advect"
    name = "ballistic"
    Params = BallisticParams
    reads = ("particle_x", "particle_v", "particle_phase", "particle_mass")
    writes = ("particle_x", "particle_v", "particles_removed", "particles_removed_mass")

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        if ctx.grid.cell_size <= 2.0 * ctx.particle_radius:
            raise ValueError(f"grid.cell_size {ctx.grid.cell_size} m must exceed 2·particles.radius "
                             f"({2 * ctx.particle_radius} m) for the swept contact test")

    def setup(self, state) -> None:
        ctx = self.ctx
        g = ctx.grid
        self.bins = shared_bins(state)
        self.compactor = ParticleCompactor(state, holder=self)  # its move buffers: borrowed scratch
        self.bins.maintain(self.key, state)
        p = self.params
        c = self.constants = BallisticConstants()
        c.origin = wp.vec3(*g.origin)
        c.upper = wp.vec3(*[g.origin[d] + g.extent[d] for d in range(3)])
        c.inv_h, c.h, c.dt = 1.0 / g.cell_size, g.cell_size, ctx.dt
        c.g = wp.vec3(*p.gravity)
        c.wind = wp.vec3(*ctx.scene.resolve("wind", p.wind, param="wind", default=(0.0, 0.0, 0.0)))
        c.tau, c.contact = p.drag_time, 2.0 * ctx.particle_radius
        c.friction, c.mu = p.friction, p.impact_friction
        c.planar, c.max_moves, c.stop = int(g.shape[2] == 1), p.max_micro_moves, int(p.on_contact == "stop")

    def step(self, state) -> None:
        wp.launch(move_ballistic, dim=state.capacity,
                  inputs=[self.constants, state.particle_x, state.particle_v, state.particle_phase,
                          state.particle_count, self.bins.head, self.bins.next, self.compactor.keep],
                  device=self.ctx.device)
        self.compactor.compact()
        self.bins.moved(self.key, state)  # the later stages of this substep and the next advect read them
