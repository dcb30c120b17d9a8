"""Taubin's λ|μ smoothing with its volume restored (``smoothing``), on the device: the same filter as
``smoothing.taubin``, as Warp kernels (the same on CPU and CUDA) over a mesh that stays on the device.

- **Adjacency** (CSR, built on the device): each triangle (a, b, c) gives the half-edges a→b, b→c,
  c→a; on a closed, consistently wound mesh (what marching cubes gives) a vertex's outgoing half-edges
  name each of its neighbours once, the unique edges ``smoothing.taubin`` finds by sorting. Row sizes by
  atomic counts, row starts by a prefix sum (``wp.utils.array_scan``), rows filled by atomic cursors.
- **λ|μ passes**: one gather kernel per half pass, x_i += s·w_i (mean of x_j over the row − x_i), w_i = 0
  on the faces on the base (ice on the branch), ping-ponged between two buffers.
- **Volume restored**: the enclosed volume once every free vertex has moved δ along its unit normal n_i,
  V(δ) = Σ_t (a + δ p)·((b + δ q)×(c + δ r))/6, is a cubic in δ; one kernel sums its four coefficients
  (float64 atomics) with the area of the moving faces, so a restoring pass reads back five numbers and
  solves δ (``smoothing._offset``: the clamp to a voxel and the bisection) on them exactly.
"""

from __future__ import annotations

import warp as wp

from .reconstruct import Surface
from .smoothing import _offset


@wp.kernel
def count_out_edges(faces: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32)):
    t = wp.tid()
    for k in range(3):
        wp.atomic_add(count, faces[3 * t + k], 1)


@wp.kernel
def fill_out_edges(faces: wp.array(dtype=wp.int32), cursor: wp.array(dtype=wp.int32),
                   adj: wp.array(dtype=wp.int32)):
    t = wp.tid()
    for k in range(3):
        slot = wp.atomic_add(cursor, faces[3 * t + k], 1)
        adj[slot] = faces[3 * t + (k + 1) % 3]


@wp.kernel
def pin_base(faces: wp.array(dtype=wp.int32), on_base: wp.array(dtype=wp.int32), weight: wp.array(dtype=float)):
    t = wp.tid()
    if on_base[t] != 0:
        for k in range(3):
            weight[faces[3 * t + k]] = 0.0


@wp.kernel
def umbrella_step(v: wp.array(dtype=wp.vec3), start: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  adj: wp.array(dtype=wp.int32), weight: wp.array(dtype=float), s: float,
                  out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    n = count[i]
    xi = v[i]
    if n == 0:
        out[i] = xi
        return
    acc = wp.vec3(0.0)
    for k in range(start[i], start[i] + n):
        acc += v[adj[k]]
    out[i] = xi + s * weight[i] * (acc / float(n) - xi)


@wp.kernel
def vertex_mean(v: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    inv = 1.0 / float(v.shape[0])
    for k in range(3):
        wp.atomic_add(out, k, wp.float64(v[i][k] * inv))


@wp.kernel
def face_normals(v: wp.array(dtype=wp.vec3), faces: wp.array(dtype=wp.int32), weight: wp.array(dtype=float),
                 vn: wp.array(dtype=wp.vec3), sums: wp.array(dtype=wp.float64)):
    """Area vectors ½(b−a)×(c−a) summed into the vertices; the area of faces with a free vertex into sums[4]."""
    t = wp.tid()
    a = faces[3 * t]
    b = faces[3 * t + 1]
    c = faces[3 * t + 2]
    fn = 0.5 * wp.cross(v[b] - v[a], v[c] - v[a])
    wp.atomic_add(vn, a, fn)
    wp.atomic_add(vn, b, fn)
    wp.atomic_add(vn, c, fn)
    if weight[a] + weight[b] + weight[c] > 0.0:
        wp.atomic_add(sums, 4, wp.float64(wp.length(fn)))


@wp.kernel
def normal_step(vn: wp.array(dtype=wp.vec3), weight: wp.array(dtype=float), step: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    n = vn[i]
    step[i] = weight[i] * n / wp.max(wp.length(n), 1.0e-30)


@wp.kernel
def volume_cubic(v: wp.array(dtype=wp.vec3), step: wp.array(dtype=wp.vec3), faces: wp.array(dtype=wp.int32),
                 origin: wp.array(dtype=wp.float64), sums: wp.array(dtype=wp.float64)):
    """Coefficients of V(δ) = Σ_k sums[k] δ^k [m³/m^k], each vertex moved δ along its step."""
    t = wp.tid()
    o = wp.vec3(float(origin[0]), float(origin[1]), float(origin[2]))
    a = v[faces[3 * t]] - o
    b = v[faces[3 * t + 1]] - o
    c = v[faces[3 * t + 2]] - o
    p = step[faces[3 * t]]
    q = step[faces[3 * t + 1]]
    r = step[faces[3 * t + 2]]
    s = 1.0 / 6.0
    wp.atomic_add(sums, 0, wp.float64(s * wp.dot(a, wp.cross(b, c))))
    wp.atomic_add(sums, 1, wp.float64(s * (wp.dot(p, wp.cross(b, c)) + wp.dot(a, wp.cross(q, c))
                                          + wp.dot(a, wp.cross(b, r)))))
    wp.atomic_add(sums, 2, wp.float64(s * (wp.dot(a, wp.cross(q, r)) + wp.dot(p, wp.cross(b, r))
                                          + wp.dot(p, wp.cross(q, c)))))
    wp.atomic_add(sums, 3, wp.float64(s * wp.dot(p, wp.cross(q, r))))


@wp.kernel
def move_along(v: wp.array(dtype=wp.vec3), step: wp.array(dtype=wp.vec3), delta: float):
    i = wp.tid()
    v[i] = v[i] + delta * step[i]


def adjacency(faces: wp.array, nv: int) -> tuple[wp.array, wp.array, wp.array]:
    """``(row start, row size, neighbours)`` (int32) of the vertices of a closed mesh (module docs)."""
    dev, nf = faces.device, faces.shape[0] // 3
    count = wp.zeros(nv, dtype=wp.int32, device=dev)
    wp.launch(count_out_edges, dim=nf, inputs=[faces, count], device=dev)
    start = wp.empty(nv, dtype=wp.int32, device=dev)
    wp.utils.array_scan(count, start, inclusive=False)
    adj = wp.empty(3 * nf, dtype=wp.int32, device=dev)
    wp.launch(fill_out_edges, dim=nf, inputs=[faces, wp.clone(start), adj], device=dev)
    return start, count, adj


def taubin_device(s: Surface, iterations: int = 10, lam: float = 0.5, mu: float = -0.53) -> Surface:
    """``smoothing.taubin`` of a surface whose ``vertices`` (V,) vec3 and ``faces`` (3F,) int32 (and ``on_base``
    (F,) int32) are device arrays; the result's stay there too (module docs)."""
    nf = s.faces.shape[0] // 3
    if nf == 0 or iterations <= 0:
        return s
    dev, nv = s.vertices.device, s.vertices.shape[0]
    start, count, adj = adjacency(s.faces, nv)
    weight = wp.full(nv, 1.0, dtype=float, device=dev)
    if s.on_base is not None:
        wp.launch(pin_base, dim=nf, inputs=[s.faces, s.on_base, weight], device=dev)
    v, tmp = wp.clone(s.vertices), wp.empty_like(s.vertices)
    for _ in range(iterations):
        for k in (lam, mu):
            wp.launch(umbrella_step, dim=nv, inputs=[v, start, count, adj, weight, float(k), tmp], device=dev)
            v, tmp = tmp, v
    target = s.target_volume if s.target_volume > 0 else s.volume
    origin = wp.zeros(3, dtype=wp.float64, device=dev)
    wp.launch(vertex_mean, dim=nv, inputs=[v, origin], device=dev)
    vn, step = wp.empty_like(v), wp.empty_like(v)
    volume = None
    for _ in range(2):
        vn.zero_()
        sums = wp.zeros(5, dtype=wp.float64, device=dev)
        wp.launch(face_normals, dim=nf, inputs=[v, s.faces, weight, vn, sums], device=dev)
        wp.launch(normal_step, dim=nv, inputs=[vn, weight, step], device=dev)
        wp.launch(volume_cubic, dim=nf, inputs=[v, step, s.faces, origin, sums], device=dev)
        c0, c1, c2, c3, area = sums.numpy()
        volume = float(c0)
        if area <= 0:
            break
        delta = _offset(volume, lambda d: float(((c3 * d + c2) * d + c1) * d + c0), target, float(area), s.voxel)
        wp.launch(move_along, dim=nv, inputs=[v, step, float(delta)], device=dev)
        volume = float(((c3 * delta + c2) * delta + c1) * delta + c0)
    return Surface(v, s.faces, s.level, volume, s.target_volume, s.particles, s.voxel, s.on_base,
                   s.level_set_volume)
