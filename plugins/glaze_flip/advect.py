"""Advection of the liquid particles: the film through the grid velocity, the rain in flight ballistically.

**Rain in flight is not fluid** (``rain = "ballistic"``, the default). A drop the emitter
puts into a free slot starts in flight (``particle_in_flight`` = 1, the field's fill, to which
the emitter resets new slots; scene builders place their liquid at 0): P2G and G2P skip it, so the grid holds the film, not the rain, and their cost
follows the film. In flight it obeys dv/dt = g + (U − v)/τ (gravity, linear drag toward the
scene's wind U, integrated exactly over the substep), and its path is swept in micro-moves
of at most min(h/2, h − 2·r_d) against the ICE and SOLID particles and the film's particles
(``glaze_core.neighbours.first_contact``), so it cannot tunnel at any dt. At the first
contact (centre distance 2·r_d) it stops there and joins the liquid (flag 0) with its mass
and momentum, except where the impact is against the solid: on the solid, its velocity into the
surface is lost (inelastic) and its tangential speed drops by ``impact_friction``·(normal speed
lost) (Coulomb), the surface's normal being that of the fixed particles within 2·(2r_d)
(Σ (1 − d/reach)·d̂, so a drop is not flung sideways by one particle's bump); on film attached to
the solid (within the adhesion band, ``cell_wetting_phi`` of ``adhesion/wetting``, or without it a
fixed particle in the 3×3×3 cells of the film particle hit), it takes the velocity of the film
particle it hit: a drop is larger than the film it lands on, so its momentum goes through the film
into the solid (as the impact's pressure does), instead of being handed to the film by the
pressure solve at cell scale, which splashed the film off (ejecting it at the drop's speed,
seen in the drainage test). From the next substep on it is on the grid.

**The film** (flag 0) moves through the (frozen) grid velocity of the substep with an
explicit Runge–Kutta scheme (``rk2``: midpoint; ``rk3``: Ralston's third order), in ``n``
inner steps fixed at assembly from a stated velocity bound: every sampled velocity and the
particle velocity are clamped to ``max_speed`` on the device, so an inner step moves a
particle at most ``cfl`` cells, with n = ⌈max_speed·dt/(cfl·h)⌉. No host read-back; if n
exceeds ``max_substeps`` the stage refuses at assembly and names the ``simulation.substeps``
that would do. After every inner step:

- beyond a closed domain wall a particle is put back inside (10⁻³·h from the wall) and its
  velocity into the wall zeroed; beyond an open wall it is removed (``ParticleCompactor``:
  the store is compacted on the device and ``particles_removed`` counts it);
- the solid: with the level set of P2G's ``solid = "levelset"`` (``cell_solid_phi``, sampled
  trilinearly), a particle whose centre is closer than r_d to the solid's surface is moved
  along ∇φ to φ = r_d and loses its velocity into the solid (sub-cell geometry: no staircase).
  ∇φ is continuous: the trilinear interpolation of the cell centres' central differences. The
  trilinear φ's own gradient jumps at every cell-centre plane, and a film that the grid velocity
  presses onto the solid every substep was ratcheted by it onto the cell centres (measured on the
  default branch without ``hold``: ice Rayleigh R 0.21 → 0.07; docs/results/2026-12-23-default-scene-two-pipelines/);
  with staircase solids (``solid = "cells"``) a particle inside a SOLID cell is pushed
  through the nearest face of that cell into a non-solid neighbour (10⁻³·h past the face).
  A particle that ends inside the solid anyway is counted in ``diagnostics()["stuck_in_solid"]``.

**G2P fused into the advection** (``gather = "flip"``, opt-in; the default ``"none"`` leaves it to a
``g2p`` stage). The film's FLIP/PIC blend (``g2p/flip``'s ``flip_velocity``, the same function)
is computed inside the advection kernel from the particle's position and velocity it reads
anyway, so a substep reads each film particle's x, v, phase and flag once instead of twice and
writes v once (G2P then advect: 44 + 56 B per particle; fused: 60 B) and saves a launch. A
drop landing on attached film takes the film particle's blended velocity, computed the same
way. The result is the separate ``g2p/flip`` + ``advect/rk`` pair's to float32 round-off
(tested); a pipeline that has a ``g2p`` stage too is refused at assembly (``Stage.replaces``).

The stage maintains the run's shared neighbour bins (``glaze_core.neighbours``): it rebuilds
them after its compaction, once per substep, for sticking and freeze and its own next sweep.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.model import Acceleration
from glaze_core.particles import REMOVED_COUNT, REMOVED_MASS, ParticleCompactor
from glaze_core.gridfuncs import cell_of
from glaze_core.neighbours import (CUBE, FAR, fall_velocity, first_contact, first_neighbour, nearest_fixed,
                                   next_neighbour, shared_bins)
from glaze_core.physics import G, is_fixed, is_liquid

from .common import axis_step, kind_at, sample_velocity, tri_weight, wall_open
from .fields import FACE_FIELDS, FACE_MARK_FIELDS, FACE_P2G_FIELDS, SOLID_CELL, FaceMarks
from .g2p import flip_ratio_field, flip_velocity



class AdvectParams(StageParams):
    scheme: Literal["rk2", "rk3"] = Field("rk2", description="Runge–Kutta scheme of the particle paths")
    max_speed: float = Field(20.0, gt=0.0, le=1.0e3,
                             description="velocity bound: particle and sampled grid speeds are clamped to it [m/s]")
    cfl: float = Field(1.0, gt=0.0, le=5.0, description="most cells a particle crosses per inner step [1]")
    max_substeps: int = Field(64, ge=1, le=10_000, description="most inner steps per substep before refusing [1]")
    rain: Literal["ballistic", "fluid"] = Field(
        "ballistic", description="emitted drops: 'ballistic' = in flight (gravity, drag to the wind, swept contact) "
                                 "until they touch a solid, the ice or the film, then liquid on the grid; 'fluid' = "
                                 "on the grid from the start")
    gravity: Acceleration = Field((0.0, -G, 0.0), description="gravity on drops in flight [m/s²], each |g_i| ≤ 1000")
    drag_time: float = Field(0.7, ge=0.0, le=1.0e4,
                             description="τ of the linear drag of a drop in flight toward the wind [s] (0: none); "
                                         "τ·|g| is its terminal fall speed (0.7 s: 6.9 m/s, a 2 mm raindrop)")
    impact_friction: float = Field(1.0, ge=0.0, le=10.0,
                                   description="Coulomb coefficient μ of a drop's impact on a solid: its tangential "
                                               "speed drops by μ·(normal speed lost), so a drop is not flung "
                                               "sideways off a bumpy particle surface (as advect/ballistic) [1]")
    max_flight_moves: int = Field(10_000, ge=1, le=10_000_000,
                                  description="swept micro-moves of a drop in flight per substep at most [1]")
    gather: Literal["none", "flip"] = Field(
        "none", description="'flip' = G2P fused into this stage: the film's FLIP/PIC blend is computed in the "
                            "advection kernel (the pipeline then has no g2p stage); 'none' = a g2p stage does it")
    flip_ratio: float = flip_ratio_field()


@wp.func
def clamp_speed(v: wp.vec3, vmax: float) -> wp.vec3:
    s = wp.length(v)
    if s > vmax:
        return v * (vmax / s)
    return v


@wp.func
def phi_base(phi: wp.array3d(dtype=wp.float32), q: wp.vec3) -> wp.vec3i:
    """The lowest of the 8 cell centres around q (q in cell-centre units), clamped so that all 8 are in the grid."""
    return wp.vec3i(wp.clamp(int(wp.floor(q[0])), 0, wp.max(phi.shape[0] - 2, 0)),
                    wp.clamp(int(wp.floor(q[1])), 0, wp.max(phi.shape[1] - 2, 0)),
                    wp.clamp(int(wp.floor(q[2])), 0, wp.max(phi.shape[2] - 2, 0)))


@wp.func
def phi_corner(phi: wp.array3d(dtype=wp.float32), b: wp.vec3i, a: int, bb: int, c: int) -> wp.vec3i:
    """Corner (a, bb, c) ∈ {0, 1}³ of the 8 cell centres from ``b``, clamped at a grid one cell thick."""
    return wp.vec3i(wp.min(b[0] + a, phi.shape[0] - 1), wp.min(b[1] + bb, phi.shape[1] - 1),
                    wp.min(b[2] + c, phi.shape[2] - 1))


@wp.func
def phi_fraction(q: wp.vec3, b: wp.vec3i) -> wp.vec3:
    """q's position in the 8 cell centres from ``b``, each component in [0, 1] (clamped at the grid's edge)."""
    return wp.vec3(wp.clamp(q[0] - float(b[0]), 0.0, 1.0), wp.clamp(q[1] - float(b[1]), 0.0, 1.0),
                   wp.clamp(q[2] - float(b[2]), 0.0, 1.0))


@wp.func
def sample_phi(phi: wp.array3d(dtype=wp.float32), x: wp.vec3, origin: wp.vec3, inv_h: float) -> float:
    """φ at x from the cell-centred level set, trilinear (clamped at the grid's edge) [m]."""
    q = (x - origin) * inv_h - wp.vec3(0.5, 0.5, 0.5)
    b = phi_base(phi, q)
    f = phi_fraction(q, b)
    val = float(0.0)
    for a in range(2):
        for bb in range(2):
            for c in range(2):
                n = phi_corner(phi, b, a, bb, c)
                val += tri_weight(f, a, bb, c) * phi[n[0], n[1], n[2]]
    return val


@wp.func
def node_gradient(phi: wp.array3d(dtype=wp.float32), i: int, j: int, k: int, inv_h: float) -> wp.vec3:
    """∇φ at cell centre (i, j, k) by central differences (one-sided at the grid's edge; 0 along an axis one cell
    thick) [1]."""
    g = wp.vec3(0.0)
    for axis in range(3):
        lo = wp.vec3i(i, j, k)
        hi = wp.vec3i(i, j, k)
        lo[axis] = wp.max(lo[axis] - 1, 0)
        hi[axis] = wp.min(hi[axis] + 1, phi.shape[axis] - 1)
        span = hi[axis] - lo[axis]
        if span > 0:
            g[axis] = (phi[hi[0], hi[1], hi[2]] - phi[lo[0], lo[1], lo[2]]) * inv_h / float(span)
    return g


@wp.func
def sample_phi_normal(phi: wp.array3d(dtype=wp.float32), x: wp.vec3, origin: wp.vec3, inv_h: float) -> wp.vec4:
    """(φ, ∇φ) at x: φ trilinear as ``sample_phi``, ∇φ the trilinear interpolation of the cell centres' central
    differences, continuous across the cell-centre planes (the trilinear φ's own gradient jumps there) [m, 1]."""
    q = (x - origin) * inv_h - wp.vec3(0.5, 0.5, 0.5)
    b = phi_base(phi, q)
    f = phi_fraction(q, b)
    val = float(0.0)
    g = wp.vec3(0.0)
    for a in range(2):
        for bb in range(2):
            for c in range(2):
                n = phi_corner(phi, b, a, bb, c)
                wt = tri_weight(f, a, bb, c)
                val += wt * phi[n[0], n[1], n[2]]
                g += wt * node_gradient(phi, n[0], n[1], n[2], inv_h)
    return wp.vec4(val, g[0], g[1], g[2])


@wp.func
def leaves_domain(p: wp.vec3, origin: wp.vec3, hi: wp.vec3, ow: int) -> bool:
    """True when p lies beyond an open domain wall."""
    out = False
    for axis in range(3):
        if p[axis] < origin[axis] and wall_open(ow, axis, 0):
            out = True
        if p[axis] > hi[axis] and wall_open(ow, axis, 1):
            out = True
    return out


@wp.func
def into_box(p: wp.vec3, origin: wp.vec3, hi: wp.vec3, eps: float) -> wp.vec3:
    """p put back inside the domain, eps from a (closed) wall it crossed."""
    q = p
    for axis in range(3):
        q[axis] = wp.clamp(q[axis], origin[axis] + eps, hi[axis] - eps)
    return q


@wp.func
def stop_at_walls(v: wp.vec3, p: wp.vec3, inside: wp.vec3) -> wp.vec3:
    """v without its components into the walls that moved p back to ``inside``."""
    out = v
    for axis in range(3):
        if inside[axis] > p[axis] and out[axis] < 0.0:
            out[axis] = 0.0
        if inside[axis] < p[axis] and out[axis] > 0.0:
            out[axis] = 0.0
    return out


@wp.func
def push_out_of_cells(p: wp.vec3, pn: wp.vec3, vel: wp.vec3, kind: wp.array3d(dtype=wp.int32), ow: int,
                      origin: wp.vec3, inv_h: float, eps: float) -> wp.vec3:
    """Staircase solids: pn moved out of a SOLID cell through its nearest non-solid face (or back to p);
    returns the new position (the caller zeroes the velocity into the solid)."""
    h = 1.0 / inv_h
    nx = kind.shape[0]
    ny = kind.shape[1]
    nz = kind.shape[2]
    qn = (pn - origin) * inv_h
    c = wp.vec3i(wp.clamp(int(wp.floor(qn[0])), 0, nx - 1), wp.clamp(int(wp.floor(qn[1])), 0, ny - 1),
                 wp.clamp(int(wp.floor(qn[2])), 0, nz - 1))
    if kind[c[0], c[1], c[2]] != SOLID_CELL:
        return pn
    best_axis = int(-1)
    best_side = int(0)
    best_d = float(1.0e30)
    for axis in range(3):
        for side in range(2):
            n = c + axis_step(axis, 2 * side - 1)
            inside = n[0] >= 0 and n[0] < nx and n[1] >= 0 and n[1] < ny and n[2] >= 0 and n[2] < nz
            if inside:
                if kind_at(kind, ow, n[0], n[1], n[2]) != SOLID_CELL:
                    dist = wp.abs(pn[axis] - (origin[axis] + float(c[axis] + side) * h))
                    if dist < best_d:
                        best_d = dist
                        best_axis = axis
                        best_side = side
    if best_axis < 0:
        return p
    out = pn
    out[best_axis] = origin[best_axis] + float(c[best_axis] + best_side) * h + float(2 * best_side - 1) * eps
    return out


@wp.struct
class FlipFaces:
    """The face arrays the film's velocity is sampled from (the MAC grid of ``glaze_flip.fields``)."""

    u: wp.array3d(dtype=wp.float32)  # projected face velocity, x faces [m/s]
    v: wp.array3d(dtype=wp.float32)  # y faces [m/s]
    w: wp.array3d(dtype=wp.float32)  # z faces [m/s]
    u0: wp.array3d(dtype=wp.float32)  # P2G's copy, x faces (the fused gather's; else the velocity again) [m/s]
    v0: wp.array3d(dtype=wp.float32)  # y faces [m/s]
    w0: wp.array3d(dtype=wp.float32)  # z faces [m/s]
    mark_u: FaceMarks  # valid faces, x
    mark_v: FaceMarks  # y
    mark_w: FaceMarks  # z
    alpha: float  # FLIP/PIC blend of the fused gather [1]


@wp.func
def face_velocity(p: wp.vec3, vel: wp.vec3, f: FlipFaces, origin: wp.vec3, inv_h: float) -> wp.vec3:
    """The grid velocity at p over the valid faces (``sample_velocity``) [m/s]."""
    return sample_velocity(p, vel, f.u, f.v, f.w, f.mark_u, f.mark_v, f.mark_w, origin, inv_h)


@wp.func
def gathered_velocity(p: wp.vec3, vel: wp.vec3, f: FlipFaces, origin: wp.vec3, inv_h: float) -> wp.vec3:
    """G2P's FLIP/PIC blend at p of a particle with velocity vel (``g2p.flip_velocity``) [m/s]."""
    return flip_velocity(p, vel, f.u, f.v, f.w, f.u0, f.v0, f.w0, f.mark_u, f.mark_v, f.mark_w, origin, inv_h,
                         f.alpha)


@wp.struct
class FilmConstants:
    """What ``advect_particles`` needs of the stage, fixed at setup (SI units)."""

    use_phi: int  # 1: the solid is P2G's level set (cell_solid_phi); 0: staircase SOLID cells
    r_d: float  # particle radius [m]
    origin: wp.vec3  # lower corner of the domain [m]
    inv_h: float  # 1 / cell size [1/m]
    dt: float  # inner step: substep / inner [s]
    inner: int  # inner steps per substep [1]
    vmax: float  # velocity bound [m/s]
    rk3: int  # 1: Ralston's RK3; 0: midpoint RK2
    gather: int  # 1: G2P fused in (the film's velocity is first the FLIP/PIC blend)


@wp.kernel
def advect_particles(c: FilmConstants, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                     phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     kind: wp.array3d(dtype=wp.int32), phi: wp.array3d(dtype=wp.float32),
                     open_walls: wp.array(dtype=wp.int32), in_flight: wp.array(dtype=wp.int32),
                     keep: wp.array(dtype=wp.int32), stuck: wp.array(dtype=wp.int32), f: FlipFaces):
    """Liquid on the grid: RK through the face velocity, walls, and the solid (level set or cells); with
    ``gather`` ≠ 0 the particle's velocity is first G2P's FLIP/PIC blend (u0, v0, w0: P2G's copy; α)."""
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]) or in_flight[i] != 0:
        return
    ow = open_walls[0]
    h = 1.0 / c.inv_h
    eps = 1.0e-3 * h
    hi = c.origin + wp.vec3(float(kind.shape[0]), float(kind.shape[1]), float(kind.shape[2])) * h
    p = x[i]
    vel = v[i]
    if c.gather != 0:
        vel = gathered_velocity(p, vel, f, c.origin, c.inv_h)
    vel = clamp_speed(vel, c.vmax)
    for _s in range(c.inner):
        k1 = clamp_speed(face_velocity(p, vel, f, c.origin, c.inv_h), c.vmax)
        pn = p
        if c.rk3 != 0:
            k2 = clamp_speed(face_velocity(p + 0.5 * c.dt * k1, k1, f, c.origin, c.inv_h), c.vmax)
            k3 = clamp_speed(face_velocity(p + 0.75 * c.dt * k2, k2, f, c.origin, c.inv_h), c.vmax)
            pn = p + c.dt * ((2.0 / 9.0) * k1 + (1.0 / 3.0) * k2 + (4.0 / 9.0) * k3)
        else:
            k2 = clamp_speed(face_velocity(p + 0.5 * c.dt * k1, k1, f, c.origin, c.inv_h), c.vmax)
            pn = p + c.dt * k2
        if leaves_domain(pn, c.origin, hi, ow):
            x[i] = pn
            v[i] = vel
            keep[i] = 0
            return
        inside = into_box(pn, c.origin, hi, eps)
        vel = stop_at_walls(vel, pn, inside)
        pn = inside
        if c.use_phi != 0:
            # sub-cell solid: a liquid centre stays r_d outside the solid's surface (φ ≥ r_d), pushed along the
            # continuous ∇φ (the trilinear φ's own gradient jumps at the cell centres and ratchets the film onto them)
            s = sample_phi_normal(phi, pn, c.origin, c.inv_h)
            if s[0] < c.r_d:
                g = wp.vec3(s[1], s[2], s[3])
                lg = wp.length(g)
                if lg > 1.0e-6:
                    n = g / lg
                    pn = pn + (c.r_d - s[0]) / lg * n
                    vn = wp.dot(vel, n)
                    if vn < 0.0:
                        vel = vel - vn * n
                else:
                    pn = p
        else:
            moved = push_out_of_cells(p, pn, vel, kind, ow, c.origin, c.inv_h, eps)
            vel = stop_at_walls(vel, pn, moved)
            pn = moved
        p = pn
    if c.use_phi != 0:
        if sample_phi(phi, p, c.origin, c.inv_h) < 0.0:
            wp.atomic_add(stuck, 0, 1)
    else:
        qe = (p - c.origin) * c.inv_h
        ce = wp.vec3i(wp.clamp(int(wp.floor(qe[0])), 0, kind.shape[0] - 1),
                      wp.clamp(int(wp.floor(qe[1])), 0, kind.shape[1] - 1),
                      wp.clamp(int(wp.floor(qe[2])), 0, kind.shape[2] - 1))
        if kind[ce[0], ce[1], ce[2]] == SOLID_CELL:
            wp.atomic_add(stuck, 0, 1)
    x[i] = p
    v[i] = vel


@wp.func
def surface_normal(xi: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                   head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                   reach: float) -> wp.vec3:
    """Outward normal of the solid at xi, not of one particle's bump: Σ_j (1 − |d_j|/reach)·d_j/|d_j| over the fixed
    particles j within ``reach`` (d_j = xi − x_j; searched in the 3×3×3 cells), unnormalised (0 if none)."""
    c = cell_of(xi, origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    n = wp.vec3(0.0)
    at = first_neighbour(c, CUBE, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if is_fixed(phase[j]):
            d = xi - x[j]
            ld = wp.length(d)
            if ld < reach and ld > 0.0:
                n += (1.0 - ld / reach) * d / ld
        at = next_neighbour(c, at, CUBE, head, nxt)
    return n


@wp.func
def film_attached(xj: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                  wet_phi: wp.array3d(dtype=wp.float32), use_wet: int) -> bool:
    """Film at xj is attached to the solid: within the adhesion band (``cell_wetting_phi`` of adhesion/wetting),
    else with a fixed particle in the 3×3×3 cells around it."""
    if use_wet != 0:
        c = cell_of(xj, origin, inv_h, wet_phi.shape[0], wet_phi.shape[1], wet_phi.shape[2])
        return wet_phi[c[0], c[1], c[2]] < 1.0  # 1e3 beyond the band
    return nearest_fixed(xj, x, phase, head, nxt, origin, inv_h)[3] < FAR


@wp.struct
class FlightConstants:
    """What ``fly_rain`` needs of the stage, fixed at setup (SI units)."""

    origin: wp.vec3  # lower corner of the domain [m]
    hi: wp.vec3  # upper corner of the domain [m]
    inv_h: float  # 1 / cell size [1/m]
    dt: float  # substep [s]
    g: wp.vec3  # gravity on drops in flight [m/s²]
    wind: wp.vec3  # the scene's wind [m/s]
    tau: float  # drag time τ [s]
    contact: float  # contact distance 2·r_d [m]
    step_max: float  # longest swept micro-move [m]
    mu: float  # Coulomb coefficient of an impact on the solid [1]
    max_moves: int  # micro-moves per substep at most [1]
    planar: int  # 1: a 2-D scene (one cell in z), motion in x-y only
    use_mass: int  # 1: particle_mass is allocated (the landed rain is tallied)
    use_wet: int  # 1: the adhesion band (cell_wetting_phi) tells attached film
    gather: int  # 1: G2P fused in (a drop onto attached film takes its blended velocity)


@wp.kernel
def fly_rain(c: FlightConstants, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
             phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), in_flight: wp.array(dtype=wp.int32),
             head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
             mass: wp.array(dtype=wp.float32), landed: wp.array(dtype=wp.int32),
             landed_mass: wp.array(dtype=wp.float64), keep: wp.array(dtype=wp.int32),
             wet_phi: wp.array3d(dtype=wp.float32), f: FlipFaces):
    """Drops in flight: dv/dt = g + (U − v)/τ integrated exactly; the path is swept in micro-moves against the
    ICE/SOLID particles and the film; at the first contact the drop stops there and joins the liquid with its
    momentum (into a solid it hit: its velocity into the surface is lost, and Coulomb friction μ acts; onto film
    attached to the solid: it takes the film particle's velocity, G2P's blend of it with ``gather`` ≠ 0).
    ``landed[i]`` = 1 marks it for the flag update."""
    i = wp.tid()
    landed[i] = 0
    if i >= count[0]:
        return
    if not is_liquid(phase[i]) or in_flight[i] == 0:
        return
    vi = v[i]
    v_mean = fall_velocity(vi, c.g, c.wind, c.tau, c.dt, 1)  # dv/dt = g + (U - v)/tau, exact
    v_end = fall_velocity(vi, c.g, c.wind, c.tau, c.dt, 0)
    if c.planar != 0:
        v_mean = wp.vec3(v_mean[0], v_mean[1], 0.0)
        v_end = wp.vec3(v_end[0], v_end[1], 0.0)
    xi = x[i]
    n_moves = wp.clamp(int(wp.ceil(wp.length(v_mean) * c.dt / c.step_max)), 1, c.max_moves)
    step = v_mean * (c.dt / float(n_moves))
    s = int(0)
    done = int(0)
    while s < n_moves and done == 0:
        s += 1
        hit = first_contact(xi, xi + step, c.contact, i, x, phase, in_flight, 1, head, nxt, c.origin, c.inv_h)
        j = int(hit[1])
        if j >= 0:
            xi = xi + hit[0] * step
            done = 1
            landed[i] = 1
            if c.use_mass != 0:
                wp.atomic_add(landed_mass, 0, wp.float64(mass[i]))  # rain intercepted by the branch, ice or film
            nrm = wp.vec3(0.0)
            if is_fixed(phase[j]):
                nrm = surface_normal(xi, x, phase, head, nxt, c.origin, c.inv_h, 2.0 * c.contact)
            elif film_attached(x[j], x, phase, head, nxt, c.origin, c.inv_h, wet_phi, c.use_wet):
                v_end = v[j]  # onto film attached to the solid: inelastic, through the film, against the solid
                if c.gather != 0:  # the velocity G2P gives that film particle in this substep
                    v_end = gathered_velocity(x[j], v_end, f, c.origin, c.inv_h)
            if wp.length(nrm) > 0.0:
                if c.planar != 0:
                    nrm = wp.vec3(nrm[0], nrm[1], 0.0)
                ln = wp.length(nrm)
                if ln > 1.0e-12:
                    nrm = nrm / ln
                    vn = wp.dot(v_end, nrm)
                    if vn < 0.0:
                        vt = v_end - vn * nrm
                        lt = wp.length(vt)
                        if lt > 0.0:  # Coulomb friction of the impact
                            vt = vt * wp.max(0.0, 1.0 - c.mu * (-vn) / lt)
                        v_end = vt
        else:
            xi = xi + step
        if xi[0] < c.origin[0] or xi[1] < c.origin[1] or xi[2] < c.origin[2] or xi[0] > c.hi[0] or xi[1] > c.hi[1] or \
                xi[2] > c.hi[2]:
            done = 1
    ow = open_walls[0]
    if leaves_domain(xi, c.origin, c.hi, ow):
        keep[i] = 0
    inside = into_box(xi, c.origin, c.hi, 1.0e-3 / c.inv_h)
    v[i] = stop_at_walls(v_end, xi, inside)
    x[i] = inside


@wp.kernel
def join_landed(landed: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                in_flight: wp.array(dtype=wp.int32)):
    """Landed drops join the liquid (before compaction, so the flag moves with the particle)."""
    i = wp.tid()
    if i < count[0] and landed[i] != 0:
        in_flight[i] = 0


class RungeKuttaAdvection(Stage):
    """RK2/RK3 advection of the film through the grid, ballistic rain in flight, solid and wall collisions."""

    slot = "advect"
    name = "rk"
    Params = AdvectParams
    reads = ("particle_x", "particle_v", "particle_phase", "particle_in_flight", "cell_kind", "grid_open_walls",
             *FACE_FIELDS, *FACE_MARK_FIELDS)
    writes = ("particle_x", "particle_v", "particle_in_flight", REMOVED_COUNT, REMOVED_MASS)

    @classmethod
    def refined_params(cls, params: dict, k: int) -> dict:
        """Cells K times smaller at the same dt: K times as many inner steps keep a particle within ``cfl``
        cells per inner step, so the bound on them grows by K (``glaze_core.refine``)."""
        n = int(params.get("max_substeps", AdvectParams.model_fields["max_substeps"].default))
        return {**params, "max_substeps": n * k}

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        if params.gather == "flip":  # G2P fused in: P2G's copy of the face velocity is read here, no g2p stage
            self.reads = (*self.reads, *FACE_P2G_FIELDS)
            self.replaces = ("g2p",)
        elif "flip_ratio" in params.model_fields_set:
            raise ValueError("flip_ratio is the fused gather's (gather = 'flip'); with gather = 'none' the g2p "
                             "stage blends, so set flip_ratio there")
        h = ctx.grid.cell_size
        self.inner = max(1, math.ceil(params.max_speed * ctx.dt / (params.cfl * h) - 1e-9))
        if self.inner > params.max_substeps:
            dt_ok = params.max_substeps * params.cfl * h / params.max_speed
            raise ValueError(
                f"max_speed = {params.max_speed:g} m/s over the substep dt = {ctx.dt:.4g} s crosses "
                f"{params.max_speed * ctx.dt / h:.4g} cells: {self.inner} inner steps at cfl = {params.cfl:g} exceed "
                f"max_substeps = {params.max_substeps}; use substeps of at most {dt_ok:.4g} s "
                f"(raise simulation.substeps), a larger max_substeps or a lower max_speed")
        self.contact = 2.0 * ctx.particle_radius
        if params.rain == "ballistic" and ctx.scene.resolve("rain_rate", default=0.0) > 0.0 and h <= self.contact:  # only a scene with rain flies
            raise ValueError(f"rain = 'ballistic' sweeps drops against the particles of the 3×3×3 cells around "
                             f"them, which needs grid.cell_size ({h:g} m) > 2·particles.radius "
                             f"({self.contact:g} m); use larger cells, smaller particles or rain = 'fluid'")

    def setup(self, state) -> None:
        ctx, dev = self.ctx, self.ctx.device
        g = ctx.grid
        self.origin = wp.vec3(*g.origin)
        self.hi = wp.vec3(*[g.origin[d] + g.extent[d] for d in range(3)])
        self.inv_h = 1.0 / g.cell_size
        self.compactor = ParticleCompactor(state, holder=self)  # its move buffers: borrowed scratch
        self.stuck = wp.zeros(1, dtype=wp.int32, device=dev)
        self.landed = wp.zeros(max(1, state.capacity), dtype=wp.int32, device=dev)
        self.landed_mass = wp.zeros(1, dtype=wp.float64, device=dev)
        self.use_mass = int(state.has("particle_mass"))
        self.mass = state.particle_mass if self.use_mass else wp.zeros(1, dtype=wp.float32, device=dev)
        self.use_phi = int(state.has("cell_solid_phi"))
        self.phi = state.cell_solid_phi if self.use_phi else wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.use_wet = int(state.has("cell_wetting_phi"))
        self.wet_phi = state.cell_wetting_phi if self.use_wet else wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.ballistic = self.params.rain == "ballistic"
        self.bins = shared_bins(state)
        self.bins.maintain(self.key, state)
        self.gather = int(self.params.gather == "flip")
        p = self.params
        fc = self.flight = FlightConstants()
        fc.origin, fc.hi, fc.inv_h, fc.dt = self.origin, self.hi, self.inv_h, ctx.dt
        fc.g = wp.vec3(*p.gravity)
        fc.wind = wp.vec3(*ctx.scene.resolve("wind", default=(0.0, 0.0, 0.0)))
        fc.tau, fc.contact = p.drag_time, self.contact
        fc.step_max = min(0.5 * g.cell_size, g.cell_size - self.contact)
        fc.mu, fc.max_moves, fc.planar = p.impact_friction, p.max_flight_moves, int(g.shape[2] == 1)
        fc.use_mass, fc.use_wet, fc.gather = self.use_mass, self.use_wet, self.gather
        film = self.film = FilmConstants()
        film.use_phi, film.r_d, film.origin, film.inv_h = self.use_phi, ctx.particle_radius, self.origin, self.inv_h
        film.dt, film.inner, film.vmax = ctx.dt / self.inner, self.inner, p.max_speed
        film.rk3, film.gather = 1 if p.scheme == "rk3" else 0, self.gather
        self.faces = self._faces(state)

    def _faces(self, state) -> FlipFaces:
        """The face arrays both kernels sample (built once: the state's arrays live as long as the run): the face
        velocity, P2G's copy (the velocity again, unread, without the fused gather), the face marks, and the blend
        α."""
        f = FlipFaces()
        f.u, f.v, f.w = state.face_u, state.face_v, state.face_w
        if self.gather:
            f.u0, f.v0, f.w0 = state.face_u_p2g, state.face_v_p2g, state.face_w_p2g
        else:
            f.u0, f.v0, f.w0 = f.u, f.v, f.w
        f.mark_u, f.mark_v, f.mark_w = state.face_mark_u, state.face_mark_v, state.face_mark_w
        f.alpha = self.params.flip_ratio
        return f

    def step(self, state) -> None:
        dev = self.ctx.device
        self.stuck.zero_()
        if self.ballistic:
            wp.launch(fly_rain, dim=state.capacity,
                      inputs=[self.flight, state.particle_x, state.particle_v, state.particle_phase,
                              state.particle_count, state.particle_in_flight, self.bins.head, self.bins.next,
                              state.grid_open_walls, self.mass, self.landed, self.landed_mass, self.compactor.keep,
                              self.wet_phi, self.faces], device=dev)
        wp.launch(advect_particles, dim=state.capacity,
                  inputs=[self.film, state.particle_x, state.particle_v, state.particle_phase, state.particle_count,
                          state.cell_kind, self.phi, state.grid_open_walls, state.particle_in_flight,
                          self.compactor.keep, self.stuck, self.faces], device=dev)
        if self.ballistic:
            wp.launch(join_landed, dim=state.capacity,
                      inputs=[self.landed, state.particle_count, state.particle_in_flight], device=dev)
        self.compactor.compact()
        self.bins.moved(self.key, state)  # the later stages of this substep and the next advect read them

    def diagnostics(self, state) -> dict[str, float]:
        v = state.live_particles("particle_v")
        fl = state.live_particles("particle_in_flight")
        return {"inner_steps": self.inner, "particles_removed": int(state.particles_removed.numpy()[0]),
                "stuck_in_solid": int(self.stuck.numpy()[0]), "particles_in_flight": int(fl.sum()),
                "rain_landed_kg": float(self.landed_mass.numpy()[0]),
                "max_particle_speed_m_per_s": float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0}
