"""Warp functions shared by stages: positions to cells, grid neighbours."""

import warp as wp


@wp.func
def cell_of(x: wp.vec3, origin: wp.vec3, inv_h: float, nx: int, ny: int, nz: int) -> wp.vec3i:
    """Index of the cell holding position x [m], clamped into the grid."""
    q = (x - origin) * inv_h
    i = wp.clamp(int(wp.floor(q[0])), 0, nx - 1)
    j = wp.clamp(int(wp.floor(q[1])), 0, ny - 1)
    k = wp.clamp(int(wp.floor(q[2])), 0, nz - 1)
    return wp.vec3i(i, j, k)


@wp.func
def cell_in(grid: wp.array3d(dtype=wp.int32), x: wp.vec3, origin: wp.vec3, inv_h: float) -> wp.vec3i:
    """``cell_of`` x in a cell-shaped array ``grid`` (its shape is the grid's: the neighbour bins' heads)."""
    return cell_of(x, origin, inv_h, grid.shape[0], grid.shape[1], grid.shape[2])
