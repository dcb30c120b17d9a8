"""Sub-cell solid geometry from the fixed particles: a level set and the open fraction of every MAC face.

The solid is the union of the ICE and SOLID particles' spheres of radius r_d (the branch and its
ice are particles; paper §3.2.2). P2G with ``solid = "levelset"`` keeps (1) up to date on the
substeps where the fixed particles change (``SolidGeometry``), and does (2) and (3) every substep on
its active tiles (``glaze_core.tiles``):

1. ``cell_solid_phi`` at the cell centres and a node-centred copy φ_n at the cell corners:
   φ(x) = min_j |x − x_j| − r_d over the fixed particles j within one cell (one scatter pass over the
   fixed particles with ``atomic_min`` on the 4×4×4 cells and corners around each, so the cost
   follows the solid), capped at h − r_d (every point within h of a particle centre is reached, so
   φ is exact up to the cap). Outside the solid this is the distance to the union of spheres;
   inside it is a bounded negative value.
2. ``face_weight_u/v/w``: the open fraction w_f ∈ [0, 1] of each face, the part of the face's area
   where φ > 0, from φ at its 4 corners (the face split into two triangles, each with the linear
   interface through its corners: the area fractions of Batty, Bertails & Bridson 2007, "A fast
   variational framework for accurate solid-fluid coupling", SIGGRAPH; their 2-D edge fractions in a
   one-cell-thick scene).
3. A cell whose centre lies in the solid (φ < 0) and that holds no liquid is SOLID (not every
   cell a fixed particle touches: the solid cells follow the surface, not the particles' cells).
   Its faces, and closed domain walls, have w = 0: behind them is solid, so the pressure is
   Neumann there (no flux), the velocity the solid's (0).

The pressure operator of a LIQUID cell is then A q_c = Σ_f w_f (q_c − q_n) (``projection``), with
w_f < 1 where the solid cuts a face between two non-solid cells; the viscosity puts its no-slip
wall at the level set's distance (``forces``) and the advection keeps particles outside φ = r_d
(``advect``): a film sees the solid's surface at sub-cell resolution instead of a staircase.
"""

from __future__ import annotations

import warp as wp

from glaze_core.phases import is_fixed

from glaze_core.tiles import TILE_CELLS, face_of, inside, owns_face, tile_cell

from .common import face_is_solid
from .fields import LIQUID, SOLID_CELL


@wp.kernel
def scatter_distance(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     origin: wp.vec3, inv_h: float, h: float, r: float, reach: int,
                     cell_phi: wp.array3d(dtype=wp.float32), node_phi: wp.array3d(dtype=wp.float32)):
    """φ = min_j |x − x_j| − r at the cell centres and cell corners within ``reach`` cells of each fixed
    particle (a runtime bound: the loops are not unrolled)."""
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_fixed(phase[i]):
        return
    p = x[i]
    q = (p - origin) * inv_h
    b0 = int(wp.floor(q[0]))
    b1 = int(wp.floor(q[1]))
    b2 = int(wp.floor(q[2]))
    for a in range(-reach, reach + 2):
        for b in range(-reach, reach + 2):
            for c in range(-reach, reach + 2):
                ii = b0 + a
                jj = b1 + b
                kk = b2 + c
                node = origin + wp.vec3(float(ii), float(jj), float(kk)) * h
                if ii >= 0 and ii < node_phi.shape[0] and jj >= 0 and jj < node_phi.shape[1] and kk >= 0 and \
                        kk < node_phi.shape[2]:
                    wp.atomic_min(node_phi, ii, jj, kk, wp.length(node - p) - r)
                if ii >= 0 and ii < cell_phi.shape[0] and jj >= 0 and jj < cell_phi.shape[1] and kk >= 0 and \
                        kk < cell_phi.shape[2]:
                    centre = node + wp.vec3(0.5, 0.5, 0.5) * h
                    wp.atomic_min(cell_phi, ii, jj, kk, wp.length(centre - p) - r)


@wp.func
def open_fraction_edge(a: float, b: float) -> float:
    """Fraction of a segment where the linear φ through end values a, b is > 0."""
    if a > 0.0 and b > 0.0:
        return 1.0
    if a <= 0.0 and b <= 0.0:
        return 0.0
    if a > 0.0:
        return a / (a - b)
    return b / (b - a)


@wp.func
def open_fraction_triangle(a: float, b: float, c: float) -> float:
    """Fraction of a triangle's area where the linear φ through corner values a, b, c is > 0."""
    n = int(0)
    if a > 0.0:
        n += 1
    if b > 0.0:
        n += 1
    if c > 0.0:
        n += 1
    if n == 3:
        return 1.0
    if n == 0:
        return 0.0
    # sort so that p is the corner alone on its side
    p = a
    s = b
    t = c
    if (n == 1 and b > 0.0) or (n == 2 and b <= 0.0):
        p = b
        s = a
        t = c
    elif (n == 1 and c > 0.0) or (n == 2 and c <= 0.0):
        p = c
        s = a
        t = b
    lone = (p / (p - s)) * (p / (p - t))  # area fraction of the corner triangle on p's side
    if n == 1:
        return lone
    return 1.0 - lone


@wp.func
def face_open_fraction(node_phi: wp.array3d(dtype=wp.float32), axis: int, i: int, j: int, k: int,
                       planar: int) -> float:
    """Open fraction of face (i, j, k) of ``axis`` from φ at its 4 corners (2 in a one-cell-thick scene)."""
    e1 = wp.vec3i(0, 1, 0)
    e2 = wp.vec3i(0, 0, 1)
    if axis == 1:
        e1 = wp.vec3i(1, 0, 0)
    elif axis == 2:
        e1 = wp.vec3i(1, 0, 0)
        e2 = wp.vec3i(0, 1, 0)
    c00 = wp.vec3i(i, j, k)
    c10 = c00 + e1
    c01 = c00 + e2
    c11 = c10 + e2
    p00 = node_phi[c00[0], c00[1], c00[2]]
    p10 = node_phi[c10[0], c10[1], c10[2]]
    if planar != 0 and axis != 2:  # x-y scene: the face is an edge in the plane (its z-extent is uniform)
        return open_fraction_edge(p00, p10)
    p01 = node_phi[c01[0], c01[1], c01[2]]
    p11 = node_phi[c11[0], c11[1], c11[2]]
    return 0.5 * (open_fraction_triangle(p00, p10, p11) + open_fraction_triangle(p00, p11, p01))


@wp.kernel
def detect_change(fixed_sum: wp.array(dtype=wp.int64), seen: wp.array(dtype=wp.int64),
                  changed: wp.array(dtype=wp.int32)):
    """Raise ``changed`` when the fixed particles' (count, position hash) of this substep differs from the one the
    level set was built from; remember it and clear the sums for the next substep."""
    c = int(0)
    if fixed_sum[0] != seen[0] or fixed_sum[1] != seen[1]:
        c = 1
    changed[0] = c
    seen[0] = fixed_sum[0]
    seen[1] = fixed_sum[1]
    fixed_sum[0] = wp.int64(0)
    fixed_sum[1] = wp.int64(0)


@wp.kernel
def classify_tiles(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i, n: wp.vec3i,
                   cell_phi: wp.array3d(dtype=wp.float32), kind: wp.array3d(dtype=wp.int32), stride: int):
    """A cell of the active tiles whose centre is inside the solid and that holds no liquid is SOLID."""
    for a in range(wp.tid(), count[0] * TILE_CELLS, stride):
        c = tile_cell(tiles, a, tshape)
        if inside(c, n):
            if kind[c[0], c[1], c[2]] != LIQUID and cell_phi[c[0], c[1], c[2]] < 0.0:
                kind[c[0], c[1], c[2]] = SOLID_CELL


@wp.kernel
def weigh_tiles(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i, n: wp.vec3i,
                node_phi: wp.array3d(dtype=wp.float32), kind: wp.array3d(dtype=wp.int32),
                open_walls: wp.array(dtype=wp.int32), planar: int, wu: wp.array3d(dtype=wp.float32),
                wv: wp.array3d(dtype=wp.float32), ww: wp.array3d(dtype=wp.float32), stride: int):
    """Open fraction of each face of the active tiles; 0 on a closed wall and beside a SOLID cell (the solid
    behind it is Neumann)."""
    ow = open_walls[0]
    for a in range(wp.tid(), count[0] * TILE_CELLS, stride):
        c = tile_cell(tiles, a, tshape)
        if inside(c, n):
            for axis in range(3):
                for e in range(2):
                    if owns_face(c, n, axis, e):
                        f = face_of(c, axis, e)
                        wf = face_open_fraction(node_phi, axis, f[0], f[1], f[2], planar)
                        if face_is_solid(kind, ow, axis, f[0], f[1], f[2]):
                            wf = 0.0
                        if axis == 0:
                            wu[f[0], f[1], f[2]] = wf
                        elif axis == 1:
                            wv[f[0], f[1], f[2]] = wf
                        else:
                            ww[f[0], f[1], f[2]] = wf


class SolidGeometry:
    """The level set and face weights of one state (scratch allocated once; every method = Warp launches).

    The level set (steps 1 of the module's list) is rebuilt only on the substeps where the fixed particles
    changed: P2G's marking pass counts them and sums a hash of their positions into ``fixed_sum`` (fixed particles
    do not move, so the pair changes when one freezes, melts or is removed), ``detect_change`` compares it with
    the pair the level set was built from, and the rebuild runs under ``wp.capture_if`` on that device flag (a
    conditional node in a CUDA graph; an eager run reads the flag). The SOLID cells and the face weights depend on
    which cells hold liquid too, so they are redone every substep, on P2G's active tiles only: outside them no
    cell is liquid or solid, and the weights are those the last pass over them left."""

    def __init__(self, state, ctx, tiles):
        g = ctx.grid
        self.ctx = ctx
        self.tiles = tiles
        nx, ny, nz = g.shape
        dev = ctx.device
        self.node_phi = wp.zeros((nx + 1, ny + 1, nz + 1), dtype=wp.float32, device=dev)
        self.fixed_sum = wp.zeros(2, dtype=wp.int64, device=dev)
        self.seen = wp.full(2, -1, dtype=wp.int64, device=dev)  # no level set yet: the first substep builds it
        self.changed = wp.zeros(1, dtype=wp.int32, device=dev)
        self.origin = wp.vec3(*g.origin)
        self.h = g.cell_size
        self.cap = g.cell_size - ctx.particle_radius
        self.planar = int(nz == 1)
        self.weights = [state.face_weight_u, state.face_weight_v, state.face_weight_w]

    def update(self, state) -> None:
        """After P2G marked the LIQUID cells: the level set where the solid changed, then SOLID cells, then face
        weights on the active tiles."""
        dev = self.ctx.device
        wp.launch(detect_change, dim=1, inputs=[self.fixed_sum, self.seen, self.changed], device=dev)
        wp.capture_if(self.changed, on_true=self._rebuild, state=state)
        self.tiles.cells(classify_tiles, state.cell_solid_phi, state.cell_kind)
        self.tiles.cells(weigh_tiles, self.node_phi, state.cell_kind, state.grid_open_walls, self.planar,
                         *self.weights)

    def _rebuild(self, state) -> None:
        """φ at the cell centres and corners of the whole grid from the fixed particles."""
        state.cell_solid_phi.fill_(self.cap)
        self.node_phi.fill_(self.cap)
        wp.launch(scatter_distance, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_phase, state.particle_count, self.origin, 1.0 / self.h,
                          self.h, self.ctx.particle_radius, 1, state.cell_solid_phi, self.node_phi],
                  device=self.ctx.device)
