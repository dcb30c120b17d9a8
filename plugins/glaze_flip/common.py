"""Warp functions shared by the FLIP stages: cell kinds with walls, MAC-face sampling, reductions.

Index conventions (see ``fields``): the lattice coordinate of a position x along axis a
for the component-a faces is q = (x − origin)/h − offset, offset_a = 0 on the face's own
axis and ½ on the two others; face (i, j, k) of axis a separates cell (i, j, k) − e_a
from cell (i, j, k).
"""

from __future__ import annotations

import warp as wp

from .fields import AIR, LIQUID, SOLID_CELL, FaceMarks

BLOCK = 256
"""Threads per block of the kernels that reduce with tiles (launch dims are padded to it)."""


MAX_LIST_THREADS = 1 << 18
"""Most threads a liquid-list kernel is launched with; each loops over list entries with that stride
(enough to fill an H100: 132 SMs × 2048 threads ≈ 2.7e5), so a box full of particle capacity does not
launch millions of idle threads per CG iteration."""


def padded(n: int, block: int = BLOCK) -> int:
    """Smallest multiple of ``block`` ≥ n (≥ block): the launch dim of a tile-reducing kernel."""
    return max(block, ((n + block - 1) // block) * block)


@wp.func
def wall_open(open_walls: int, axis: int, side: int) -> bool:
    """True when domain wall (axis, side) is open (side 0 = low, 1 = high)."""
    return ((open_walls >> (2 * axis + side)) & 1) != 0


@wp.func
def kind_at(kind: wp.array3d(dtype=wp.int32), open_walls: int, i: int, j: int, k: int) -> int:
    """Kind of cell (i, j, k); outside the domain a closed wall is SOLID and an open one AIR."""
    if i < 0:
        if wall_open(open_walls, 0, 0):
            return AIR
        return SOLID_CELL
    if i >= kind.shape[0]:
        if wall_open(open_walls, 0, 1):
            return AIR
        return SOLID_CELL
    if j < 0:
        if wall_open(open_walls, 1, 0):
            return AIR
        return SOLID_CELL
    if j >= kind.shape[1]:
        if wall_open(open_walls, 1, 1):
            return AIR
        return SOLID_CELL
    if k < 0:
        if wall_open(open_walls, 2, 0):
            return AIR
        return SOLID_CELL
    if k >= kind.shape[2]:
        if wall_open(open_walls, 2, 1):
            return AIR
        return SOLID_CELL
    return kind[i, j, k]


@wp.func
def axis_step(axis: int, d: int) -> wp.vec3i:
    """d times the unit index vector of ``axis``."""
    s = wp.vec3i(0, 0, 0)
    s[axis] = d
    return s


@wp.func
def liquid_owns_face(kind: wp.array3d(dtype=wp.int32), open_walls: int, c: wp.vec3i, axis: int, side: int) -> bool:
    """Whether liquid cell ``c`` updates its face on ``side`` (0 low, 1 high) of ``axis``: its low faces always,
    its high faces where they border air, so that a loop over the liquid cells visits each liquid face once."""
    if side == 0:
        return True
    f = c + axis_step(axis, 1)
    return kind_at(kind, open_walls, f[0], f[1], f[2]) == AIR


@wp.func
def face_is_solid(kind: wp.array3d(dtype=wp.int32), open_walls: int, axis: int, i: int, j: int, k: int) -> bool:
    """True when face (i, j, k) of ``axis`` touches a solid cell or a closed wall (velocity 0)."""
    lo = wp.vec3i(i, j, k) - axis_step(axis, 1)
    return kind_at(kind, open_walls, lo[0], lo[1], lo[2]) == SOLID_CELL or \
        kind_at(kind, open_walls, i, j, k) == SOLID_CELL


@wp.func
def face_touches_liquid(kind: wp.array3d(dtype=wp.int32), open_walls: int, axis: int, i: int, j: int, k: int) -> bool:
    lo = wp.vec3i(i, j, k) - axis_step(axis, 1)
    return kind_at(kind, open_walls, lo[0], lo[1], lo[2]) == LIQUID or kind_at(kind, open_walls, i, j, k) == LIQUID


@wp.func
def lattice(x: wp.vec3, origin: wp.vec3, inv_h: float, axis: int) -> wp.vec3:
    """Lattice coordinate of x for the faces of ``axis``."""
    q = (x - origin) * inv_h - wp.vec3(0.5, 0.5, 0.5)
    q[axis] = q[axis] + 0.5
    return q


@wp.func
def tri_weight(f: wp.vec3, a: int, b: int, c: int) -> float:
    wx = 1.0 - f[0]
    if a == 1:
        wx = f[0]
    wy = 1.0 - f[1]
    if b == 1:
        wy = f[1]
    wz = 1.0 - f[2]
    if c == 1:
        wz = f[2]
    return wx * wy * wz


@wp.func
def tri_gradient(f: wp.vec3, a: int, b: int, c: int, inv_h: float) -> wp.vec3:
    """∇ of the trilinear weight of corner (a, b, c) [1/m]."""
    wx = 1.0 - f[0]
    dx = -1.0
    if a == 1:
        wx = f[0]
        dx = 1.0
    wy = 1.0 - f[1]
    dy = -1.0
    if b == 1:
        wy = f[1]
        dy = 1.0
    wz = 1.0 - f[2]
    dz = -1.0
    if c == 1:
        wz = f[2]
        dz = 1.0
    return wp.vec3(dx * wy * wz, wx * dy * wz, wx * wy * dz) * inv_h


@wp.func
def face_valid(mark: FaceMarks, i: int, j: int, k: int) -> bool:
    """A face carries a meaningful velocity: a liquid face (P2G's mark 1) or a solid one (−1, velocity 0); 0 means
    empty. One byte read per face."""
    return int(mark[i, j, k]) != 0


@wp.func
def sample_face(face: wp.array3d(dtype=wp.float32), mark: FaceMarks, q: wp.vec3) -> wp.vec2:
    """(Σ w·u, Σ w) of the trilinear stencil at lattice coordinate q over the valid faces only."""
    b0 = int(wp.floor(q[0]))
    b1 = int(wp.floor(q[1]))
    b2 = int(wp.floor(q[2]))
    f = q - wp.vec3(float(b0), float(b1), float(b2))
    s = float(0.0)
    ws = float(0.0)
    for a in range(2):
        ii = b0 + a
        if ii >= 0 and ii < face.shape[0]:
            for b in range(2):
                jj = b1 + b
                if jj >= 0 and jj < face.shape[1]:
                    for c in range(2):
                        kk = b2 + c
                        if kk >= 0 and kk < face.shape[2]:
                            if face_valid(mark, ii, jj, kk):
                                w = tri_weight(f, a, b, c)
                                s += w * face[ii, jj, kk]
                                ws += w
    return wp.vec2(s, ws)


@wp.func
def sample_face_gradient(face: wp.array3d(dtype=wp.float32), mark: FaceMarks, q: wp.vec3,
                         mean: float, inv_h: float) -> wp.vec3:
    """Σ (u_f − mean)·∇w_f over the valid faces (APIC's affine row; exact for a linear field)."""
    b0 = int(wp.floor(q[0]))
    b1 = int(wp.floor(q[1]))
    b2 = int(wp.floor(q[2]))
    f = q - wp.vec3(float(b0), float(b1), float(b2))
    g = wp.vec3(0.0, 0.0, 0.0)
    for a in range(2):
        ii = b0 + a
        if ii >= 0 and ii < face.shape[0]:
            for b in range(2):
                jj = b1 + b
                if jj >= 0 and jj < face.shape[1]:
                    for c in range(2):
                        kk = b2 + c
                        if kk >= 0 and kk < face.shape[2]:
                            if face_valid(mark, ii, jj, kk):
                                g += (face[ii, jj, kk] - mean) * tri_gradient(f, a, b, c, inv_h)
    return g


@wp.func
def sample_velocity(x: wp.vec3, fallback: wp.vec3, u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32),
                    w: wp.array3d(dtype=wp.float32), mu: FaceMarks,
                    mv: FaceMarks, mw: FaceMarks, origin: wp.vec3,
                    inv_h: float) -> wp.vec3:
    """Grid velocity at x [m/s]; a component with no valid face around x keeps ``fallback``'s."""
    out = fallback
    su = sample_face(u, mu, lattice(x, origin, inv_h, 0))
    if su[1] > 0.0:
        out[0] = su[0] / su[1]
    sv = sample_face(v, mv, lattice(x, origin, inv_h, 1))
    if sv[1] > 0.0:
        out[1] = sv[0] / sv[1]
    sw = sample_face(w, mw, lattice(x, origin, inv_h, 2))
    if sw[1] > 0.0:
        out[2] = sw[0] / sw[1]
    return out


@wp.func
def unflatten(c: int, ny: int, nz: int) -> wp.vec3i:
    """(i, j, k) of the C-order flat cell index c."""
    return wp.vec3i(c // (ny * nz), (c // nz) % ny, c % nz)
