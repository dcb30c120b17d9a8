"""Active tiles: the part of a grid where work is needed, kept on the device, so grid work follows it.

The grid is split into tiles of ``TILE``³ = 512 cells (the last tile of an axis may be cut by the
grid's edge). A stage marks tiles (``mark``: plain stores of 1 from its kernels, e.g.
``mark_around`` a particle's cell), and ``ActiveTiles.update`` makes the list of the active set
S: the marked tiles, optionally grown by ``dilate`` tiles on every side, and optionally joined
with the last update's marks (``keep_last``: a stage that must revisit what it wrote last time,
as P2G clears and re-normalises the tiles its particles left). Kernels then run over the cells
(``cells``) or the z-rows of 8 cells (``rows_of``) of S with a grid stride; ``scan_rows`` turns
per-row counts into a deterministic compact list (tiles in increasing index, then C order in a
tile: a serial scan of a tile's 64 rows by one thread and a prefix sum over the tiles), and
``gather`` / ``list_cells`` write the cells of S that a stage's ``@wp.func`` selects into that
list (the one row walk: P2G's liquid cells and conduction's free cells are both this list).

Users: P2G (``glaze_flip.p2g``: the clears, normalisation, classification and liquid list near
the particles) and implicit conduction (``glaze_thermal.conduction``: the rows where the
temperature can change). Cost per update: three passes over the tile flags (cells/512 entries);
no host read-back: the counts stay on the device.
"""

import math

import warp as wp

MAX_THREADS = 1 << 18
"""Launch dim of the tile kernels on CUDA (grid-stride loops beyond it; as the list kernels of the solvers)."""

TILE = wp.constant(8)
"""Cells per tile edge (8: a tile's z-row of float32 is one 32-byte memory sector)."""
TILE_CELLS = wp.constant(512)
TILE_ROWS = wp.constant(64)
CPU_THREADS = 1024
"""Launch dim of the tile kernels on the CPU. Warp's CPU backend runs the threads one after another, so threads
beyond the work only add idle calls: with the GPU's 2^18, P2G of the same 21,952-particle cube took 3.9, 6.4 and
9.7 ms at 32³, 64³ and 128³ cells, with 4,096 threads 4.8, 4.0 and 4.1 ms (CPU, single runs)."""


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
    f = c
    f[axis] = f[axis] + e
    return f


@wp.func
def mark_around(c: wp.vec3i, halo: int, n: wp.vec3i, tshape: wp.vec3i, mark: wp.array(dtype=wp.int32)):
    """Mark the tiles of the cells within ``halo`` ≤ TILE of cell c (at most 2 per axis)."""
    lo = wp.vec3i(wp.max(c[0] - halo, 0), wp.max(c[1] - halo, 0), wp.max(c[2] - halo, 0))
    hi = wp.vec3i(wp.min(c[0] + halo, n[0] - 1), wp.min(c[1] + halo, n[1] - 1), wp.min(c[2] + halo, n[2] - 1))
    for tx in range(lo[0] // TILE, hi[0] // TILE + 1):
        for ty in range(lo[1] // TILE, hi[1] // TILE + 1):
            for tz in range(lo[2] // TILE, hi[2] // TILE + 1):
                mark[(tx * tshape[1] + ty) * tshape[2] + tz] = 1


@wp.kernel
def roll_tiles(mark: wp.array(dtype=wp.int32), last: wp.array(dtype=wp.int32), work: wp.array(dtype=wp.int32),
               tshape: wp.vec3i, dilate: int, keep_last: int):
    """S = the marks grown by ``dilate`` tiles (∪ the last update's marks with ``keep_last``); keep the marks for
    the next update."""
    t = wp.tid()
    tz = t % tshape[2]
    ty = (t // tshape[2]) % tshape[1]
    tx = t // (tshape[1] * tshape[2])
    w = int(0)
    if keep_last != 0 and last[t] != 0:
        w = 1
    for a in range(wp.max(tx - dilate, 0), wp.min(tx + dilate, tshape[0] - 1) + 1):
        for b in range(wp.max(ty - dilate, 0), wp.min(ty + dilate, tshape[1] - 1) + 1):
            for c in range(wp.max(tz - dilate, 0), wp.min(tz + dilate, tshape[2] - 1) + 1):
                if mark[(a * tshape[1] + b) * tshape[2] + c] != 0:
                    w = 1
    work[t] = w


@wp.kernel
def keep_marks(mark: wp.array(dtype=wp.int32), last: wp.array(dtype=wp.int32)):
    t = wp.tid()
    last[t] = mark[t]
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
    """Per listed tile: its rows' counts → their exclusive offsets in the tile (in place), and the tile's total
    (0 for the slots past the list)."""
    s = wp.tid()
    total = int(0)
    if s < count[0]:
        for r in range(TILE_ROWS):
            n = rows[s * TILE_ROWS + r]
            rows[s * TILE_ROWS + r] = total
            total += n
    tile_total[s] = total


@wp.kernel
def set_total(count: wp.array(dtype=wp.int32), tile_total: wp.array(dtype=wp.int32),
              tile_base: wp.array(dtype=wp.int32), total: wp.array(dtype=wp.int32)):
    n = count[0]
    c = int(0)
    if n > 0:
        c = tile_base[n - 1] + tile_total[n - 1]
    total[0] = c


_ROW_KERNELS: dict = {}


def row_kernels(selected, dtype):
    """(count, gather) kernels over the z-rows of S for the cells where ``selected(field, i, j, k) -> bool``
    holds, ``field`` a ``wp.array3d(dtype=dtype)`` of the grid's shape (built once per function and dtype).

    count: ``rows[a]`` = the selected cells of row a. gather (after ``scan_rows``): each selected cell's flat
    index ``(i·ny + j)·nz + k`` into ``cells`` at tile base + row offset + its place in the row, and that place
    into ``slot[flat]``; the list is in tile order, then C order in a tile, the same on every device."""
    key = (selected, dtype)
    if key in _ROW_KERNELS:
        return _ROW_KERNELS[key]

    @wp.kernel(module="unique")
    def count_rows(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i,
                   n: wp.vec3i, field: wp.array3d(dtype=dtype), rows: wp.array(dtype=wp.int32), stride: int):
        for a in range(wp.tid(), count[0] * TILE_ROWS, stride):
            c0 = tile_row(tiles, a, tshape)
            m = int(0)
            if c0[0] < n[0] and c0[1] < n[1]:
                for dz in range(wp.min(TILE, n[2] - c0[2])):
                    if selected(field, c0[0], c0[1], c0[2] + dz):
                        m += 1
            rows[a] = m

    @wp.kernel(module="unique")
    def gather_rows(tiles: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), tshape: wp.vec3i,
                    n: wp.vec3i, field: wp.array3d(dtype=dtype), rows: wp.array(dtype=wp.int32),
                    tile_base: wp.array(dtype=wp.int32), cells: wp.array(dtype=wp.int32),
                    slot: wp.array(dtype=wp.int32), stride: int):
        for a in range(wp.tid(), count[0] * TILE_ROWS, stride):
            c0 = tile_row(tiles, a, tshape)
            if c0[0] < n[0] and c0[1] < n[1]:
                at = tile_base[a // TILE_ROWS] + rows[a]
                for dz in range(wp.min(TILE, n[2] - c0[2])):
                    k = c0[2] + dz
                    if selected(field, c0[0], c0[1], k):
                        flat = (c0[0] * n[1] + c0[1]) * n[2] + k
                        cells[at] = flat
                        slot[flat] = at
                        at += 1

    _ROW_KERNELS[key] = (count_rows, gather_rows)
    return _ROW_KERNELS[key]


class ActiveTiles:
    """The tile flags and lists of one grid (allocated once; every method launches kernels only).

    ``mark`` is set by the caller's kernels; ``update()`` then builds the list ``tiles[0:count[0]]`` of S and
    clears the marks. Until the first update the list holds every tile, and the first update with ``keep_last``
    counts every tile as marked last time, so a stage's first pass covers the whole grid (whatever the initial
    state holds)."""

    def __init__(self, shape, device, dilate: int = 0, keep_last: bool = True):
        self.device = device
        self.dilate = int(dilate)
        self.keep_last = int(keep_last)
        self.n = wp.vec3i(*shape)
        self.tshape = wp.vec3i(*(math.ceil(s / int(TILE)) for s in shape))
        t = int(self.tshape[0] * self.tshape[1] * self.tshape[2])
        self.size = t
        self.mark = wp.zeros(t, dtype=wp.int32, device=device)
        self.last = wp.full(t, 1, dtype=wp.int32, device=device)
        self.work = wp.zeros(t, dtype=wp.int32, device=device)
        self.slot = wp.zeros(t, dtype=wp.int32, device=device)
        self.tiles = wp.array(list(range(t)), dtype=wp.int32, device=device)
        self.count = wp.full(1, t, dtype=wp.int32, device=device)
        self.rows = wp.zeros(t * int(TILE_ROWS), dtype=wp.int32, device=device)
        self.tile_total = wp.zeros(t, dtype=wp.int32, device=device)
        self.tile_base = wp.zeros(t, dtype=wp.int32, device=device)
        most = MAX_THREADS if wp.get_device(device).is_cuda else CPU_THREADS
        self.cell_dim = min(t * int(TILE_CELLS), most)
        self.row_dim = min(t * int(TILE_ROWS), most)

    def update(self) -> None:
        """S from the marks: the list of its tiles and their count."""
        wp.launch(roll_tiles, dim=self.size, inputs=[self.mark, self.last, self.work, self.tshape, self.dilate,
                                                     self.keep_last], device=self.device)
        wp.launch(keep_marks, dim=self.size, inputs=[self.mark, self.last], device=self.device)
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

    def scan_rows(self, total: wp.array) -> None:
        """After ``rows`` holds a count per row of S: the rows' offsets, the tiles' bases (``tile_base``) and the
        total into ``total[0]``."""
        wp.launch(scan_tile_rows, dim=self.size, inputs=[self.count, self.rows, self.tile_total], device=self.device)
        wp.utils.array_scan(self.tile_total, self.tile_base, inclusive=False)
        wp.launch(set_total, dim=1, inputs=[self.count, self.tile_total, self.tile_base, total],
                  device=self.device)

    def gather(self, selected, field: wp.array, cells: wp.array, slot: wp.array) -> None:
        """After ``rows`` holds each row's count of the cells ``selected`` picks (``row_kernels``) and
        ``scan_rows`` ran: their flat indices into ``cells[0:total]``, their places into ``slot``."""
        self.rows_of(row_kernels(selected, field.dtype)[1], field, self.rows, self.tile_base, cells, slot)

    def list_cells(self, selected, field: wp.array, total: wp.array, cells: wp.array, slot: wp.array) -> None:
        """The cells of S that ``selected(field, i, j, k)`` picks: their count into ``total[0]``, their flat
        indices into ``cells[0:total]`` and their places into ``slot`` (count, ``scan_rows``, ``gather``)."""
        self.rows_of(row_kernels(selected, field.dtype)[0], field, self.rows)
        self.scan_rows(total)
        self.gather(selected, field, cells, slot)
