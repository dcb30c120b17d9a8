"""Active tiles: the part of the grid near particles, kept on the device, so P2G's grid work follows the liquid.

The grid is split into tiles of ``TILE``³ = 512 cells (the last tile of an axis may be cut by the
grid's edge). Every substep P2G marks the tiles within ``HALO`` cells of each particle that is on
the grid (liquid not in flight, and the fixed ICE/SOLID particles), and works on the union S of
this substep's marked tiles and the last substep's: it clears, classifies and normalises only the
cells and faces of S and gathers the liquid cells of S. Every write of P2G lands in S, and the
stages after it write only at liquid cells and their faces (inside the marked tiles), so outside
S the grid keeps the state P2G left there when it last worked on it — the state of an empty
region (air, no mass, velocity 0, closed-wall and solid faces marked) — and is not touched.
A tile leaves S one substep after its last particle has left it, being cleared and normalised
as empty on the way.

The tile list is built by a prefix sum over the tile flags (``wp.utils.array_scan``: cells/512
entries); the liquid list by counting the liquid cells of each z-row of 8 cells in S, a serial
scan of a tile's 64 rows by one thread, a prefix sum over the tiles and a gather per row, so the
list is deterministic: tiles in increasing index, then the tile's cells in C order. No host
read-back: the counts stay on the device and the kernels loop over them with a grid stride.

Cost per substep: one pass over the particles (the marks), three over the tile flags, and the
P2G passes over the cells of S — nothing over the rest of the box.
"""

from __future__ import annotations

import math

import warp as wp

from . import common
from .common import axis_step

TILE = wp.constant(8)
"""Cells per tile edge (8: a tile's z-row of float32 is one 32-byte memory sector)."""
TILE_CELLS = wp.constant(512)
TILE_ROWS = wp.constant(64)
CPU_THREADS = 1024
"""Launch dim of the tile kernels on the CPU. Warp's CPU backend runs the threads one after another, so threads
beyond the work only add idle calls: with the GPU's 2^18, P2G of the same 21,952-particle cube took 3.9, 6.4 and
9.7 ms at 32³, 64³ and 128³ cells, with 4,096 threads 4.8, 4.0 and 4.1 ms (CPU, single runs)."""
HALO = wp.constant(2)
"""Cells around a particle's cell that P2G's work reaches: the trilinear stencil of the faces (±1), the level
set's scatter (−1…+2) and the faces a liquid cell's neighbours own."""


@wp.func
def tile_index(c: wp.vec3i, tshape: wp.vec3i) -> int:
    return ((c[0] // TILE) * tshape[1] + c[1] // TILE) * tshape[2] + c[2] // TILE


@wp.func
def tile_origin(t: int, tshape: wp.vec3i) -> wp.vec3i:
    """First cell of tile t (C order over the tile grid)."""
    return wp.vec3i(t // (tshape[1] * tshape[2]), (t // tshape[2]) % tshape[1], t % tshape[2]) * TILE


@wp.func
def tile_cell(tiles: wp.array(dtype=wp.int32), a: int, tshape: wp.vec3i) -> wp.vec3i:
    """Cell of entry a of the list of the tiles' cells (512 per listed tile, C order in the tile); it may lie
    beyond the grid's edge (``inside``)."""
    l = a % TILE_CELLS
    return tile_origin(tiles[a // TILE_CELLS], tshape) + wp.vec3i(l // 64, (l // 8) % 8, l % 8)


@wp.func
def tile_row(tiles: wp.array(dtype=wp.int32), a: int, tshape: wp.vec3i) -> wp.vec3i:
    """First cell of row a of the listed tiles (64 z-rows of 8 cells per tile)."""
    r = a % TILE_ROWS
    return tile_origin(tiles[a // TILE_ROWS], tshape) + wp.vec3i(r // 8, r % 8, 0)


@wp.func
def inside(c: wp.vec3i, n: wp.vec3i) -> bool:
    return c[0] < n[0] and c[1] < n[1] and c[2] < n[2]


@wp.func
def owns_face(c: wp.vec3i, n: wp.vec3i, axis: int, e: int) -> bool:
    """Cell c owns its low face of ``axis`` (e = 0), and its high face (e = 1) when it is the last cell of the
    axis (the domain wall's face)."""
    return e == 0 or c[axis] == n[axis] - 1


@wp.func
def face_of(c: wp.vec3i, axis: int, e: int) -> wp.vec3i:
    return c + axis_step(axis, e)


@wp.func
def mark_around(c: wp.vec3i, n: wp.vec3i, tshape: wp.vec3i, mark: wp.array(dtype=wp.int32)):
    """Mark the tiles of the cells within HALO of cell c (at most 2 per axis)."""
    lo = wp.vec3i(wp.max(c[0] - HALO, 0), wp.max(c[1] - HALO, 0), wp.max(c[2] - HALO, 0))
    hi = wp.vec3i(wp.min(c[0] + HALO, n[0] - 1), wp.min(c[1] + HALO, n[1] - 1), wp.min(c[2] + HALO, n[2] - 1))
    for tx in range(lo[0] // TILE, hi[0] // TILE + 1):
        for ty in range(lo[1] // TILE, hi[1] // TILE + 1):
            for tz in range(lo[2] // TILE, hi[2] // TILE + 1):
                mark[(tx * tshape[1] + ty) * tshape[2] + tz] = 1


@wp.kernel
def roll_tiles(mark: wp.array(dtype=wp.int32), last: wp.array(dtype=wp.int32), work: wp.array(dtype=wp.int32)):
    """S = this substep's marks ∪ the last substep's; keep this substep's for the next, clear the marks."""
    t = wp.tid()
    m = mark[t]
    w = int(0)
    if m != 0 or last[t] != 0:
        w = 1
    work[t] = w
    last[t] = m
    mark[t] = 0


@wp.kernel
def gather_tiles(work: wp.array(dtype=wp.int32), slot: wp.array(dtype=wp.int32), tiles: wp.array(dtype=wp.int32),
                 count: wp.array(dtype=wp.int32), last_tile: int):
    t = wp.tid()
    if work[t] != 0:
        tiles[slot[t]] = t
    if t == last_tile:
        count[0] = slot[t] + work[t]


@wp.kernel
def scan_tile_rows(count: wp.array(dtype=wp.int32), rows: wp.array(dtype=wp.int32),
                   tile_total: wp.array(dtype=wp.int32)):
    """Per listed tile: its rows' liquid counts → their exclusive offsets in the tile (in place), and the tile's
    total (0 for the slots past the list)."""
    s = wp.tid()
    total = int(0)
    if s < count[0]:
        for r in range(TILE_ROWS):
            n = rows[s * TILE_ROWS + r]
            rows[s * TILE_ROWS + r] = total
            total += n
    tile_total[s] = total


@wp.kernel
def set_liquid_count(count: wp.array(dtype=wp.int32), tile_total: wp.array(dtype=wp.int32),
                     tile_base: wp.array(dtype=wp.int32), liquid: wp.array(dtype=wp.int32)):
    n = count[0]
    c = int(0)
    if n > 0:
        c = tile_base[n - 1] + tile_total[n - 1]
    liquid[0] = c


class ActiveTiles:
    """The tile flags and lists of one grid (allocated once; every method launches kernels only).

    ``mark`` is set by the caller's particle pass (``mark_around``); ``update()`` then builds the list
    ``tiles[0:count[0]]`` of S. At the start every tile counts as marked by a "last substep", so the first
    substep works on the whole grid (whatever the initial state holds)."""

    def __init__(self, shape, device):
        self.device = device
        self.n = wp.vec3i(*shape)
        self.tshape = wp.vec3i(*(math.ceil(s / int(TILE)) for s in shape))
        t = int(self.tshape[0] * self.tshape[1] * self.tshape[2])
        self.size = t
        self.mark = wp.zeros(t, dtype=wp.int32, device=device)
        self.last = wp.full(t, 1, dtype=wp.int32, device=device)
        self.work = wp.zeros(t, dtype=wp.int32, device=device)
        self.slot = wp.zeros(t, dtype=wp.int32, device=device)
        self.tiles = wp.zeros(t, dtype=wp.int32, device=device)
        self.count = wp.zeros(1, dtype=wp.int32, device=device)
        self.rows = wp.zeros(t * int(TILE_ROWS), dtype=wp.int32, device=device)
        self.tile_total = wp.zeros(t, dtype=wp.int32, device=device)
        self.tile_base = wp.zeros(t, dtype=wp.int32, device=device)
        most = common.MAX_LIST_THREADS if wp.get_device(device).is_cuda else CPU_THREADS
        self.cell_dim = min(t * int(TILE_CELLS), most)
        self.row_dim = min(t * int(TILE_ROWS), most)

    def update(self) -> None:
        """S from the marks: the list of its tiles and their count."""
        wp.launch(roll_tiles, dim=self.size, inputs=[self.mark, self.last, self.work], device=self.device)
        wp.utils.array_scan(self.work, self.slot, inclusive=False)
        wp.launch(gather_tiles, dim=self.size, inputs=[self.work, self.slot, self.tiles, self.count, self.size - 1],
                  device=self.device)

    def cells(self, kernel, *args) -> None:
        """Launch ``kernel(tiles, count, tshape, n, *args, stride)`` over the cells of S (grid stride)."""
        wp.launch(kernel, dim=self.cell_dim, inputs=[self.tiles, self.count, self.tshape, self.n, *args,
                                                     self.cell_dim], device=self.device)

    def rows_of(self, kernel, *args) -> None:
        """Launch ``kernel(tiles, count, tshape, n, *args, stride)`` over the z-rows of S (grid stride)."""
        wp.launch(kernel, dim=self.row_dim, inputs=[self.tiles, self.count, self.tshape, self.n, *args,
                                                    self.row_dim], device=self.device)

    def scan_rows(self, liquid: wp.array) -> None:
        """After ``rows`` holds each row's liquid count: row offsets, tile bases and the liquid count."""
        wp.launch(scan_tile_rows, dim=self.size, inputs=[self.count, self.rows, self.tile_total], device=self.device)
        wp.utils.array_scan(self.tile_total, self.tile_base, inclusive=False)
        wp.launch(set_liquid_count, dim=1, inputs=[self.count, self.tile_total, self.tile_base, liquid],
                  device=self.device)
