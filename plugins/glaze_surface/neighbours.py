"""Neighbour queries of the mesher on the device: the steps that used ``scipy.spatial.cKDTree`` on the host.

Each is a Warp kernel over a ``wp.HashGrid`` (the same kernels on CPU and CUDA), its result left on the
device:

- ``nearest``: each point's nearest sample of another set (compaction's foot on the bark), by queries of
  growing radius: a sample found within radius r is the nearest, since any nearer one lies within r too;
- ``nearest_other_distance``: each sample's distance to its nearest other sample (the solid's lattice
  spacing, ``meshing.solid_volumes``);
- ``near_flagged``: the points within a distance of a flagged point (thin features: the isolated points and
  every point within the thin field's support of one);
- ``flag_at_most``: the points with few neighbours (Yu & Turk's isolated particles), their number read back;
- ``select``: the flagged points gathered into a new array (a prefix sum, ``wp.utils.array_scan``), with
  their count and the sum of their volumes read back together: the one read-back a caller needs to size
  the next arrays.
"""

from __future__ import annotations

import numpy as np
import warp as wp


@wp.kernel
def nearest_kernel(grid: wp.uint64, samples: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3), r0: float,
                   rmax: float, idx: wp.array(dtype=wp.int32), dist: wp.array(dtype=float)):
    i = wp.tid()
    p = x[i]
    r = r0
    best = int(-1)
    bd = float(1.0e30)
    while best < 0 and r < 2.0 * rmax:
        query = wp.hash_grid_query(grid, p, r)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            d = wp.length(samples[j] - p)
            if d <= r and d < bd:
                bd = d
                best = j
        r = 2.0 * r
    idx[i] = best
    dist[i] = bd


@wp.kernel
def nearest_other_kernel(grid: wp.uint64, x: wp.array(dtype=wp.vec3), r0: float, rmax: float,
                         dist: wp.array(dtype=float)):
    i = wp.tid()
    p = x[i]
    r = r0
    bd = float(1.0e30)
    found = int(0)
    while found == 0 and r < 2.0 * rmax:
        query = wp.hash_grid_query(grid, p, r)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if j != i:
                bd = wp.min(bd, wp.length(x[j] - p))
        if bd <= r:
            found = 1
        r = 2.0 * r
    dist[i] = bd


@wp.kernel
def near_flagged_kernel(grid: wp.uint64, x: wp.array(dtype=wp.vec3), flag: wp.array(dtype=wp.int32), a: float,
                        out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if flag[i] != 0:
        out[i] = 1
        return
    p = x[i]
    hit = int(0)
    query = wp.hash_grid_query(grid, p, a)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if flag[j] != 0 and wp.length(x[j] - p) < a:
            hit = 1
    out[i] = hit


@wp.kernel
def at_most(count: wp.array(dtype=wp.int32), limit: int, out: wp.array(dtype=wp.int32),
            total: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if count[i] <= limit:
        out[i] = 1
        wp.atomic_add(total, 0, 1)
    else:
        out[i] = 0


@wp.kernel
def gather_flagged(flag: wp.array(dtype=wp.int32), offset: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3),
                   vol: wp.array(dtype=float), out_x: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.float64)):
    i = wp.tid()
    if flag[i] != 0:
        out_x[offset[i]] = x[i]
        wp.atomic_add(total, 1, wp.float64(vol[i]))
    if i == flag.shape[0] - 1:
        total[0] = wp.float64(offset[i] + flag[i])


def nearest(grid: wp.HashGrid, samples: wp.array, x: wp.array, r0: float, rmax: float) -> tuple[wp.array, wp.array]:
    """``(index (N,) int32, distance (N,) float32 [m])`` of each point's nearest sample; ``grid`` built over
    ``samples``, ``r0`` [m] the first query radius, ``rmax`` [m] the largest distance there can be."""
    idx = wp.empty(x.shape[0], dtype=wp.int32, device=x.device)
    dist = wp.empty(x.shape[0], dtype=float, device=x.device)
    wp.launch(nearest_kernel, dim=x.shape[0], inputs=[grid.id, samples, x, float(r0), float(rmax), idx, dist],
              device=x.device)
    return idx, dist


def nearest_other_distance(grid: wp.HashGrid, x: wp.array, r0: float, rmax: float) -> wp.array:
    """(N,) float32 [m]: each point's distance to its nearest other point (``grid`` built over ``x``)."""
    dist = wp.empty(x.shape[0], dtype=float, device=x.device)
    wp.launch(nearest_other_kernel, dim=x.shape[0], inputs=[grid.id, x, float(r0), float(rmax), dist],
              device=x.device)
    return dist


def median(values: wp.array) -> float:
    """The median of a float32 array on the device (a radix sort there; the middle one or two read back)."""
    n = values.shape[0]
    keys = wp.empty(2 * n, dtype=float, device=values.device)
    wp.copy(keys, values, count=n)
    order = wp.empty(2 * n, dtype=wp.int32, device=values.device)
    wp.utils.radix_sort_pairs(keys, order, n)
    mid = keys[(n - 1) // 2: n // 2 + 1].numpy()
    return float(np.mean(mid.astype(np.float64)))


def near_flagged(grid: wp.HashGrid, x: wp.array, flag: wp.array, a: float) -> wp.array:
    """(N,) int32: 1 for a flagged point and for every point closer than ``a`` [m] to one (``grid`` built over
    ``x`` for radius ``a``)."""
    out = wp.empty(x.shape[0], dtype=wp.int32, device=x.device)
    wp.launch(near_flagged_kernel, dim=x.shape[0], inputs=[grid.id, x, flag, float(a), out], device=x.device)
    return out


def flag_at_most(count: wp.array, limit: int) -> tuple[wp.array, int]:
    """``((N,) int32: 1 where ``count`` ≤ ``limit``, how many)``: the number read back, so that a caller skips
    the queries when there are none."""
    out = wp.empty(count.shape[0], dtype=wp.int32, device=count.device)
    total = wp.zeros(1, dtype=wp.int32, device=count.device)
    wp.launch(at_most, dim=count.shape[0], inputs=[count, int(limit), out, total], device=count.device)
    return out, int(total.numpy()[0])


def select(flag: wp.array, x: wp.array, vol: wp.array) -> tuple[wp.array, float]:
    """``(the flagged points (M, 3) [m], the sum of their volumes [m³])``: one read-back of two numbers."""
    n = flag.shape[0]
    offset = wp.empty(n, dtype=wp.int32, device=flag.device)
    wp.utils.array_scan(flag, offset, inclusive=False)
    out = wp.empty(n, dtype=wp.vec3, device=flag.device)
    total = wp.zeros(2, dtype=wp.float64, device=flag.device)
    wp.launch(gather_flagged, dim=n, inputs=[flag, offset, x, vol, out, total], device=flag.device)
    count, volume = total.numpy()
    return out[: int(count)], float(volume)
