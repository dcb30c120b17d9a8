"""Multigrid V-cycle preconditioner for the stencil systems (MGPCG, McAdams, Sifakis & Teran 2010).

McAdams A., Sifakis E., Teran J. (2010), "A parallel multigrid Poisson solver for fluids
simulation on large grids", Proc. ACM SIGGRAPH/Eurographics Symposium on Computer
Animation (SCA), 65–74: a geometric V-cycle used as the preconditioner of CG keeps the
iteration count nearly independent of the grid size on free-surface Poisson problems.

Hierarchy. Level 0 is the caller's compact system (the liquid list, or every cell). Level
ℓ ≥ 1 is a dense grid with half the cells of level ℓ−1 along every axis longer than one
cell (ceil(n/2); a one-cell axis of a 2-D scene stays one cell), down to at most
``Cycle.coarsest`` (4) cells per axis. Per level: ``kind`` and the face conductances ``gx, gy, gz``. As in McAdams et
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

Cycle (symmetric, so CG's theory holds; its knobs are a :class:`Cycle`): at each level
``sweeps`` smoothing sweeps from zero, the residual restricted by R = Pᵀ/2^d (trilinear full
weighting, d coarsened axes; the fine-to-coarse stencil is clamped at the domain edge), the
coarse correction prolonged by trilinear P and added, then as many sweeps again (in the
adjoint order); on the coarsest level ``coarsest_sweeps`` sweeps from zero. The default
smoother is two Jacobi sweeps with the Chebyshev weights of [1/3, 2] (0.570, 1.732): on the
128³ dam break of the bench (526,848 unknowns, cold, to ‖r‖/‖b‖ ≤ 1e-6) CG takes 14
iterations with it against 18 with two sweeps at ω = 2/3 (the earlier default), at the same
cost per sweep, and 41 launches per iteration against 61 for red-black Gauss–Seidel (whose
half sweeps each read every row; 12 iterations); see ``benchmarks/mgpcg.py`` and
docs/solvers.md. Each coarse level's last sweep of a cycle clears its b for the next
restriction, and the last level-0 sweep adds r·z for the CG (``fuses_dot``). Every step is a Warp launch over the list
(level 0) or the level's dense grid, so the cycle is graph-capturable. Cost and memory of
the coarse levels: at most 1/7 of a dense fine grid (32 B per coarse cell).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from .stencil import Operator, own_array
from .transfer import coarsen_face, gather_prolong, mark_parent, scatter_restrict

SMOOTHERS = ("jacobi", "chebyshev", "rbgs")

CHEBYSHEV_UPPER = 2.0
"""Upper end of the spectrum of D⁻¹A that the Chebyshev smoother damps (D⁻¹A of a stencil of the ``stencil`` form
has its eigenvalues in (0, 2]: Gershgorin)."""


def chebyshev_weights(count: int, lower: float, upper: float = CHEBYSHEV_UPPER) -> list[float]:
    """Jacobi weights ω_k = 1/λ_k of ``count`` sweeps whose error polynomial Π (1 − ω_k λ) is the Chebyshev
    polynomial of least maximum on [lower, upper] (λ_k its roots), largest root first."""
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    return [1.0 / (mid + half * math.cos(math.pi * (2 * k + 1) / (2 * count))) for k in range(count)]

SHAPES = ("V", "W")


@dataclass(frozen=True)
class Cycle:
    """The knobs of the preconditioner's cycle (defaults: the configuration measured best on the dam break,
    ``benchmarks/mgpcg.py``, docs/results/2026-12-25-multigrid).

    ``smoother``: ``"jacobi"`` (weighted Jacobi, weight ``omega``, ping-pong between two vectors),
    ``"chebyshev"`` (Jacobi sweeps whose weights are the reciprocal Chebyshev nodes of [``chebyshev_lower``, 2],
    the part of D⁻¹A's spectrum a smoother must damp: the error polynomial of least maximum there) or ``"rbgs"``
    (red-black Gauss–Seidel in place; ``omega`` ≠ 1 makes it SOR); ``sweeps``: smoothing sweeps before and as many
    after the coarse correction (a red-black sweep is a red and a black half sweep); ``shape``: ``"V"`` or ``"W"``
    (two coarse cycles per level); ``coarsest``: most cells per axis of the coarsest level; ``coarsest_sweeps``:
    sweeps there (weighted Jacobi at ``omega``, or red-black ones followed by one more red half sweep, for
    symmetry); ``boundary_sweeps``: red-black Gauss–Seidel sweeps on the cells beside a Dirichlet face only, after
    the pre-smoothing and (in the adjoint order) before the post-smoothing, on the first ``boundary_levels``
    levels (McAdams et al.'s extra boundary smoothing)."""

    smoother: str = "chebyshev"
    omega: float = 2.0 / 3.0
    sweeps: int = 2
    shape: str = "V"
    coarsest: int = 4
    coarsest_sweeps: int = 5
    chebyshev_lower: float = 1.0 / 3.0
    boundary_sweeps: int = 0
    boundary_levels: int = 1

    def __post_init__(self):
        if self.smoother not in SMOOTHERS:
            raise ValueError(f"Cycle.smoother must be one of {SMOOTHERS}, got {self.smoother!r}")
        if self.shape not in SHAPES:
            raise ValueError(f"Cycle.shape must be one of {SHAPES}, got {self.shape!r}")
        if not 0.0 < self.omega < 2.0:
            raise ValueError(f"Cycle.omega must lie in (0, 2), got {self.omega}")
        if self.sweeps < 1 or self.coarsest_sweeps < 1 or self.coarsest < 1 or self.boundary_sweeps < 0:
            raise ValueError(f"Cycle.sweeps, coarsest_sweeps and coarsest must be ≥ 1, got {self}")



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


def hierarchy_shapes(shape, coarsest: int = Cycle.coarsest) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """(shape, coarsened axes) of each coarse level below a fine grid ``shape``, down to at most ``coarsest`` cells
    per axis."""
    out = []
    cur = tuple(shape)
    while max(cur) > coarsest or not out:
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
                x_in: wp.array3d(dtype=wp.float32), x_out: wp.array3d(dtype=wp.float32), omega: float, from_zero: int,
                color: int, boundary: int, clear_b: int):
    """Weighted Jacobi on the level's unknowns (0 elsewhere); ``from_zero`` takes x_in = 0. ``color`` 0 or 1: a
    red-black Gauss–Seidel half sweep in place (x_in is x_out) on the cells with (i + j + k) mod 2 = color; with
    ``from_zero`` the other colour is set to 0. ``boundary``: only the unknowns with a face to a cell that is not
    one (the extra boundary smoothing). ``clear_b``: b = 0 after (the level's last sweep of a cycle: the next
    restriction adds into a zero b; each cell reads only its own b)."""
    i, j, k = wp.tid()
    bi = b[i, j, k]
    if clear_b != 0:
        b[i, j, k] = 0.0
    if kind[i, j, k] != 1:
        x_out[i, j, k] = 0.0
        return
    if color >= 0 and (i + j + k) % 2 != color:
        if from_zero != 0:
            x_out[i, j, k] = 0.0
        return
    if boundary != 0:
        edge = False
        for f in range(6):
            if face_g(gx, gy, gz, wp.vec3i(i, j, k), f) > 0.0 and not is_unknown(kind, across(wp.vec3i(i, j, k), f)):
                edge = True
        if not edge:
            return
    d = diag[i, j, k]
    if from_zero != 0:
        x_out[i, j, k] = omega * bi / d
    else:
        c = wp.vec3i(i, j, k)
        x_out[i, j, k] = x_in[i, j, k] + omega * (bi - dense_apply(kind, gx, gy, gz, x_in, c, d)) / d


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
    """V- (or W-) cycle preconditioner of an :class:`~glaze_core.solvers.stencil.Operator` (the ``prepare``/``apply``
    protocol of ``cg``), shaped by a :class:`Cycle`."""

    def __init__(self, op: Operator, device, alloc=None, cycle: Cycle | None = None):
        """``alloc(shape, dtype, name)`` makes the level-0 work vector and every coarse level's arrays (default:
        arrays of its own; they are all rebuilt at every solve, so a stage may pass its scratch pool's borrow)."""
        alloc = alloc or own_array(device)
        self.op = op
        self.device = device
        self.cycle = cycle or Cycle()
        self.t0 = alloc(op.size, wp.float32, "multigrid.t0")
        self.levels = [Level.allocate(s, c, alloc, i + 1)
                       for i, (s, c) in enumerate(hierarchy_shapes(op.shape, self.cycle.coarsest))]

    def prepare(self) -> None:
        """Coarsen the operator (kinds and face conductances) down the hierarchy, then the diagonals."""
        op, dev = self.op, self.device
        for lv in self.levels:
            for a in (lv.kind, lv.gx, lv.gy, lv.gz, lv.b):  # b: then kept 0 between cycles by each level's last sweep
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

    fuses_dot = True
    """``apply`` can add Σ r·z into the CG's shards itself (in its last sweep), sparing the CG that pass."""

    def apply(self, r: wp.array, z: wp.array, dot=None) -> None:
        """z = M⁻¹ r by one cycle (launches only); ``dot`` (part, row): also Σ r·z into that row of the shards."""
        op = self.op
        ny, nz = op.shape[1], op.shape[2]

        def sweep(x_in, x_out, from_zero, color, omega, last):
            op.sweep(r, x_in, x_out, omega, from_zero, color, dot if last else None)

        def edge(x, pre):
            self._boundary(0, lambda color: op.sweep(r, x, x, 1.0, False, color, None, True), pre)

        x = self._smooth(sweep, z, self.t0, self.cycle.sweeps, True, pre=True)  # from zero: lands in z
        edge(x, True)
        if self.levels:
            first = self.levels[0]  # its b is 0: prepare, then its own last sweep of each cycle, zeroes it
            op.launch(op.k.residual_restrict, *op.diagonal_args, r, x, ny, nz, first.coarsened, first.b)
            self._solve_coarse(0)
            op.launch(op.k.prolong, x, ny, nz, first.coarsened, first.x)
        edge(z, False)
        x = self._smooth(sweep, z, self.t0, self.cycle.sweeps, False, pre=False, mark_last=True)
        if x is not z:
            wp.copy(z, x)

    def _smooth(self, sweep, x, other, count: int, from_zero: bool, pre: bool, smoother: str | None = None,
                mark_last: bool = False):
        """``count`` smoothing sweeps (``sweep(x_in, x_out, from_zero, color, omega, last)``, ``last`` true on the
        last one when ``mark_last``) starting from x (or zero); returns the array holding the result. Jacobi and
        Chebyshev ping-pong between x and ``other`` (Chebyshev's weights in reverse order after the coarse
        correction); red-black Gauss–Seidel works in x, red then black before the coarse correction and black then
        red after it, so that the cycle is symmetric."""
        smoother = smoother or self.cycle.smoother
        if smoother == "rbgs":
            colors = (0, 1) if pre else (1, 0)
            for n in range(count):
                for m, color in enumerate(colors):
                    sweep(x, x, from_zero and n == 0 and m == 0, color, self.cycle.omega,
                          mark_last and n == count - 1 and m == 1)
            return x
        weights = [self.cycle.omega] * count
        if smoother == "chebyshev":
            weights = chebyshev_weights(count, self.cycle.chebyshev_lower, CHEBYSHEV_UPPER)
            if not pre:
                weights = weights[::-1]
        if from_zero and count % 2 == 1:  # from zero, land in x
            x, other = other, x
        for n, omega in enumerate(weights):
            sweep(x, other, from_zero and n == 0, -1, omega, mark_last and n == count - 1)
            x, other = other, x
        return x

    def _boundary(self, depth: int, half_sweep, pre: bool) -> None:
        """The boundary sweeps at level ``depth`` (0: the rows), ``half_sweep(color)`` each half: red then black
        before the coarse correction, black then red after it."""
        if depth < self.cycle.boundary_levels:
            for _ in range(self.cycle.boundary_sweeps):
                for color in ((0, 1) if pre else (1, 0)):
                    half_sweep(color)

    def _dense_sweep(self, lv: Level, x_in, x_out, from_zero: bool, color: int, omega: float,
                     clear_b: bool = False, boundary: bool = False) -> None:
        wp.launch(dense_sweep, dim=lv.shape, inputs=[lv.kind, lv.gx, lv.gy, lv.gz, lv.diag, lv.b, x_in, x_out,
                                                     omega, 1 if from_zero else 0, color, 1 if boundary else 0,
                                                     1 if clear_b else 0], device=self.device)

    def _level_sweeps(self, lv: Level, count: int, from_zero: bool, pre: bool, smoother: str | None = None,
                      clear_b: bool = False) -> None:
        """``count`` sweeps on a dense level, the result in lv.x; ``clear_b``: the last one zeroes b."""
        def sweep(x_in, x_out, zero, color, omega, last):
            self._dense_sweep(lv, x_in, x_out, zero, color, omega, last)

        x = self._smooth(sweep, lv.x, lv.t, count, from_zero, pre, smoother, mark_last=clear_b)
        if x is not lv.x:
            wp.copy(lv.x, x)

    def _solve_coarse(self, n: int) -> None:
        """Approximate solve on coarse level n (b given, result in x): one cycle from zero, or (W-cycle, above the
        coarsest level) a second one from the first's result."""
        twice = self.cycle.shape == "W" and n < len(self.levels) - 1
        self._coarse(n, True, clear_b=not twice)
        if twice:
            self._coarse(n, False, clear_b=True)

    def _coarse(self, n: int, from_zero: bool, clear_b: bool) -> None:
        """One cycle on coarse level n (b given, result in x; from x when not ``from_zero``); ``clear_b``: its last
        sweep zeroes b (the level's last cycle of this visit)."""
        cyc, lv = self.cycle, self.levels[n]
        if n == len(self.levels) - 1:
            rbgs = cyc.smoother == "rbgs"
            self._level_sweeps(lv, cyc.coarsest_sweeps, from_zero, pre=True, smoother="rbgs" if rbgs else "jacobi",
                               clear_b=clear_b and not rbgs)
            if rbgs:  # close the red-black pairs symmetrically (R B ... R B R)
                self._dense_sweep(lv, lv.x, lv.x, False, 0, cyc.omega, clear_b)
            return
        coarse = self.levels[n + 1]

        def edge(color):
            self._dense_sweep(lv, lv.x, lv.x, False, color, 1.0, boundary=True)

        self._level_sweeps(lv, cyc.sweeps, from_zero, pre=True)
        self._boundary(n + 1, edge, True)
        wp.launch(dense_residual_restrict, dim=lv.shape, inputs=[lv.kind, lv.gx, lv.gy, lv.gz, lv.diag, lv.b, lv.x,
                                                                 coarse.coarsened, coarse.b], device=self.device)
        self._solve_coarse(n + 1)
        wp.launch(dense_prolong, dim=lv.shape, inputs=[lv.kind, lv.x, coarse.coarsened, coarse.x], device=self.device)
        self._boundary(n + 1, edge, False)
        self._level_sweeps(lv, cyc.sweeps, False, pre=False, clear_b=clear_b)
