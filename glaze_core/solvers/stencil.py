"""The operator the solvers take: a symmetric 7-point stencil on a list of grid cells.

Unknowns are the cells of a compact list (entry a holds the flat C-order index
``cells[a]`` of its cell; ``slot[cell]`` gives a back for the cells in the list; the live
length ``count[0]`` is on the device). The equation of unknown a at cell c is

    (m + Σ_f |g_af|)·x_a − Σ_{f: g_af > 0} g_af·x_{n(f)} = b_a

with f the six faces of c (order x−, x+, y−, y+, z−, z+), n(f) the cell across f, and
``g[a, f]`` the face conductance:

- g > 0: n(f) is an unknown (it is in the list), coupled with weight g;
- g < 0: n(f) holds the value 0 (a Dirichlet neighbour: free-surface air, a held cell or
  wall), at conductance −g, which enters the diagonal only;
- g = 0: no flux through f (a solid face, an insulated wall).

``m = mass[0] ≥ 0`` is a uniform diagonal term on the device (1 for implicit conduction,
the pure-Neumann regularisation or 0 for the pressure). A row whose diagonal is 0 (no
open face, m = 0) is decoupled and solved as x_a = b_a. With g symmetric (the two cells
of a face give it the same weight) the matrix is symmetric positive (semi-)definite. The
pressure's sub-cell solid weights and conduction's 1/θ boundary weights are both just
values of g, so one solver and one multigrid coarsening serve both.

Arrays (length ``size`` ≥ the largest count): ``g`` (size, 6) float32 [unit of the
equation], ``diag`` (size,) float32 (written by :func:`prepare_diagonal`).
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from .reduce import add_to_shard

MAX_THREADS = 1 << 18
"""Most threads a list kernel is launched with; each loops over list entries with that stride (enough to fill an
H100: 132 SMs × 2048 threads ≈ 2.7e5), so a large list does not launch millions of idle threads per iteration."""


@dataclass
class StencilSystem:
    """The arrays of one operator (see the module docstring); ``shape`` is the grid's (nx, ny, nz)."""

    cells: wp.array
    count: wp.array
    slot: wp.array
    g: wp.array
    mass: wp.array
    diag: wp.array
    shape: tuple[int, int, int]

    @property
    def size(self) -> int:
        return self.g.shape[0]

    @property
    def dim(self) -> int:
        """Launch dim of the list kernels (grid-stride loops)."""
        return max(1, min(self.size, MAX_THREADS))

    @classmethod
    def allocate(cls, cells: wp.array, count: wp.array, slot: wp.array, size: int, shape, device) -> StencilSystem:
        return cls(cells=cells, count=count, slot=slot, g=wp.zeros((size, 6), dtype=wp.float32, device=device),
                   mass=wp.zeros(1, dtype=wp.float32, device=device),
                   diag=wp.zeros(size, dtype=wp.float32, device=device), shape=tuple(shape))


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
def row_apply(g: wp.array2d(dtype=wp.float32), slot: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.float32),
              a: int, flat: int, ny: int, nz: int, diag_a: float) -> float:
    """(A x)_a."""
    s = diag_a * x[a]
    for f in range(6):
        gf = g[a, f]
        if gf > 0.0:
            s -= gf * x[slot[neighbour_flat(flat, f, ny, nz)]]
    return s


@wp.kernel
def prepare_diagonal(count: wp.array(dtype=wp.int32), g: wp.array2d(dtype=wp.float32),
                     mass: wp.array(dtype=wp.float32), diag: wp.array(dtype=wp.float32), stride: int):
    """diag_a = m + Σ_f |g_af|, or 1 for a decoupled row."""
    for a in range(wp.tid(), count[0], stride):
        d = mass[0]
        for f in range(6):
            d += wp.abs(g[a, f])
        if d <= 0.0:
            d = 1.0
        diag[a] = d


@wp.kernel
def residual(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), slot: wp.array(dtype=wp.int32),
             g: wp.array2d(dtype=wp.float32), diag: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.float32),
             b: wp.array(dtype=wp.float32), r: wp.array(dtype=wp.float32), ny: int, nz: int,
             part: wp.array2d(dtype=wp.float64), rr_row: int, bb_row: int, stride: int):
    """r = b − A x, with Σ r² and Σ b² into rows ``rr_row`` and ``bb_row`` of the shards."""
    tid = wp.tid()
    rr = wp.float64(0.0)
    bb = wp.float64(0.0)
    for a in range(tid, count[0], stride):
        ri = b[a] - row_apply(g, slot, x, a, cells[a], ny, nz, diag[a])
        r[a] = ri
        rr += wp.float64(ri) * wp.float64(ri)
        bb += wp.float64(b[a]) * wp.float64(b[a])
    add_to_shard(part, rr_row, tid, rr)
    add_to_shard(part, bb_row, tid, bb)


@wp.kernel
def jacobi_sweep(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), slot: wp.array(dtype=wp.int32),
                 g: wp.array2d(dtype=wp.float32), diag: wp.array(dtype=wp.float32), b: wp.array(dtype=wp.float32),
                 x_in: wp.array(dtype=wp.float32), x_out: wp.array(dtype=wp.float32), omega: float, from_zero: int,
                 ny: int, nz: int, stride: int):
    """One weighted-Jacobi sweep x_out = x_in + ω D⁻¹ (b − A x_in); ``from_zero`` takes x_in = 0 (x_in unread)."""
    for a in range(wp.tid(), count[0], stride):
        if from_zero != 0:
            x_out[a] = omega * b[a] / diag[a]
        else:
            x_out[a] = x_in[a] + omega * (b[a] - row_apply(g, slot, x_in, a, cells[a], ny, nz, diag[a])) / diag[a]


def launch_residual(sys: StencilSystem, x, b, r, part, rr_row: int, bb_row: int, device) -> None:
    wp.launch(residual, dim=sys.dim, inputs=[sys.cells, sys.count, sys.slot, sys.g, sys.diag, x, b, r, sys.shape[1],
                                             sys.shape[2], part, rr_row, bb_row, sys.dim], device=device)


def launch_sweep(sys: StencilSystem, b, x_in, x_out, omega: float, from_zero: bool, device) -> None:
    wp.launch(jacobi_sweep, dim=sys.dim, inputs=[sys.cells, sys.count, sys.slot, sys.g, sys.diag, b, x_in, x_out,
                                                 omega, 1 if from_zero else 0, sys.shape[1], sys.shape[2], sys.dim],
              device=device)


def launch_prepare(sys: StencilSystem, device) -> None:
    wp.launch(prepare_diagonal, dim=sys.dim, inputs=[sys.count, sys.g, sys.mass, sys.diag, sys.dim], device=device)
