"""Cell-binned neighbour lists on the FLIP grid, built on the device every substep.

Each live particle is pushed onto a singly linked list of the cell it lies in
(``cell_head`` -> ``particle_next`` -> ...), with one ``atomic_exch`` per particle: no
sort, no prefix sum, no allocation after ``setup``, the same code on CPU and CUDA.
The paper's neighbour set N_i (§3.2.2) is the particle's own cell and its 6 face
neighbours; ``FACE_OFFSETS`` enumerates them.

Kernels that use the bins loop as::

    c = cell_of(x, origin, inv_h, nx, ny, nz)
    for k in range(7):
        o = face_offset(k)
        ci = c[0] + o[0] ...   (skip cells outside the grid)
        j = cell_head[ci, cj, ck]
        while j >= 0:
            ...
            j = particle_next[j]
"""

from __future__ import annotations

import warp as wp

from glaze_core.gridfuncs import cell_of


@wp.func
def face_offset(k: int) -> wp.vec3i:
    """k = 0: the cell itself; 1..6: the 6 face neighbours (-x, +x, -y, +y, -z, +z)."""
    if k == 1:
        return wp.vec3i(-1, 0, 0)
    if k == 2:
        return wp.vec3i(1, 0, 0)
    if k == 3:
        return wp.vec3i(0, -1, 0)
    if k == 4:
        return wp.vec3i(0, 1, 0)
    if k == 5:
        return wp.vec3i(0, 0, -1)
    if k == 6:
        return wp.vec3i(0, 0, 1)
    return wp.vec3i(0, 0, 0)


@wp.func
def cube_offset(k: int) -> wp.vec3i:
    """k = 0..26: the 3x3x3 block of cells around a cell (13 is the cell itself)."""
    return wp.vec3i(k % 3 - 1, (k / 3) % 3 - 1, k / 9 - 1)


@wp.func
def in_grid(c: wp.vec3i, nx: int, ny: int, nz: int) -> bool:
    return c[0] >= 0 and c[0] < nx and c[1] >= 0 and c[1] < ny and c[2] >= 0 and c[2] < nz


@wp.kernel
def clear_heads(head: wp.array3d(dtype=wp.int32)):
    i, j, k = wp.tid()
    head[i, j, k] = -1


@wp.kernel
def bin_particles(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i >= count[0]:
        return
    c = cell_of(x[i], origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    nxt[i] = wp.atomic_exch(head, c[0], c[1], c[2], i)


class CellBins:
    """Per-cell linked lists of the live particles (allocated once, rebuilt by ``build``)."""

    def __init__(self, grid, capacity: int, device):
        self.grid = grid
        self.device = device
        self.head = wp.full(grid.shape, -1, dtype=wp.int32, device=device)
        self.next = wp.full(max(1, capacity), -1, dtype=wp.int32, device=device)
        self.origin = wp.vec3(*grid.origin)
        self.inv_h = 1.0 / grid.cell_size

    def build(self, state) -> None:
        wp.launch(clear_heads, dim=self.grid.shape, inputs=[self.head], device=self.device)
        wp.launch(bin_particles, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_count, self.origin, self.inv_h, self.head, self.next],
                  device=self.device)
