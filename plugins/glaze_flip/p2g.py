"""P2G: particle velocities to the MAC grid with mass weights, and cell classification.

Each liquid particle p (phase SUPERCOOLED or WATER) of mass m_p = ρ_liquid·(4/3)π r_d³
(or its ``particle_mass`` with ``mass = "field"``)
spreads its velocity onto the 8 nearest faces of each axis with trilinear weights
N(x_f − x_p): face mass M_f = Σ m_p N, face velocity u_f = Σ m_p N u_p / M_f (APIC adds
the particle's affine term C_p·(x_f − x_p)). Cells holding a liquid particle are LIQUID,
cells holding an ICE or SOLID particle are SOLID (solid wins), the rest AIR. Faces that
touch a solid cell or a closed domain wall get velocity 0 (fixed particles never move)
and the mark −1, liquid faces 1, empty ones 0 (``face_mark_*``, one byte per face), so later
stages tell liquid, solid and empty faces apart with one read. The mass weights M_f are
accumulated in ``face_*_p2g`` and the momenta in the grid velocity ``face_*`` itself; the
velocities are normalised in place, a fringe face (a liquid cell's face no particle's stencil
reached) then takes its cell's opposite face's velocity, and last the transferred velocity is
copied into ``face_*_p2g`` (FLIP's old velocity): P2G keeps no mass array.

``open_walls`` names the domain walls through which liquid may leave (free surface
there, particles crossing them are removed by ``advect``); every other wall is solid.
Faces that a particle's stencil reaches but that lie between two air cells are left empty
(M = 0): the liquid faces are exactly the faces of liquid cells. Last, the liquid cells are
gathered into a compact list that ``forces`` and ``projection`` launch over, so their cost
follows the liquid, and the pressure ``cell_p`` of the cells that stopped being liquid is
zeroed (the projection writes the liquid ones and warm-starts from them).

The grid work follows the particles, not the box (``glaze_core.tiles``): a first pass over the particles
marks the 8³-cell tiles within two cells of each particle on the grid, and the clears, the
normalisation, the classification and the list gather run over those tiles and the last
substep's only; P2G needs no grid scratch of its own beyond the tile lists (~0.6 B per cell). The cost is two passes over the particles plus a few over the cells
of the active tiles; the rest of the box costs nothing.
"""

from __future__ import annotations

import math
from typing import Literal

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.gridfuncs import cell_of
from glaze_core.phases import is_fixed, is_liquid
from glaze_core.tiles import (TILE, TILE_CELLS, TILE_ROWS, ActiveTiles, face_of, inside, mark_around, owns_face,
                              tile_cell, tile_row)

from .common import axis_step, face_is_solid, face_touches_liquid, kind_at
from .fields import (APIC_FIELDS, FACE_FIELDS, FACE_MARK_FIELDS, FACE_P2G_FIELDS, FACE_WEIGHT_FIELDS, LIST_FIELDS,
                     LIQUID, MARK_EMPTY, MARK_LIQUID, MARK_SOLID, SOLID_CELL, FaceMarks, open_wall_mask)
from .solid import SolidGeometry

HALO = wp.constant(2)
"""Cells around a particle's cell that P2G's work reaches: the trilinear stencil of the faces (±1), the level
set's scatter (−1…+2) and the faces a liquid cell's neighbours own."""

Wall = Literal["x-", "x+", "y-", "y+", "z-", "z+"]


class P2GParams(StageParams):
    open_walls: list[Wall] = Field(default_factory=list, max_length=6,
                                   description="domain walls that are open (free surface, outflow); the others "
                                               "are solid. Names: x-, x+, y-, y+, z-, z+")
    solid: Literal["cells", "levelset"] = Field(
        "cells", description="solid boundary: 'cells' = every cell holding an ICE or SOLID particle is solid (a "
                             "staircase); 'levelset' = sub-cell geometry: the signed distance to the particles' "
                             "spheres (cell_solid_phi) and the open fraction of every face (face_weight_*)")
    mass: Literal["radius", "field"] = Field(
        "radius", description="particle mass of the weights: 'radius' = ρ_liquid·(4/3)π r_d³ for every particle, "
                              "'field' = the particle_mass field [kg] (a scene or emitter must provide it)")


@wp.func
def splat_component(mom: wp.array3d(dtype=wp.float32), mass: wp.array3d(dtype=wp.float32), q: wp.vec3, vel: float,
                    affine: wp.vec3, m_p: float, h: float):
    b0 = int(wp.floor(q[0]))
    b1 = int(wp.floor(q[1]))
    b2 = int(wp.floor(q[2]))
    f = q - wp.vec3(float(b0), float(b1), float(b2))
    for a in range(2):
        ii = b0 + a
        if ii >= 0 and ii < mom.shape[0]:
            wx = 1.0 - f[0]
            if a == 1:
                wx = f[0]
            for b in range(2):
                jj = b1 + b
                if jj >= 0 and jj < mom.shape[1]:
                    wy = 1.0 - f[1]
                    if b == 1:
                        wy = f[1]
                    for c in range(2):
                        kk = b2 + c
                        if kk >= 0 and kk < mom.shape[2]:
                            wz = 1.0 - f[2]
                            if c == 1:
                                wz = f[2]
                            mw = m_p * wx * wy * wz
                            if mw > 0.0:
                                dx = (wp.vec3(float(ii), float(jj), float(kk)) - q) * h
                                wp.atomic_add(mass, ii, jj, kk, mw)
                                wp.atomic_add(mom, ii, jj, kk, mw * (vel + wp.dot(affine, dx)))


@wp.struct
class SplatConstants:
    """What ``transfer_particles`` needs of the stage, fixed at setup (SI units)."""

    use_apic: int  # 1: add each particle's affine velocity (p2g/apic)
    m_p: float  # particle mass when particle_mass is not read [kg]
    use_mass_field: int  # 1: each particle's own particle_mass
    solid_cells: int  # 1: fixed particles mark their cells SOLID (staircase); 0: the level set does
    origin: wp.vec3  # lower corner of the domain [m]
    inv_h: float  # 1 / cell size [1/m]


@wp.kernel
def transfer_particles(sc: SplatConstants, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                       phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), cu: wp.array(dtype=wp.vec3),
                       cv: wp.array(dtype=wp.vec3), cw: wp.array(dtype=wp.vec3), mass_p: wp.array(dtype=wp.float32),
                       in_flight: wp.array(dtype=wp.int32), kind: wp.array3d(dtype=wp.int32),
                       mom_u: wp.array3d(dtype=wp.float32), mass_u: wp.array3d(dtype=wp.float32),
                       mom_v: wp.array3d(dtype=wp.float32), mass_v: wp.array3d(dtype=wp.float32),
                       mom_w: wp.array3d(dtype=wp.float32), mass_w: wp.array3d(dtype=wp.float32)):
    i = wp.tid()
    if i >= count[0]:
        return
    p = x[i]
    ph = phase[i]
    c = cell_of(p, sc.origin, sc.inv_h, kind.shape[0], kind.shape[1], kind.shape[2])
    if is_fixed(ph):
        if sc.solid_cells != 0:
            wp.atomic_max(kind, c[0], c[1], c[2], SOLID_CELL)
        return
    if not is_liquid(ph) or in_flight[i] != 0:  # rain in flight is not on the grid
        return
    wp.atomic_max(kind, c[0], c[1], c[2], LIQUID)
    m = sc.m_p
    if sc.use_mass_field != 0:
        m = mass_p[i]
    q = (p - sc.origin) * sc.inv_h
    vel = v[i]
    a_u = wp.vec3(0.0, 0.0, 0.0)
    a_v = wp.vec3(0.0, 0.0, 0.0)
    a_w = wp.vec3(0.0, 0.0, 0.0)
    if sc.use_apic != 0:
        a_u = cu[i]
        a_v = cv[i]
        a_w = cw[i]
    h = 1.0 / sc.inv_h
    splat_component(mom_u, mass_u, q - wp.vec3(0.0, 0.5, 0.5), vel[0], a_u, m, h)
    splat_component(mom_v, mass_v, q - wp.vec3(0.5, 0.0, 0.5), vel[1], a_v, m, h)
    splat_component(mom_w, mass_w, q - wp.vec3(0.5, 0.5, 0.0), vel[2], a_w, m, h)


@wp.kernel
def mark_particles(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                   in_flight: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float, n: wp.vec3i,
                   tshape: wp.vec3i, mark: wp.array(dtype=wp.int32), count_fixed: int,
                   fixed_sum: wp.array(dtype=wp.int64)):
    """Mark the tiles around every particle on the grid (liquid not in flight, fixed); with ``count_fixed`` count
    the fixed particles and sum a hash of their positions (fixed particles do not move: the pair changes when the
    solid does)."""
    i = wp.tid()
    if i >= count[0]:
        return
    ph = phase[i]
    fixed = is_fixed(ph)
    if not fixed and (not is_liquid(ph) or in_flight[i] != 0):
        return
    p = x[i]
    mark_around(cell_of(p, origin, inv_h, n[0], n[1], n[2]), HALO, n, tshape, mark)
    if fixed and count_fixed != 0:
        q = (p - origin) * (inv_h * 256.0)
        hx = wp.uint32(int(wp.floor(q[0]))) * wp.uint32(73856093)
        hy = wp.uint32(int(wp.floor(q[1]))) * wp.uint32(19349663)
        hz = wp.uint32(int(wp.floor(q[2]))) * wp.uint32(83492791)
        wp.atomic_add(fixed_sum, 0, wp.int64(1))
        wp.atomic_add(fixed_sum, 1, wp.int64(hx ^ hy ^ hz))


@wp.func
def set_face(u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
             axis: int, f: wp.vec3i, value: float):
    if axis == 0:
        u[f[0], f[1], f[2]] = value
    elif axis == 1:
        v[f[0], f[1], f[2]] = value
    else:
        w[f[0], f[1], f[2]] = value


@wp.kernel
def clear_tiles(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i, n: wp.vec3i,
                kind: wp.array3d(dtype=wp.int32), mom_u: wp.array3d(dtype=wp.float32),
                mom_v: wp.array3d(dtype=wp.float32), mom_w: wp.array3d(dtype=wp.float32),
                mass_u: wp.array3d(dtype=wp.float32), mass_v: wp.array3d(dtype=wp.float32),
                mass_w: wp.array3d(dtype=wp.float32), stride: int):
    """Zero the cell kinds, face momenta and masses of the active tiles (P2G's accumulators)."""
    for a in range(wp.tid(), count[0] * TILE_CELLS, stride):
        c = tile_cell(tiles, a, tshape)
        if inside(c, n):
            kind[c[0], c[1], c[2]] = 0
            for axis in range(3):
                for e in range(2):
                    if owns_face(c, n, axis, e):
                        f = face_of(c, axis, e)
                        set_face(mom_u, mom_v, mom_w, axis, f, 0.0)
                        set_face(mass_u, mass_v, mass_w, axis, f, 0.0)


@wp.func
def face_blocked(kind: wp.array3d(dtype=wp.int32), ow: int, axis: int, i: int, j: int, k: int,
                 weight: wp.array3d(dtype=wp.float32), use_weight: int) -> bool:
    """The face holds the solid's velocity 0: no open part (level set), or it touches a solid cell (cells)."""
    if use_weight != 0:
        return weight[i, j, k] <= 0.0
    return face_is_solid(kind, ow, axis, i, j, k)


@wp.func
def normalise_face(mom: wp.array3d(dtype=wp.float32), mass: wp.array3d(dtype=wp.float32),
                   kind: wp.array3d(dtype=wp.int32), ow: int, axis: int, i: int, j: int, k: int,
                   weight: wp.array3d(dtype=wp.float32), use_weight: int, mark: FaceMarks) -> float:
    """Velocity M⁻¹·Σ m N u of face (i, j, k) of ``axis`` from its momentum and mass (its own entries only), and
    its mark: solid (velocity 0), empty, or liquid (a fringe face, a liquid cell's face that got no weight, is given
    its velocity by ``fringe_tiles``)."""
    m = mass[i, j, k]
    u = float(0.0)
    if m > 0.0:
        u = mom[i, j, k] / m
    code = MARK_LIQUID
    if face_blocked(kind, ow, axis, i, j, k, weight, use_weight):
        u = 0.0
        code = MARK_SOLID
    elif not face_touches_liquid(kind, ow, axis, i, j, k):
        # reached by a particle's stencil or not, a face between two air cells is not a liquid face: neither forces
        # nor projection act on it (sampling renormalises over the others)
        u = 0.0
        code = MARK_EMPTY
    mark[i, j, k] = wp.int8(code)
    return u


@wp.kernel
def normalise_tiles(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i,
                    n: wp.vec3i, kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
                    mom_u: wp.array3d(dtype=wp.float32), mom_v: wp.array3d(dtype=wp.float32),
                    mom_w: wp.array3d(dtype=wp.float32), mass_u: wp.array3d(dtype=wp.float32),
                    mass_v: wp.array3d(dtype=wp.float32), mass_w: wp.array3d(dtype=wp.float32),
                    wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
                    ww: wp.array3d(dtype=wp.float32), use_weight: int, mark_u: FaceMarks, mark_v: FaceMarks,
                    mark_w: FaceMarks, stride: int):
    """The faces of the active tiles: the momentum arrays become the velocity (in place: each face reads only its
    own momentum and mass) and the marks are written."""
    ow = open_walls[0]
    for a in range(wp.tid(), count[0] * TILE_CELLS, stride):
        c = tile_cell(tiles, a, tshape)
        if inside(c, n):
            for e in range(2):
                if owns_face(c, n, 0, e):
                    f = face_of(c, 0, e)
                    mom_u[f[0], f[1], f[2]] = normalise_face(mom_u, mass_u, kind, ow, 0, f[0], f[1], f[2], wu,
                                                             use_weight, mark_u)
                if owns_face(c, n, 1, e):
                    f = face_of(c, 1, e)
                    mom_v[f[0], f[1], f[2]] = normalise_face(mom_v, mass_v, kind, ow, 1, f[0], f[1], f[2], wv,
                                                             use_weight, mark_v)
                if owns_face(c, n, 2, e):
                    f = face_of(c, 2, e)
                    mom_w[f[0], f[1], f[2]] = normalise_face(mom_w, mass_w, kind, ow, 2, f[0], f[1], f[2], ww,
                                                             use_weight, mark_w)


@wp.func
def fringe_face(vel: wp.array3d(dtype=wp.float32), mass: wp.array3d(dtype=wp.float32), mark: FaceMarks,
                kind: wp.array3d(dtype=wp.int32), ow: int, axis: int, f: wp.vec3i,
                weight: wp.array3d(dtype=wp.float32), use_weight: int):
    """A liquid face that got no weight (a particle exactly on the opposite face) takes the velocity of its liquid
    cell's opposite face, so the projection does not see a spurious 0 (0 if that face is solid). The opposite face
    of a liquid cell always got weight from the cell's particle, so it is no fringe face itself: no race."""
    if int(mark[f[0], f[1], f[2]]) != MARK_LIQUID or mass[f[0], f[1], f[2]] > 0.0:
        return
    e = axis_step(axis, 1)
    u = float(0.0)
    found = False
    for side in range(2):
        cell = f - e
        other = f - e
        if side == 1:
            cell = f
            other = f + e
        if not found and kind_at(kind, ow, cell[0], cell[1], cell[2]) == LIQUID:
            if other[axis] >= 0 and other[axis] < mass.shape[axis]:
                if not face_blocked(kind, ow, axis, other[0], other[1], other[2], weight, use_weight):
                    if mass[other[0], other[1], other[2]] > 0.0:
                        u = vel[other[0], other[1], other[2]]
                        found = True
                else:
                    found = True  # opposite face solid: velocity 0
    vel[f[0], f[1], f[2]] = u


@wp.kernel
def fringe_tiles(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i, n: wp.vec3i,
                 kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
                 u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
                 mass_u: wp.array3d(dtype=wp.float32), mass_v: wp.array3d(dtype=wp.float32),
                 mass_w: wp.array3d(dtype=wp.float32), mark_u: FaceMarks, mark_v: FaceMarks, mark_w: FaceMarks,
                 wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
                 ww: wp.array3d(dtype=wp.float32), use_weight: int, stride: int):
    """The fringe faces of the active tiles (after ``normalise_tiles``: the velocities they copy are final)."""
    ow = open_walls[0]
    for a in range(wp.tid(), count[0] * TILE_CELLS, stride):
        c = tile_cell(tiles, a, tshape)
        if inside(c, n):
            for e in range(2):
                if owns_face(c, n, 0, e):
                    fringe_face(u, mass_u, mark_u, kind, ow, 0, face_of(c, 0, e), wu, use_weight)
                if owns_face(c, n, 1, e):
                    fringe_face(v, mass_v, mark_v, kind, ow, 1, face_of(c, 1, e), wv, use_weight)
                if owns_face(c, n, 2, e):
                    fringe_face(w, mass_w, mark_w, kind, ow, 2, face_of(c, 2, e), ww, use_weight)


@wp.kernel
def finish_rows(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i, n: wp.vec3i,
                kind: wp.array3d(dtype=wp.int32), p2g_u: wp.array3d(dtype=wp.float32),
                p2g_v: wp.array3d(dtype=wp.float32), p2g_w: wp.array3d(dtype=wp.float32),
                u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
                cell_p: wp.array3d(dtype=wp.float32), rows: wp.array(dtype=wp.int32), stride: int):
    """Per z-row of the active tiles: P2G's copy of the velocity (``face_*_p2g``, until now the mass weights) = the
    grid velocity, the pressure 0 in cells that are not liquid (the projection writes the liquid ones), and the
    row's liquid count."""
    for a in range(wp.tid(), count[0] * TILE_ROWS, stride):
        c0 = tile_row(tiles, a, tshape)
        liquid = int(0)
        if c0[0] < n[0] and c0[1] < n[1]:
            for dz in range(wp.min(TILE, n[2] - c0[2])):
                c = c0 + wp.vec3i(0, 0, dz)
                for axis in range(3):
                    for e in range(2):
                        if owns_face(c, n, axis, e):
                            f = face_of(c, axis, e)
                            if axis == 0:
                                p2g_u[f[0], f[1], f[2]] = u[f[0], f[1], f[2]]
                            elif axis == 1:
                                p2g_v[f[0], f[1], f[2]] = v[f[0], f[1], f[2]]
                            else:
                                p2g_w[f[0], f[1], f[2]] = w[f[0], f[1], f[2]]
                if kind[c[0], c[1], c[2]] == LIQUID:
                    liquid += 1
                else:
                    cell_p[c[0], c[1], c[2]] = 0.0
        rows[a] = liquid


@wp.func
def liquid_cell(kind: wp.array3d(dtype=wp.int32), i: int, j: int, k: int) -> bool:
    """The pressure rows are the LIQUID cells (``finish_rows`` counts them per row)."""
    return kind[i, j, k] == LIQUID


class _P2G(Stage):
    slot = "p2g"
    Params = P2GParams
    use_apic = 0
    reads = ("particle_x", "particle_v", "particle_phase")
    # particle_in_flight is state of the substep loop (emitted drops start at its fill 1, advect/rk clears it when
    # they land, P2G skips drops in flight); builders place their liquid at 0 when the field is allocated, so it
    # is declared as written here and no scene has to provide it
    writes = ("particle_in_flight", "cell_kind", "grid_open_walls", *FACE_FIELDS, *FACE_P2G_FIELDS,
              *FACE_MARK_FIELDS, *LIST_FIELDS, "cell_p")

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        if params.mass == "field":
            self.reads = (*self.reads, "particle_mass")
        if params.solid == "levelset":
            self.writes = (*self.writes, "cell_solid_phi", *FACE_WEIGHT_FIELDS)

    def setup(self, state) -> None:
        ctx = self.ctx
        dev = ctx.device
        r = ctx.particle_radius
        self.m_p = ctx.materials.liquid.density * 4.0 / 3.0 * math.pi * r**3
        self.origin = wp.vec3(*ctx.grid.origin)
        self.inv_h = 1.0 / ctx.grid.cell_size
        self.open_mask = open_wall_mask(self.params.open_walls)
        self.slot_flat = state.cell_liquid_slot.flatten()
        self.list_flat = state.cell_liquid_list.flatten()
        self.tiles = ActiveTiles(ctx.grid.shape, dev)
        state.grid_open_walls.fill_(self.open_mask)
        if self.use_apic:
            self.affine = [getattr(state, n) for n in APIC_FIELDS]
        else:
            dummy = wp.zeros(1, dtype=wp.vec3, device=dev)
            self.affine = [dummy, dummy, dummy]
        self.use_mass_field = 1 if self.params.mass == "field" else 0
        self.mass_p = state.particle_mass if self.use_mass_field else wp.zeros(1, dtype=wp.float32, device=dev)
        self.levelset = self.params.solid == "levelset"
        self.geometry = SolidGeometry(state, ctx, self.tiles) if self.levelset else None
        self.fixed_sum = self.geometry.fixed_sum if self.levelset else wp.zeros(2, dtype=wp.int64, device=dev)
        none = wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.weights = [getattr(state, n) for n in FACE_WEIGHT_FIELDS] if self.levelset else [none] * 3
        sc = self.splat = SplatConstants()
        sc.use_apic, sc.m_p, sc.use_mass_field = self.use_apic, self.m_p, self.use_mass_field
        sc.solid_cells, sc.origin, sc.inv_h = 0 if self.levelset else 1, self.origin, self.inv_h

    def step(self, state) -> None:
        dev, tiles = self.ctx.device, self.tiles
        # the grid velocity arrays accumulate the momentum Σ m N u and face_*_p2g the mass Σ m N; the velocity is
        # normalised in place, then copied into face_*_p2g
        mom = [getattr(state, n) for n in FACE_FIELDS]
        p2g = masses = [getattr(state, n) for n in FACE_P2G_FIELDS]
        marks = [getattr(state, n) for n in FACE_MARK_FIELDS]
        wp.launch(mark_particles, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_phase, state.particle_count, state.particle_in_flight,
                          self.origin, self.inv_h, tiles.n, tiles.tshape, tiles.mark, int(self.levelset),
                          self.fixed_sum], device=dev)
        tiles.update()
        tiles.cells(clear_tiles, state.cell_kind, *mom, *masses)
        wp.launch(transfer_particles, dim=state.capacity,
                  inputs=[self.splat, state.particle_x, state.particle_v, state.particle_phase, state.particle_count,
                          *self.affine, self.mass_p, state.particle_in_flight, state.cell_kind,
                          mom[0], masses[0], mom[1], masses[1], mom[2], masses[2]], device=dev)
        if self.geometry is not None:
            self.geometry.update(state)
        tiles.cells(normalise_tiles, state.cell_kind, state.grid_open_walls, *mom, *masses, *self.weights,
                    int(self.levelset), *marks)
        tiles.cells(fringe_tiles, state.cell_kind, state.grid_open_walls, *mom, *masses, *marks, *self.weights,
                    int(self.levelset))
        tiles.rows_of(finish_rows, state.cell_kind, *p2g, *mom, state.cell_p, tiles.rows)
        tiles.scan_rows(state.grid_liquid_cells)
        tiles.gather(liquid_cell, state.cell_kind, self.list_flat, self.slot_flat)


class FlipP2G(_P2G):
    """P2G onto the MAC grid with mass weights (trilinear), and liquid/air/solid cell classification."""

    name = "flip"


class ApicP2G(_P2G):
    """APIC P2G: as ``flip`` plus each particle's affine velocity C_p·(x_f − x_p) (pair with g2p/apic)."""

    name = "apic"
    use_apic = 1
    requires = ("g2p/apic",)
    # The affine fields are read-modify-write state of the pair p2g/apic + g2p/apic: they start at 0 (their
    # fill), so they are declared as written here (no scene has to provide them).
    writes = (*_P2G.writes, *APIC_FIELDS)
