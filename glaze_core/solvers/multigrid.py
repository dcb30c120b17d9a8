"""Multigrid V-cycle preconditioner for the stencil systems (MGPCG, McAdams, Sifakis & Teran 2010).

McAdams A., Sifakis E., Teran J. (2010), "A parallel multigrid Poisson solver for fluids
simulation on large grids", Proc. ACM SIGGRAPH/Eurographics Symposium on Computer
Animation (SCA), 65–74: a geometric V-cycle used as the preconditioner of CG keeps the
iteration count nearly independent of the grid size on free-surface Poisson problems.

Hierarchy. Level 0 is the caller's compact system (the liquid list, or every cell). Level
ℓ ≥ 1 is a dense grid with half the cells of level ℓ−1 along every axis longer than one
cell (ceil(n/2); a one-cell axis of a 2-D scene stays one cell), down to at most 4 cells
per axis. Per level: ``kind`` and the face conductances ``gx, gy, gz``. As in McAdams et
al., a Dirichlet child wins: a coarse cell is Dirichlet (kind 2, holds 0) when a child is
(at level 0: a row has a Dirichlet face to a cell of the same coarse cell, e.g. the air
of the free surface), else an unknown (kind 1) when a child is, else nothing (kind 0,
holds 0; its faces carry no conductance unless a Dirichlet neighbour gave them one).
Measured: on the 2-D dam break of ``glaze study`` (CPU, h = a/16, tol 1e-5) the splash
phase took 8–22 iterations with "an unknown child wins" and 6–10 with this.
A coarse face's conductance is the mean of the child faces that lie on it, times
(h/H)² = ¼ along a coarsened axis: it re-discretises the same continuous operator, so
the sub-cell solid weights and the Dirichlet (air, held) conductances coarsen with it.
A child face is counted once: from its unknown side, or from its high side when both
sides are unknowns. The uniform diagonal term m (conduction's identity, the pressure's
regularisation) is the same on every level.

Cycle (symmetric, so CG's theory holds): at each level 2 weighted-Jacobi sweeps (ω = 2/3)
from zero, the residual restricted by R = Pᵀ/2^d (trilinear full weighting, d coarsened
axes; the fine-to-coarse stencil is clamped at the domain edge), the coarse correction
prolonged by trilinear P and added, then 2 more sweeps; on the coarsest level
``COARSEST_SWEEPS`` sweeps from zero. Every step is a Warp launch over the list (level 0)
or the level's dense grid, so the cycle is graph-capturable. Cost and memory of the
coarse levels: at most 1/7 of a dense fine grid (32 B per coarse cell).
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from .stencil import Operator, own_array
from .transfer import coarsen_face, gather_prolong, mark_parent, scatter_restrict

OMEGA = 2.0 / 3.0
"""Jacobi weight of the smoother (the optimal damping of the 3-D 7-point Laplacian's high modes)."""

COARSEST_SWEEPS = 15
"""Jacobi sweeps on the coarsest level (≤ 4 cells per axis); odd, so the ping-pong ends in x."""

COARSEST_CELLS = 4



@dataclass
class Level:
    """One dense coarse level (all arrays on the level's grid; faces per axis)."""

    shape: tuple[int, int, int]
    coarsened: wp.vec3i  # axes halved from the finer level
    kind: wp.array
    gx: wp.array
    gy: wp.array
    gz: wp.array
    diag: wp.array
    x: wp.array
    t: wp.array
    b: wp.array

    @classmethod
    def allocate(cls, shape, coarsened, alloc, depth: int = 1) -> Level:
        """The level's arrays from ``alloc(shape, dtype, name)`` (every one is rewritten by ``prepare`` or the cycle
        before it is read, so they may be scratch that lives only during a solve)."""
        nx, ny, nz = shape

        def z(name, s, dt=wp.float32):
            return alloc(s, dt, f"multigrid.level{depth}.{name}")

        return cls(shape=tuple(shape), coarsened=wp.vec3i(*coarsened), kind=z("kind", shape, wp.int32),
                   gx=z("gx", (nx + 1, ny, nz)), gy=z("gy", (nx, ny + 1, nz)), gz=z("gz", (nx, ny, nz + 1)),
                   diag=z("diag", shape), x=z("x", shape), t=z("t", shape), b=z("b", shape))


def hierarchy_shapes(shape) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """(shape, coarsened axes) of each coarse level below a fine grid ``shape``."""
    out = []
    cur = tuple(shape)
    while max(cur) > COARSEST_CELLS or not out:
        flags = tuple(1 if n > 1 else 0 for n in cur)
        if not any(flags):
            break
        cur = tuple((n + 1) // 2 if c else n for n, c in zip(cur, flags, strict=True))
        out.append((cur, flags))
    return out


# ---------------------------------------------------------------------------------------------------- dense levels


@wp.func
def face_g(gx: wp.array3d(dtype=wp.float32), gy: wp.array3d(dtype=wp.float32), gz: wp.array3d(dtype=wp.float32),
           c: wp.vec3i, f: int) -> float:
    """Conductance of face f (= 2·axis + side) of cell c."""
    axis = f // 2
    side = f % 2
    if axis == 0:
        return gx[c[0] + side, c[1], c[2]]
    if axis == 1:
        return gy[c[0], c[1] + side, c[2]]
    return gz[c[0], c[1], c[2] + side]


@wp.func
def across(c: wp.vec3i, f: int) -> wp.vec3i:
    n = c
    n[f // 2] = n[f // 2] + 2 * (f % 2) - 1
    return n


@wp.func
def is_unknown(kind: wp.array3d(dtype=wp.int32), n: wp.vec3i) -> bool:
    if n[0] < 0 or n[1] < 0 or n[2] < 0:
        return False
    if n[0] >= kind.shape[0] or n[1] >= kind.shape[1] or n[2] >= kind.shape[2]:
        return False
    return kind[n[0], n[1], n[2]] == 1


@wp.func
def dense_apply(kind: wp.array3d(dtype=wp.int32), gx: wp.array3d(dtype=wp.float32),
                gy: wp.array3d(dtype=wp.float32), gz: wp.array3d(dtype=wp.float32),
                x: wp.array3d(dtype=wp.float32), c: wp.vec3i, d: float) -> float:
    s = d * x[c[0], c[1], c[2]]
    for f in range(6):
        n = across(c, f)
        if is_unknown(kind, n):
            s -= face_g(gx, gy, gz, c, f) * x[n[0], n[1], n[2]]
    return s


@wp.kernel
def dense_zero(x: wp.array3d(dtype=wp.float32)):
    """x = 0 (a kernel, not a memset, so that it may sit in the body of a graph's conditional loop)."""
    i, j, k = wp.tid()
    x[i, j, k] = 0.0


@wp.kernel
def dense_diagonal(kind: wp.array3d(dtype=wp.int32), gx: wp.array3d(dtype=wp.float32),
                   gy: wp.array3d(dtype=wp.float32), gz: wp.array3d(dtype=wp.float32),
                   mass: wp.array(dtype=wp.float32), diag: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    d = float(1.0)
    if kind[i, j, k] == 1:
        d = mass[0]
        for f in range(6):
            d += face_g(gx, gy, gz, wp.vec3i(i, j, k), f)
        if d <= 0.0:
            d = 1.0
    diag[i, j, k] = d


@wp.kernel
def dense_sweep(kind: wp.array3d(dtype=wp.int32), gx: wp.array3d(dtype=wp.float32), gy: wp.array3d(dtype=wp.float32),
                gz: wp.array3d(dtype=wp.float32), diag: wp.array3d(dtype=wp.float32), b: wp.array3d(dtype=wp.float32),
                x_in: wp.array3d(dtype=wp.float32), x_out: wp.array3d(dtype=wp.float32), omega: float, from_zero: int):
    """Weighted Jacobi on the level's unknowns (0 elsewhere); ``from_zero`` takes x_in = 0."""
    i, j, k = wp.tid()
    if kind[i, j, k] != 1:
        x_out[i, j, k] = 0.0
        return
    d = diag[i, j, k]
    if from_zero != 0:
        x_out[i, j, k] = omega * b[i, j, k] / d
    else:
        c = wp.vec3i(i, j, k)
        x_out[i, j, k] = x_in[i, j, k] + omega * (b[i, j, k] - dense_apply(kind, gx, gy, gz, x_in, c, d)) / d


# ------------------------------------------- kernels between levels (their @wp.func helpers: .transfer)


@wp.kernel
def dense_coarsen(kind: wp.array3d(dtype=wp.int32), gx: wp.array3d(dtype=wp.float32),
                  gy: wp.array3d(dtype=wp.float32), gz: wp.array3d(dtype=wp.float32), coarsened: wp.vec3i,
                  kind_c: wp.array3d(dtype=wp.int32), gxc: wp.array3d(dtype=wp.float32),
                  gyc: wp.array3d(dtype=wp.float32), gzc: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    c = wp.vec3i(i, j, k)
    if kind[i, j, k] == 2:
        mark_parent(kind_c, c, coarsened, 2)
    if kind[i, j, k] != 1:
        return
    mark_parent(kind_c, c, coarsened, 1)
    shape = wp.vec3i(kind.shape[0], kind.shape[1], kind.shape[2])
    for f in range(6):
        g = face_g(gx, gy, gz, c, f)
        if g != 0.0:
            if f % 2 == 0 or not is_unknown(kind, across(c, f)):
                coarsen_face(c, f, g, shape, coarsened, gxc, gyc, gzc)


@wp.kernel
def dense_residual_restrict(kind: wp.array3d(dtype=wp.int32), gx: wp.array3d(dtype=wp.float32),
                            gy: wp.array3d(dtype=wp.float32), gz: wp.array3d(dtype=wp.float32),
                            diag: wp.array3d(dtype=wp.float32), b: wp.array3d(dtype=wp.float32),
                            x: wp.array3d(dtype=wp.float32), coarsened: wp.vec3i, bc: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    if kind[i, j, k] != 1:
        return
    c = wp.vec3i(i, j, k)
    res = b[i, j, k] - dense_apply(kind, gx, gy, gz, x, c, diag[i, j, k])
    if res != 0.0:
        scatter_restrict(bc, c, coarsened, res)


@wp.kernel
def dense_prolong(kind: wp.array3d(dtype=wp.int32), x: wp.array3d(dtype=wp.float32), coarsened: wp.vec3i,
                  xc: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    if kind[i, j, k] == 1:
        x[i, j, k] = x[i, j, k] + gather_prolong(xc, wp.vec3i(i, j, k), coarsened)


class Multigrid:
    """V-cycle preconditioner of an :class:`~glaze_core.solvers.stencil.Operator` (the ``prepare``/``apply``
    protocol of ``cg``)."""

    def __init__(self, op: Operator, device, alloc=None):
        """``alloc(shape, dtype, name)`` makes the level-0 work vector and every coarse level's arrays (default:
        arrays of its own; they are all rebuilt at every solve, so a stage may pass its scratch pool's borrow)."""
        alloc = alloc or own_array(device)
        self.op = op
        self.device = device
        self.t0 = alloc(op.size, wp.float32, "multigrid.t0")
        self.levels = [Level.allocate(s, c, alloc, i + 1) for i, (s, c) in enumerate(hierarchy_shapes(op.shape))]

    def prepare(self) -> None:
        """Coarsen the operator (kinds and face conductances) down the hierarchy, then the diagonals."""
        op, dev = self.op, self.device
        for lv in self.levels:
            for a in (lv.kind, lv.gx, lv.gy, lv.gz):
                a.zero_()
        if not self.levels:
            return
        first = self.levels[0]
        op.launch(op.k.coarsen, wp.vec3i(*op.shape), first.coarsened, first.kind, first.gx, first.gy, first.gz)
        for fine, coarse in zip(self.levels[:-1], self.levels[1:], strict=True):
            wp.launch(dense_coarsen, dim=fine.shape, inputs=[fine.kind, fine.gx, fine.gy, fine.gz, coarse.coarsened,
                                                             coarse.kind, coarse.gx, coarse.gy, coarse.gz], device=dev)
        for lv in self.levels:
            wp.launch(dense_diagonal, dim=lv.shape, inputs=[lv.kind, lv.gx, lv.gy, lv.gz, op.mass, lv.diag],
                      device=dev)

    def apply(self, r: wp.array, z: wp.array) -> None:
        """z = M⁻¹ r by one V-cycle (launches only)."""
        op = self.op
        ny, nz = op.shape[1], op.shape[2]
        op.sweep(r, self.t0, self.t0, OMEGA, True)
        op.sweep(r, self.t0, z, OMEGA, False)
        if self.levels:
            first = self.levels[0]
            wp.launch(dense_zero, dim=first.shape, inputs=[first.b], device=self.device)
            op.launch(op.k.residual_restrict, *op.diagonal_args, r, z, ny, nz, first.coarsened, first.b)
            self._cycle(0)
            op.launch(op.k.prolong, z, ny, nz, first.coarsened, first.x)
        op.sweep(r, z, self.t0, OMEGA, False)
        op.sweep(r, self.t0, z, OMEGA, False)

    def _sweep(self, lv: Level, x_in, x_out, from_zero: bool) -> None:
        wp.launch(dense_sweep, dim=lv.shape, inputs=[lv.kind, lv.gx, lv.gy, lv.gz, lv.diag, lv.b, x_in, x_out, OMEGA,
                                                     1 if from_zero else 0], device=self.device)

    def _cycle(self, n: int) -> None:
        """Approximate solve on coarse level n (b given, result in x)."""
        lv = self.levels[n]
        if n == len(self.levels) - 1:
            self._sweep(lv, lv.t, lv.x, True)
            for _ in range((COARSEST_SWEEPS - 1) // 2):
                self._sweep(lv, lv.x, lv.t, False)
                self._sweep(lv, lv.t, lv.x, False)
            return
        coarse = self.levels[n + 1]
        self._sweep(lv, lv.t, lv.t, True)
        self._sweep(lv, lv.t, lv.x, False)
        wp.launch(dense_zero, dim=coarse.shape, inputs=[coarse.b], device=self.device)
        wp.launch(dense_residual_restrict, dim=lv.shape, inputs=[lv.kind, lv.gx, lv.gy, lv.gz, lv.diag, lv.b, lv.x,
                                                                 coarse.coarsened, coarse.b], device=self.device)
        self._cycle(n + 1)
        wp.launch(dense_prolong, dim=lv.shape, inputs=[lv.kind, lv.x, coarse.coarsened, coarse.x], device=self.device)
        self._sweep(lv, lv.x, lv.t, False)
        self._sweep(lv, lv.t, lv.x, False)
