"""The one row gather of the active tiles (glaze_core.tiles.ActiveTiles.list_cells) against a host listing."""

from __future__ import annotations

import numpy as np
import warp as wp

from glaze_core.tiles import TILE, ActiveTiles, row_kernels


@wp.func
def nonzero_cell(field: wp.array3d(dtype=wp.uint8), i: int, j: int, k: int) -> bool:
    return field[i, j, k] != wp.uint8(0)


@wp.kernel
def mark_cells(cells: wp.array(dtype=wp.vec3i), tshape: wp.vec3i, mark: wp.array(dtype=wp.int32)):
    c = cells[wp.tid()]
    mark[((c[0] // TILE) * tshape[1] + c[1] // TILE) * tshape[2] + c[2] // TILE] = 1


def test_list_cells_lists_the_selected_cells_of_the_active_tiles_in_tile_then_c_order(device):
    """A grid cut by the tiles' edge (19×10×13: the last tile of every axis partial), two marked tiles: the list
    holds exactly the selected cells of those tiles, tile by tile in increasing index, C order inside a tile, and
    ``slot`` maps each listed cell back to its place."""
    shape = (19, 10, 13)
    rng = np.random.default_rng(7)
    field = (rng.random(shape) < 0.4).astype(np.uint8)
    tiles = ActiveTiles(shape, device, dilate=0, keep_last=False)
    marked = np.array([[18, 9, 12], [3, 2, 9]], dtype=np.int32)  # the corner tile (partial) and tile (0, 0, 1)
    wp.launch(mark_cells, dim=len(marked), inputs=[wp.array(marked, dtype=wp.vec3i, device=device), tiles.tshape,
                                                   tiles.mark], device=device)
    tiles.update()
    n = int(np.prod(shape))
    cells = wp.full(n, -1, dtype=wp.int32, device=device)
    slot = wp.full(n, -1, dtype=wp.int32, device=device)
    total = wp.zeros(1, dtype=wp.int32, device=device)
    tiles.list_cells(nonzero_cell, wp.array(field, dtype=wp.uint8, device=device), total, cells, slot)

    t = TILE
    ts = [-(-s // t) for s in shape]
    active = sorted({((c[0] // t) * ts[1] + c[1] // t) * ts[2] + c[2] // t for c in marked.tolist()})
    expect = []
    for tile in active:
        o = (tile // (ts[1] * ts[2]) * t, (tile // ts[2]) % ts[1] * t, tile % ts[2] * t)
        for i in range(o[0], min(o[0] + t, shape[0])):
            for j in range(o[1], min(o[1] + t, shape[1])):
                for k in range(o[2], min(o[2] + t, shape[2])):
                    if field[i, j, k]:
                        expect.append((i * shape[1] + j) * shape[2] + k)
    m = int(total.numpy()[0])
    assert m == len(expect) > 0
    assert cells.numpy()[:m].tolist() == expect
    s = slot.numpy()
    assert s[expect].tolist() == list(range(m))
    assert (np.delete(s, expect) == -1).all()
    assert row_kernels(nonzero_cell, wp.uint8) is row_kernels(nonzero_cell, wp.uint8)  # built once
