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

from .common import from_scene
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


@wp.kernel
def move_ballistic(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                   count: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                   origin: wp.vec3, upper: wp.vec3, inv_h: float, h: float, dt: float, g: wp.vec3, wind: wp.vec3,
                   tau: float, contact: float, friction: float, mu: float, planar: int, max_moves: int,
                   stop: int, keep: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]):
        return
    vi = v[i]
    v_mean = fall_velocity(vi, g, wind, tau, dt, 1)  # dv/dt = g + (U - v)/tau, exact
    v_end = fall_velocity(vi, g, wind, tau, dt, 0)
    xi = x[i]
    travel = wp.length(v_mean) * dt
    n_moves = wp.clamp(int(wp.ceil(travel / wp.min(0.5 * h, h - contact))), 1, max_moves)
    step = v_mean * (dt / float(n_moves))
    vcur = v_end
    stopped = int(0)
    s = int(0)
    while s < n_moves and stopped == 0:
        s += 1
        target = xi + step
        hit_j = first_contact(xi, target, contact, i, x, phase, phase, 0, head, nxt, origin, inv_h)
        best = hit_j[0]
        best_j = int(hit_j[1])
        if best_j >= 0:
            hit = xi + best * step
            nrm = hit - x[best_j]
            ln = wp.length(nrm)
            if planar != 0:
                nrm = wp.vec3(nrm[0], nrm[1], 0.0)
                ln = wp.length(nrm)
            if ln > 1.0e-12:
                nrm = nrm / ln
            else:
                nrm = wp.vec3(0.0, 1.0, 0.0)
            z_hit = hit[2]
            hit = x[best_j] + nrm * contact * 1.0001
            if planar != 0:
                hit = wp.vec3(hit[0], hit[1], z_hit)
            # the rest of the micro-move and the velocity lose their normal part
            vn = wp.dot(vcur, nrm)
            if vn < 0.0:
                vt = vcur - vn * nrm
                lt = wp.length(vt)
                keep_t = 1.0 - friction
                if lt > 0.0 and -vn > 0.3:
                    keep_t = keep_t * wp.max(0.0, 1.0 - mu * (-vn) / lt)
                vcur = vt * keep_t
                sn0 = wp.dot(step, nrm)
                if sn0 < 0.0 and -vn > 0.3:
                    st = step - sn0 * nrm
                    ls = wp.length(st)
                    if ls > 0.0:
                        step = st * wp.max(0.0, 1.0 - mu * (-sn0) / ls)
            sn = wp.dot(step, nrm)
            if sn < 0.0:
                step = (step - sn * nrm) * (1.0 - friction)
            rest = step * (1.0 - best)
            if stop != 0:
                xi = hit
                stopped = 1
            else:
                xi = hit + rest * (1.0 - friction)
        else:
            xi = target
        if xi[0] < origin[0] or xi[1] < origin[1] or xi[2] < origin[2] or xi[0] >= upper[0] or \
                xi[1] >= upper[1] or xi[2] >= upper[2]:
            stopped = 1
    if planar != 0:
        vcur = wp.vec3(vcur[0], vcur[1], 0.0)
    x[i] = xi
    v[i] = vcur
    if xi[0] < origin[0] or xi[1] < origin[1] or xi[2] < origin[2] or xi[0] >= upper[0] or xi[1] >= upper[1] \
            or xi[2] >= upper[2]:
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
        self.origin = wp.vec3(*g.origin)
        self.upper = wp.vec3(*[g.origin[d] + g.extent[d] for d in range(3)])
        self.wind = wp.vec3(*from_scene(self.params.wind, ctx, "wind", "wind", (0.0, 0.0, 0.0)))

    def step(self, state) -> None:
        p, ctx = self.params, self.ctx
        wp.launch(move_ballistic, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_count,
                          self.bins.head, self.bins.next, self.origin, self.upper, 1.0 / ctx.grid.cell_size,
                          ctx.grid.cell_size, ctx.dt, wp.vec3(*p.gravity), self.wind, p.drag_time,
                          2.0 * ctx.particle_radius, p.friction, p.impact_friction,
                          int(ctx.grid.shape[2] == 1), p.max_micro_moves, int(p.on_contact == "stop"),
                          self.compactor.keep],
                  device=ctx.device)
        self.compactor.compact()
        self.bins.moved(self.key, state)  # the later stages of this substep and the next advect read them
