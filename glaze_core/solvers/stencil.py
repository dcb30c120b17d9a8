"""The operator the solvers take: a symmetric 7-point stencil on a list of grid cells, matrix-free.

Unknowns are the rows a ∈ [0, count[0]) of a list of grid cells (``count`` on the device).
The equation of row a at cell c is

    (m + Σ_f g_f)·x_a − Σ_{f linked} g_f·x_{n(f)} = b_a

with f the six faces of c (order x−, x+, y−, y+, z−, z+ : f = 2·axis + side), n(f) the cell
across f and g_f ≥ 0 the face's conductance, of one of three sorts:

- *linked*: n(f) is a row too, coupled with weight g_f;
- *Dirichlet*: n(f) holds the value 0 (free-surface air, a held cell or wall); g_f enters
  the diagonal only;
- *none*: no flux through f (a solid face, an insulated wall), g_f = 0.

``m = mass[0] ≥ 0`` is a uniform diagonal term on the device (1 for implicit conduction,
the pure-Neumann regularisation or 0 for the pressure). A row whose diagonal is 0 (no
open face, m = 0) is decoupled and solved as x_a = b_a. With g_f the same from both cells
of a face the matrix is symmetric positive (semi-)definite. The pressure's sub-cell
solid weights and conduction's 1/θ boundary weights are both just values of g, so one
solver and one multigrid coarsening serve both.

An operator is three Warp functions of a ``wp.struct`` of its own arrays, read on the fly
(nothing is assembled, so the solver costs the memory of its vectors only):

- ``cell(op, a) -> int``: the flat C-order cell index of row a;
- ``face(op, a, flat, f) -> vec2``: (g_f, sort) with sort 1 linked, 0 Dirichlet, −1 none;
- ``across(op, flat, f) -> int``: the row of the cell across a linked face f.

:func:`kernels` builds the solver kernels of one operator (a Warp module of its own,
cached). :data:`ROWS` is an operator with explicit rows (``g[a, f]`` > 0 linked, < 0
Dirichlet, 0 none), used by the tests against a sparse direct solve.
"""

# (no ``from __future__ import annotations``: Warp reads the factory kernels' annotations, which name a local struct)

from dataclasses import dataclass
from types import SimpleNamespace

import warp as wp

from . import transfer
from .reduce import add_to_shard

MAX_THREADS = 1 << 18
"""Most threads a list kernel is launched with; each loops over list entries with that stride (enough to fill an
H100: 132 SMs × 2048 threads ≈ 2.7e5), so a large list does not launch millions of idle threads per iteration."""


def own_array(device):
    """The solvers' default ``alloc(shape, dtype, name)``: a zeroed array of the solver's own."""
    return lambda shape, dtype, name="": wp.zeros(shape, dtype=dtype, device=device)


@dataclass(frozen=True)
class OperatorFuncs:
    """The Warp functions of one operator kind (see the module docstring) and the struct type they read."""

    data: object
    cell: object
    face: object
    across: object


@wp.func
def cell_stride(axis: int, ny: int, nz: int) -> int:
    """Flat-index step of one cell along ``axis`` (C order)."""
    if axis == 0:
        return ny * nz
    if axis == 1:
        return nz
    return 1


@wp.func
def neighbour_flat(flat: int, f: int, ny: int, nz: int) -> int:
    """Flat index of the cell across face f (= 2·axis + side) of cell ``flat``."""
    return flat + (2 * (f % 2) - 1) * cell_stride(f // 2, ny, nz)


@wp.func
def cell_of_flat(flat: int, ny: int, nz: int) -> wp.vec3i:
    """(i, j, k) of the C-order flat cell index."""
    return wp.vec3i(flat // (ny * nz), (flat // nz) % ny, flat % nz)


_KERNELS: dict[OperatorFuncs, SimpleNamespace] = {}


def kernels(fn: OperatorFuncs) -> SimpleNamespace:
    """The list kernels of an operator kind (built once per kind, in a module of their own)."""
    if fn in _KERNELS:
        return _KERNELS[fn]
    Data, cell, face, across = fn.data, fn.cell, fn.face, fn.across
    module = f"glaze_solver_{Data.key}_{face.key}"  # one Warp module per operator kind (one compile), stable name

    @wp.func(module=module)
    def row_apply_stored(op: Data, x: wp.array(dtype=wp.float32), a: int, flat: int, diag_a: float) -> float:
        s = diag_a * x[a]
        for f in range(6):
            gs = face(op, a, flat, f)
            if gs[1] > 0.0:
                s -= gs[0] * x[across(op, flat, f)]
        return s

    @wp.func(module=module)
    def row_apply(op: Data, x: wp.array(dtype=wp.float32), a: int, flat: int, diag: wp.array(dtype=wp.float32),
                  mass: wp.array(dtype=wp.float32), stored: int) -> wp.vec2:
        """((A x)_a, diag_a): the diagonal from ``diag`` when ``stored``, else from the same faces (m + Σ g over the
        linked and Dirichlet faces, 1 for a decoupled row), so no diagonal vector is needed."""
        if stored != 0:
            return wp.vec2(row_apply_stored(op, x, a, flat, diag[a]), diag[a])
        d = mass[0]
        s = float(0.0)
        for f in range(6):
            gs = face(op, a, flat, f)
            if gs[1] >= 0.0:
                d += gs[0]
            if gs[1] > 0.0:
                s -= gs[0] * x[across(op, flat, f)]
        if d <= 0.0:
            d = 1.0
        return wp.vec2(d * x[a] + s, d)

    @wp.func(module=module)
    def row_diagonal(op: Data, a: int, flat: int, mass: wp.array(dtype=wp.float32)) -> float:
        """diag_a = m + Σ_f g_f (linked and Dirichlet faces), or 1 for a decoupled row."""
        d = mass[0]
        for f in range(6):
            gs = face(op, a, flat, f)
            if gs[1] >= 0.0:
                d += gs[0]
        if d <= 0.0:
            d = 1.0
        return d

    @wp.kernel(module=module)
    def prepare_diagonal(op: Data, count: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32),
                         diag: wp.array(dtype=wp.float32), stride: int):
        """The stored diagonal (``row_diagonal`` of every row)."""
        for a in range(wp.tid(), count[0], stride):
            diag[a] = row_diagonal(op, a, cell(op, a), mass)

    @wp.kernel(module=module)
    def residual(op: Data, count: wp.array(dtype=wp.int32), diag: wp.array(dtype=wp.float32),
                 mass: wp.array(dtype=wp.float32), stored: int, x: wp.array(dtype=wp.float32),
                 b: wp.array(dtype=wp.float32), r: wp.array(dtype=wp.float32), part: wp.array2d(dtype=wp.float64),
                 rr_row: int, bb_row: int, stride: int):
        """r = b − A x, with Σ r² and Σ b² into rows ``rr_row`` and ``bb_row`` of the shards."""
        tid = wp.tid()
        rr = wp.float64(0.0)
        bb = wp.float64(0.0)
        for a in range(tid, count[0], stride):
            ri = b[a] - row_apply(op, x, a, cell(op, a), diag, mass, stored)[0]
            r[a] = ri
            rr += wp.float64(ri) * wp.float64(ri)
            bb += wp.float64(b[a]) * wp.float64(b[a])
        add_to_shard(part, rr_row, tid, rr)
        add_to_shard(part, bb_row, tid, bb)

    @wp.kernel(module=module)
    def apply_dot(op: Data, count: wp.array(dtype=wp.int32), diag: wp.array(dtype=wp.float32),
                  mass: wp.array(dtype=wp.float32), stored: int, p: wp.array(dtype=wp.float32),
                  Ap: wp.array(dtype=wp.float32), part: wp.array2d(dtype=wp.float64), row: int, stride: int):
        """Ap = A p, Σ p·Ap into ``row``."""
        tid = wp.tid()
        pap = wp.float64(0.0)
        for a in range(tid, count[0], stride):
            s = row_apply(op, p, a, cell(op, a), diag, mass, stored)[0]
            Ap[a] = s
            pap += wp.float64(p[a]) * wp.float64(s)
        add_to_shard(part, row, tid, pap)

    @wp.kernel(module=module)
    def sweep(op: Data, count: wp.array(dtype=wp.int32), diag: wp.array(dtype=wp.float32),
              mass: wp.array(dtype=wp.float32), stored: int, b: wp.array(dtype=wp.float32),
              x_in: wp.array(dtype=wp.float32), x_out: wp.array(dtype=wp.float32), omega: float, from_zero: int,
              ny: int, nz: int, color: int, boundary: int, part: wp.array2d(dtype=wp.float64), dot_row: int,
              stride: int):
        """One weighted-Jacobi sweep x_out = x_in + ω D⁻¹ (b − A x_in); ``from_zero`` takes x_in = 0 (read only for
        the diagonal when it is not stored: A·0 is 0 either way). ``color`` 0 or 1: a red-black Gauss–Seidel half
        sweep instead, in place (x_in is x_out), on the rows whose cell has (i + j + k) mod 2 = color (their
        neighbours are all of the other colour, so no row reads one being written); with ``from_zero`` the other
        colour's rows are set to 0. ``boundary``: only the rows with a Dirichlet face are updated (the multigrid's
        extra boundary smoothing, in place). ``dot_row`` ≥ 0: also Σ b·x_out into that row of the shards (the CG's
        r·z when this is the preconditioner's last sweep)."""
        tid = wp.tid()
        dot = wp.float64(0.0)
        for a in range(tid, count[0], stride):
            update = True
            if color >= 0:
                c = cell_of_flat(cell(op, a), ny, nz)
                if (c[0] + c[1] + c[2]) % 2 != color:
                    update = False
                    if from_zero != 0:
                        x_out[a] = 0.0
            if update and boundary != 0:
                update = False
                for f in range(6):
                    gs = face(op, a, cell(op, a), f)
                    if gs[1] == 0.0 and gs[0] > 0.0:
                        update = True
            if update:
                if from_zero != 0:
                    d = float(0.0)
                    if stored != 0:
                        d = diag[a]
                    else:
                        d = row_diagonal(op, a, cell(op, a), mass)
                    x_out[a] = omega * b[a] / d
                else:
                    ad = row_apply(op, x_in, a, cell(op, a), diag, mass, stored)
                    x_out[a] = x_in[a] + omega * (b[a] - ad[0]) / ad[1]
            if dot_row >= 0:
                dot += wp.float64(b[a]) * wp.float64(x_out[a])
        if dot_row >= 0:
            add_to_shard(part, dot_row, tid, dot)

    @wp.kernel(module=module)
    def coarsen(op: Data, count: wp.array(dtype=wp.int32), fine_shape: wp.vec3i, coarsened: wp.vec3i,
                kind_c: wp.array3d(dtype=wp.int32), gxc: wp.array3d(dtype=wp.float32),
                gyc: wp.array3d(dtype=wp.float32), gzc: wp.array3d(dtype=wp.float32), stride: int):
        """Mark the coarse unknowns and add each face once (a linked face from its high cell) to the coarse level."""
        for a in range(wp.tid(), count[0], stride):
            flat = cell(op, a)
            c = cell_of_flat(flat, fine_shape[1], fine_shape[2])
            transfer.mark_parent(kind_c, c, coarsened, 1)
            for f in range(6):
                gs = face(op, a, flat, f)
                if gs[0] > 0.0 and (gs[1] == 0.0 or (gs[1] > 0.0 and f % 2 == 0)):
                    transfer.coarsen_face(c, f, gs[0], fine_shape, coarsened, gxc, gyc, gzc)
                if gs[0] > 0.0 and gs[1] == 0.0:
                    n = c
                    n[f // 2] = n[f // 2] + 2 * (f % 2) - 1
                    if transfer.same_parent(c, n, coarsened):  # a Dirichlet child in the same coarse cell
                        transfer.mark_parent(kind_c, c, coarsened, 2)

    @wp.kernel(module=module)
    def residual_restrict(op: Data, count: wp.array(dtype=wp.int32), diag: wp.array(dtype=wp.float32),
                          mass: wp.array(dtype=wp.float32), stored: int, b: wp.array(dtype=wp.float32),
                          x: wp.array(dtype=wp.float32), ny: int, nz: int, coarsened: wp.vec3i,
                          bc: wp.array3d(dtype=wp.float32), stride: int):
        """bc += R (b − A x)."""
        for a in range(wp.tid(), count[0], stride):
            flat = cell(op, a)
            res = b[a] - row_apply(op, x, a, flat, diag, mass, stored)[0]
            if res != 0.0:
                transfer.scatter_restrict(bc, cell_of_flat(flat, ny, nz), coarsened, res)

    @wp.kernel(module=module)
    def prolong(op: Data, count: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.float32), ny: int, nz: int,
                coarsened: wp.vec3i, xc: wp.array3d(dtype=wp.float32), stride: int):
        """x += P x_c."""
        for a in range(wp.tid(), count[0], stride):
            x[a] = x[a] + transfer.gather_prolong(xc, cell_of_flat(cell(op, a), ny, nz), coarsened)

    k = SimpleNamespace(prepare_diagonal=prepare_diagonal, residual=residual, apply_dot=apply_dot, sweep=sweep,
                        coarsen=coarsen, residual_restrict=residual_restrict, prolong=prolong)
    _KERNELS[fn] = k
    return k


class Operator:
    """One operator instance: its struct value ``data`` and functions ``fn``, the live row count (device), the
    row capacity ``size`` and the grid ``shape``; it owns ``mass`` (1 float) and ``diag`` (size floats, recomputed by
    every ``prepare``; ``alloc(shape, dtype, name)`` makes it: default an array of its own, a stage's scratch pool's
    borrow where the operator is prepared at every step; ``diagonal = False``: none, as ``drop_diagonal``)."""

    def __init__(self, fn: "OperatorFuncs", data, count: wp.array, size: int, shape, device, alloc=None,
                 diagonal: bool = True):
        self.fn = fn
        self.data = data
        self.count = count
        self.size = max(1, int(size))
        self.shape = tuple(shape)
        self.device = device
        self.mass = wp.zeros(1, dtype=wp.float32, device=device)
        self._no_part = wp.zeros((1, 1), dtype=wp.float64, device=device)  # the shards of a sweep without a dot
        self.stored = 1  # the diagonal is a vector (Jacobi needs it); ``drop_diagonal`` computes it on the fly
        if diagonal:
            self.diag = (alloc or own_array(device))(self.size, wp.float32, "operator.diag")
        else:  # the caller's preconditioner will not need it (multigrid): never allocated
            self.drop_diagonal()
        self.k = kernels(fn)

    def drop_diagonal(self) -> None:
        """Compute the diagonal inside the kernels from the faces they read anyway, instead of storing it (4 B
        per row less; for preconditioners that do not divide by it outside the stencil kernels: multigrid)."""
        self.stored = 0
        self.diag = wp.zeros(1, dtype=wp.float32, device=self.device)

    @property
    def diagonal_args(self) -> tuple:
        """(diag, mass, stored): what the stencil kernels take for the diagonal."""
        return self.diag, self.mass, self.stored

    @property
    def dim(self) -> int:
        """Launch dim of the list kernels (grid-stride loops)."""
        return max(1, min(self.size, MAX_THREADS))

    def launch(self, kernel, *args) -> None:
        """Launch one of this operator's list kernels: (data, count, *args, stride)."""
        wp.launch(kernel, dim=self.dim, inputs=[self.data, self.count, *args, self.dim], device=self.device)

    def prepare(self) -> None:
        if self.stored:
            self.launch(self.k.prepare_diagonal, self.mass, self.diag)

    def residual(self, x, b, r, part, rr_row: int, bb_row: int) -> None:
        self.launch(self.k.residual, *self.diagonal_args, x, b, r, part, rr_row, bb_row)

    def sweep(self, b, x_in, x_out, omega: float, from_zero: bool, color: int = -1, dot=None,
              boundary: bool = False) -> None:
        """A weighted-Jacobi sweep (``color`` −1) or an in-place red-black half sweep (``color`` 0 or 1; with
        ``boundary`` on the rows with a Dirichlet face only); ``dot`` (part, row): also Σ b·x_out into that row of
        the shards ``part``."""
        part, row = dot if dot is not None else (self._no_part, -1)
        self.launch(self.k.sweep, *self.diagonal_args, b, x_in, x_out, omega, 1 if from_zero else 0, self.shape[1],
                    self.shape[2], color, 1 if boundary else 0, part, row)


# ----------------------------------------------------------------------------- explicit rows


@wp.struct
class Rows:
    """Explicit rows: ``g[a, f]`` > 0 linked, < 0 Dirichlet (conductance −g), 0 none; ``slot[flat]`` the row of a
    listed cell; ny, nz of the grid."""

    cells: wp.array(dtype=wp.int32)
    slot: wp.array(dtype=wp.int32)
    g: wp.array2d(dtype=wp.float32)
    ny: int
    nz: int


@wp.func
def rows_cell(op: Rows, a: int) -> int:
    return op.cells[a]


@wp.func
def rows_face(op: Rows, a: int, flat: int, f: int) -> wp.vec2:
    gf = op.g[a, f]
    if gf > 0.0:
        return wp.vec2(gf, 1.0)
    if gf < 0.0:
        return wp.vec2(-gf, 0.0)
    return wp.vec2(0.0, -1.0)


@wp.func
def rows_across(op: Rows, flat: int, f: int) -> int:
    return op.slot[neighbour_flat(flat, f, op.ny, op.nz)]


ROWS = OperatorFuncs(Rows, rows_cell, rows_face, rows_across)


def rows_operator(cells: wp.array, count: wp.array, slot: wp.array, g: wp.array, shape, device) -> Operator:
    """An :class:`Operator` of explicit rows ``g`` (size, 6) on the cells ``cells`` (see :class:`Rows`)."""
    d = Rows()
    d.cells, d.slot, d.g, d.ny, d.nz = cells, slot, g, int(shape[1]), int(shape[2])
    return Operator(ROWS, d, count, g.shape[0], shape, device)
