"""Surfaces from particles: anisotropic kernels (Yu & Turk 2013) splatted on a grid, then marching cubes.

Method (Yu, J. and Turk, G., 2013, "Reconstructing surfaces of particle-based fluids using
anisotropic kernels", ACM Trans. Graph. 32(1), 5), on the device, the same kernels on CPU
and CUDA:

1. **Neighbourhoods** (``wp.HashGrid``, support radius ``h``): the isotropic weight
   w(r) = 1 − (r/h)³ (their eq. 11) gives each particle a weighted mean x̄ʷ and a weighted
   covariance C (eq. 10); the kernel centre is smoothed, x̄ = (1 − λ)x + λx̄ʷ, λ = 0.9 (eq. 6).
2. **Anisotropy**: C = R Σ Rᵀ (``wp.svd3``). A particle with more than N_ε = 25 neighbours
   gets the ellipsoid of semi-axes ∝ σ_k, each clamped to at least σ_max / k_r (k_r = 4,
   eq. 15); fewer neighbours: a sphere. Where Yu & Turk scale Σ by a constant k_s = 1400
   fitted to their scene units, the semi-axes here are normalised to a product of 1 — the
   kernel is stretched, never inflated —, so that every particle's kernel keeps the volume
   of the isotropic one and the field below integrates to the particles' volume exactly.
3. **Splat**: the field φ(x) = Σ_j V_j det(G_j) W(|G_j(x − x̄_j)|) on the grid nodes,
   G_j = R diag(1/a) Rᵀ / h, W the poly6 kernel 315/(64π)(1 − q²)³ normalised over the
   unit ball, V_j = m_j / ρ_j the particle's material volume. φ is the local volume
   fraction of material (dimensionless; ∫φ dV = Σ V_j).
4. **Iso-level** and **marching cubes** (Warp's ``wp.geometry.IsoSurfaceMarchingCubes``,
   vertices shared along grid edges). The grid is padded past every kernel's reach, so φ is
   zero on its border and every surface is closed.

**Porosity.** Rain particles freeze where they stop, with gaps between them: on the
default branch the ice cloud stands four to five times thicker than the solid ice its mass
makes. A fixed iso-level would show that porous cloud. The reconstruction instead solves
the iso-level c so that the enclosed volume equals the material volume Σ m_j/ρ_j (mass
conservation): the surface is drawn around the densest part of the cloud, which holds as
much volume as the mass of ice (or water) it represents. The level comes from a
histogram of φ on the device (the volume of the nodes above c), then is corrected with the
mesh's own enclosed volume (``refine`` marching-cubes passes at most: the node count's bias
removed, then regula falsi once the target is bracketed; the closest mesh is kept).
Alone, the densest part of a porous cloud can lie anywhere in it, and such a surface would
float above the branch in pieces. Ice grown on a branch is therefore meshed as a layer on
its base (``surface_on``): the part of the level set of φ_ice + φ_branch that lies outside
the branch, the level again solved for the ice volume. The branch's field reaches a kernel
width past its surface, so the ice that lies on it joins it; the volume stays the ice's.
A level set of a uniformly porous cloud is still bubbly: it wraps the cloud's densest
clusters. With ``compact`` (the fill that counts as solid, 1 by default in ``glaze mesh``) the
layer's particles are first pressed onto the base along its normal (``compacted``): each one's
height above the bark becomes the height of the solid below it, ∫ min(1, φ/fill) ds, so that
a porous deposit becomes the continuous layer of clear ice its mass makes (glaze: the drops
spread and freeze as one sheet), while a part that is already full keeps its shape. The
mass is unchanged and the level is solved for it as before. Compaction never moves ice
upwards (against gravity): below the branch ice hangs from it, and pressed onto the bark an
icicle would be lifted onto the underside.
**Thin features.** One level for the whole layer sits far above the field of a lone frozen
drop or an icicle one drop thick (its peak φ is a few per cent at h = 6 radii, the compacted
deposit's near one), so they would vanish. The points still isolated after compaction (at most
N_ε neighbours within h, Yu & Turk's isolated particles) and those within a = 2h/3 of them get
a field of their own, F = Σ (1 − r²/a²)³ / B_i, each kernel divided by its own
neighbourhood's sum B_i (Shepard, D. 1968, "A two-dimensional interpolation function for
irregularly-spaced data", Proc. 23rd ACM National Conference, 517–524) so that F ≈ 1 at every
such point whatever its neighbourhood, and one level τ of F, solved for their volume, gives a
chain, a pair of chains and a lone drop each about its own volume. The layer is the union
{φ ≥ c} ∪ {F ≥ τ} outside the base, c then solved for the whole layer's volume.
The branch's particles are samples of a solid, not portions of its mass: each stands for the
volume d³ of its lattice cell (d the median nearest-neighbour distance), so the branch's
surface encloses the volume its samples fill (``meshing.solid_volumes``).
"""

from __future__ import annotations

import hashlib
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
import warp as wp
from warp.geometry import IsoSurfaceMarchingCubes

from .neighbours import flag_at_most, near_flagged, nearest, select

KERNEL_NORM = 315.0 / (64.0 * math.pi)  # poly6 over the unit ball
HIST_BINS = 4096


@wp.func
def covariance_weight(r: float, h: float) -> float:
    """Yu & Turk eq. 11: 1 − (r/h)³ inside the support, 0 outside."""
    q = r / h
    if q >= 1.0:
        return 0.0
    return 1.0 - q * q * q


@wp.kernel
def anisotropy(grid: wp.uint64, x: wp.array(dtype=wp.vec3), h: float, lam: float, n_eps: int, k_r: float,
               centre: wp.array(dtype=wp.vec3), G: wp.array(dtype=wp.mat33), reach: wp.array(dtype=wp.vec3),
               neighbours: wp.array(dtype=wp.int32)):
    i = wp.tid()
    xi = x[i]
    wsum = float(0.0)
    m1 = wp.vec3(0.0)  # Σ w e and Σ w e eᵀ of the offsets e = x_j − x_i (|e| < h: little cancellation)
    m2 = wp.mat33(0.0)
    n = int(0)
    j = int(0)
    query = wp.hash_grid_query(grid, xi, h)  # one pass: C = Σ w e eᵀ / W − ē ēᵀ, ē = Σ w e / W
    while wp.hash_grid_query_next(query, j):
        e = x[j] - xi
        d = wp.length(e)
        if d < h:
            w = covariance_weight(d, h)
            wsum += w
            m1 += w * e
            m2 += w * wp.outer(e, e)
            n += 1
    mean = m1 / wsum  # wsum >= 1: the particle itself
    C = m2 / wsum - wp.outer(mean, mean)
    xw = xi + mean
    centre[i] = (1.0 - lam) * xi + lam * xw
    neighbours[i] = n
    U = wp.mat33()
    s = wp.vec3()
    V = wp.mat33()
    wp.svd3(C, U, s, V)
    a = wp.vec3(1.0)
    smax = wp.max(s[0], wp.max(s[1], s[2]))
    if n > n_eps and smax > 0.0:
        floor = smax / k_r
        a = wp.vec3(wp.max(s[0], floor), wp.max(s[1], floor), wp.max(s[2], floor))
        a = a / wp.pow(a[0] * a[1] * a[2], 1.0 / 3.0)  # volume-preserving stretch (module docs)
    D = wp.mat33(1.0 / a[0], 0.0, 0.0, 0.0, 1.0 / a[1], 0.0, 0.0, 0.0, 1.0 / a[2])
    G[i] = U * D * wp.transpose(U) / h
    # half-extent along each grid axis of the support ellipsoid {r : |G r| < 1}
    ext = wp.vec3(0.0)
    for ax in range(3):
        e2 = float(0.0)
        for k in range(3):
            e2 += (U[ax, k] * a[k]) * (U[ax, k] * a[k])
        ext[ax] = h * wp.sqrt(e2)
    reach[i] = ext


@wp.kernel
def splat(centre: wp.array(dtype=wp.vec3), G: wp.array(dtype=wp.mat33), reach: wp.array(dtype=wp.vec3),
          vol: wp.array(dtype=float), lower: wp.vec3, dx: float, field: wp.array3d(dtype=float)):
    i = wp.tid()
    c = centre[i]
    r = reach[i]
    g = G[i]
    amp = vol[i] * wp.determinant(g) * KERNEL_NORM
    inv = 1.0 / dx
    lo = wp.vec3i(wp.max(int(wp.ceil((c[0] - r[0] - lower[0]) * inv)), 0),
                  wp.max(int(wp.ceil((c[1] - r[1] - lower[1]) * inv)), 0),
                  wp.max(int(wp.ceil((c[2] - r[2] - lower[2]) * inv)), 0))
    hi = wp.vec3i(wp.min(int(wp.floor((c[0] + r[0] - lower[0]) * inv)), field.shape[0] - 1),
                  wp.min(int(wp.floor((c[1] + r[1] - lower[1]) * inv)), field.shape[1] - 1),
                  wp.min(int(wp.floor((c[2] + r[2] - lower[2]) * inv)), field.shape[2] - 1))
    v = dx * wp.vec3(g[0, 2], g[1, 2], g[2, 2])  # how q = G (p − c) changes per node along z
    vv = wp.dot(v, v)
    for a in range(lo[0], hi[0] + 1):
        for b in range(lo[1], hi[1] + 1):
            # the column's nodes inside the ellipsoid: |u + k v|² < 1 for k between the quadratic's roots
            u = g * (lower + wp.vec3(float(a), float(b), 0.0) * dx - c)
            uv = wp.dot(u, v)
            disc = uv * uv - vv * (wp.dot(u, u) - 1.0)
            if disc <= 0.0:
                continue
            root = wp.sqrt(disc)
            k0 = wp.max(int(wp.ceil((-uv - root) / vv)), lo[2])
            k1 = wp.min(int(wp.floor((-uv + root) / vv)), hi[2])
            for k in range(k0, k1 + 1):
                q = u + float(k) * v
                q2 = wp.dot(q, q)
                if q2 < 1.0:
                    t = 1.0 - q2
                    wp.atomic_add(field, a, b, k, amp * t * t * t)


@wp.kernel
def field_max(field: wp.array3d(dtype=float), out: wp.array(dtype=float)):
    i, j, k = wp.tid()
    wp.atomic_max(out, 0, field[i, j, k])


@wp.kernel
def histogram(field: wp.array3d(dtype=float), fmax: wp.array(dtype=float), mask: wp.array3d(dtype=float),
              mask_level: float, masked: int, hist: wp.array(dtype=wp.int32)):
    i, j, k = wp.tid()
    v = field[i, j, k]
    if masked != 0 and mask[i, j, k] >= mask_level:
        return
    if v > 0.0 and fmax[0] > 0.0:
        nb = hist.shape[0]
        b = wp.min(int(v / fmax[0] * float(nb)), nb - 1)
        wp.atomic_add(hist, b, 1)


@wp.kernel
def add_fields(a: wp.array3d(dtype=float), b: wp.array3d(dtype=float)):
    i, j, k = wp.tid()
    a[i, j, k] = a[i, j, k] + b[i, j, k]


@wp.kernel
def thin_blobs(grid: wp.uint64, x: wp.array(dtype=wp.vec3), a: float, G: wp.array(dtype=wp.mat33),
               reach: wp.array(dtype=wp.vec3), vol: wp.array(dtype=float)):
    """Spherical kernels of support ``a`` for the thin-feature field F (``Reconstructor.thin_field``), each
    scaled by 1/B_i, B_i = Σ_j (1 − |x_i − x_j|²/a²)³ (Shepard's normalisation), so that F ≈ 1 at every thin
    particle whatever its neighbourhood; ``vol`` is the amplitude ``splat`` turns into 1/B_i."""
    i = wp.tid()
    xi = x[i]
    b = float(0.0)
    j = int(0)
    query = wp.hash_grid_query(grid, xi, a)
    while wp.hash_grid_query_next(query, j):
        q2 = wp.length_sq(x[j] - xi) / (a * a)
        if q2 < 1.0:
            t = 1.0 - q2
            b += t * t * t
    G[i] = wp.identity(n=3, dtype=float) / a
    reach[i] = wp.vec3(a)
    vol[i] = a * a * a / (KERNEL_NORM * b)  # b >= 1: the particle itself


@wp.func
def layer_value(total: float, thin: float, level: float, thin_level: float, has_thin: int) -> float:
    """The layer's field above its level: φ − c, or the larger of it and the thin-feature field's
    (c/τ)(F − τ) (scaled to the same relative measure), whose union it is."""
    v = total - level
    if has_thin != 0:
        v = wp.max(v, level / thin_level * (thin - thin_level))
    return v


@wp.kernel
def layer_outside_base(total: wp.array3d(dtype=float), thin: wp.array3d(dtype=float), base: wp.array3d(dtype=float),
                       level: float, thin_level: float, has_thin: int, base_level: float,
                       psi: wp.array3d(dtype=float)):
    """ψ = min(max(φ_total − c, (c/τ)(F − τ)), c_b − φ_base), or min(φ_total − c, c_b − φ_base)
    without thin features (``has_thin`` = 0): ≥ 0 in the layer's union with the base, outside it."""
    i, j, k = wp.tid()
    psi[i, j, k] = wp.min(layer_value(total[i, j, k], thin[i, j, k], level, thin_level, has_thin),
                          base_level - base[i, j, k])


@wp.func
def trilinear(f: wp.array3d(dtype=float), x: wp.vec3, lower: wp.vec3, dx: float) -> float:
    u = (x - lower) / dx
    i0 = wp.clamp(int(wp.floor(u[0])), 0, f.shape[0] - 2)
    j0 = wp.clamp(int(wp.floor(u[1])), 0, f.shape[1] - 2)
    k0 = wp.clamp(int(wp.floor(u[2])), 0, f.shape[2] - 2)
    fx = u[0] - float(i0)
    fy = u[1] - float(j0)
    fz = u[2] - float(k0)
    v = float(0.0)
    for c in range(8):
        di = c % 2
        dj = (c / 2) % 2
        dk = c / 4
        w = wp.where(di == 1, fx, 1.0 - fx) * wp.where(dj == 1, fy, 1.0 - fy) * wp.where(dk == 1, fz, 1.0 - fz)
        v += w * f[i0 + di, j0 + dj, k0 + dk]
    return v


@wp.kernel
def compact_on_base(x: wp.array(dtype=wp.vec3), foot: wp.array(dtype=wp.vec3), field: wp.array3d(dtype=float),
                    lower: wp.vec3, dx: float, fill: float, up: wp.vec3, out: wp.array(dtype=wp.vec3)):
    """Move a particle along the base's normal to the height of the solid below it (``compact``):
    from its foot point b on the bark, h' = ∫₀ʰ min(1, φ(b + s n)/fill) ds (midpoint rule, steps ≤ dx/2);
    the move's component along ``up`` (against gravity) is dropped: compaction never lifts ice."""
    i = wp.tid()
    b = foot[i]
    e = x[i] - b
    h = wp.length(e)
    if h <= 0.0:
        out[i] = x[i]
        return
    n = e / h
    k = int(wp.ceil(2.0 * h / dx))
    ds = h / float(k)
    acc = float(0.0)
    for j in range(k):
        acc += wp.min(1.0, trilinear(field, b + (float(j) + 0.5) * ds * n, lower, dx) / fill) * ds
    move = b + acc * n - x[i]
    out[i] = x[i] + move - wp.max(wp.dot(move, up), 0.0) * up


@wp.kernel
def foot_on_base(x: wp.array(dtype=wp.vec3), base: wp.array(dtype=wp.vec3), idx: wp.array(dtype=wp.int32),
                 dist: wp.array(dtype=float), d: float, foot: wp.array(dtype=wp.vec3)):
    """A point's foot on the bark (``Reconstructor.compacted``): its nearest base sample moved d/2 towards it,
    or the point itself within d/2 of the sample."""
    i = wp.tid()
    r = dist[i]
    if r > 0.5 * d:
        b = base[idx[i]]
        foot[i] = b + (0.5 * d / r) * (x[i] - b)
    else:
        foot[i] = x[i]


@wp.kernel
def bounds(x: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    """The points' bounding box into out[0:3] (lower) and out[3:6] (upper) [m]."""
    i = wp.tid()
    p = x[i]
    for k in range(3):
        wp.atomic_min(out, k, p[k])
        wp.atomic_max(out, 3 + k, p[k])


@wp.kernel
def reverse_winding(tris: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.int32)):
    t = wp.tid()
    for k in range(3):
        out[3 * t + k] = tris[3 * t + 2 - k]


@wp.kernel
def faces_on_base(verts: wp.array(dtype=wp.vec3), tris: wp.array(dtype=wp.int32), total: wp.array3d(dtype=float),
                  thin: wp.array3d(dtype=float), base: wp.array3d(dtype=float), level: float, thin_level: float,
                  has_thin: int, base_level: float, lower: wp.vec3, dx: float, out: wp.array(dtype=wp.int32)):
    """1 for a triangle all of whose vertices lie where ψ's base term is the smaller (the inner face)."""
    t = wp.tid()
    n = int(0)
    for k in range(3):
        x = verts[tris[3 * t + k]]
        outer = layer_value(trilinear(total, x, lower, dx), trilinear(thin, x, lower, dx), level, thin_level,
                            has_thin)
        if base_level - trilinear(base, x, lower, dx) < outer:
            n += 1
    out[t] = wp.where(n == 3, 1, 0)


@wp.kernel
def enclosed_volume(verts: wp.array(dtype=wp.vec3), tris: wp.array(dtype=wp.int32), origin: wp.vec3,
                    out: wp.array(dtype=wp.float64)):
    """Signed volume of a closed triangle mesh: Σ (a·(b×c))/6, relative to ``origin`` (less cancellation)."""
    t = wp.tid()
    a = verts[tris[3 * t]] - origin
    b = verts[tris[3 * t + 1]] - origin
    c = verts[tris[3 * t + 2]] - origin
    wp.atomic_add(out, 0, wp.float64(wp.dot(a, wp.cross(b, c)) / 6.0))


@dataclass
class Surface:
    """A reconstructed surface: triangle mesh [m] and how its level was chosen.

    ``vertices`` (V, 3) float32 [m], ``faces`` (F, 3) int32 (counter-clockwise seen from
    outside: the enclosed volume is positive), ``level`` the iso-value of φ [1],
    ``volume`` the enclosed volume [m³], ``target_volume`` Σ m/ρ of the particles [m³];
    ``on_base`` (F,) bool for a layer meshed by ``surface_on``: the faces of its inner face,
    which coincide with the base's surface (a renderer leaves them out: there the ice meets
    the bark, not air). ``reconstructed_volume`` [m³]: for a smoothed mesh (``smoothing.taubin``,
    which gives the mesh ``target_volume`` back), the volume the level set enclosed before, i.e.
    what the reconstruction itself achieved; None for a mesh straight from the level set.
    On the device path (``Reconstructor(steps="device")``) a surface may hold device arrays instead:
    ``vertices`` (V,) vec3, ``faces`` (3F,) int32, ``on_base`` (F,) int32; ``host()`` copies it to the host.
    """

    vertices: np.ndarray
    faces: np.ndarray
    level: float
    volume: float
    target_volume: float
    particles: int
    voxel: float
    on_base: np.ndarray | None = None
    reconstructed_volume: float | None = None

    def host(self) -> Surface:
        """The surface with host arrays (one copy of a device mesh; itself when already on the host)."""
        if isinstance(self.vertices, np.ndarray):
            return self
        flags = None if self.on_base is None else self.on_base.numpy().astype(bool)
        return replace(self, vertices=self.vertices.numpy().reshape(-1, 3).astype(np.float32),
                       faces=self.faces.numpy().reshape(-1, 3).astype(np.int32), on_base=flags)

    @property
    def level_set_volume(self) -> float:
        """The volume the reconstruction's level set enclosed [m³] (before any smoothing)."""
        return self.volume if self.reconstructed_volume is None else self.reconstructed_volume


def empty_surface(target_volume: float = 0.0, voxel: float = 0.0) -> Surface:
    return Surface(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), 0.0, 0.0, target_volume, 0, voxel)


class Reconstructor:
    """Anisotropic-kernel surfaces of particle sets (module docs).

    ``radius`` h [m]: the neighbourhood and kernel support (twice the particle spacing
    is Yu & Turk's choice); ``voxel`` [m]: the grid spacing; ``max_nodes``: the most grid
    nodes along an axis (the voxel grows when a cloud is larger); ``refine``: mesh-volume
    corrections of the level at most, stopping once the enclosed volume is within
    ``tolerance`` (relative) of the particles'; ``compact``: the fill φ at which a layer meshed
    by ``surface_on`` counts as solid, its porous part pressed onto the base (``compacted``;
    0 = not compacted); ``up``: the direction against gravity (compaction never moves ice along it);
    ``steps``: ``"device"``: the points are uploaded once (float32), the grid's bounds found there, and
    compaction's and the thin features' neighbour queries run as Warp kernels (``neighbours``), so the
    layer's points never come back; ``"host"``: float64 host arrays, those queries by
    ``scipy.spatial.cKDTree``, the path the device one is tested against (``tests/test_surface_device.py``).
    """

    #: Warp's marching-cubes table winds triangles clockwise seen from where φ exceeds the
    #: level (its enclosed volume comes out negative): faces are reversed to face outwards
    _winding = -1.0
    #: support a of the thin-feature field over h: 4 particle radii at the default h = 6, so that two
    #: drops one link apart (1.5 diameters, the FLIP icicle scene's contact distance) each still give
    #: 0.63 of their peak halfway between them; at a = h/2, exactly one link, 0.42, and the FLIP
    #: icicles' chains broke where their drops were that far apart
    thin_support = 2.0 / 3.0

    def __init__(self, radius: float, voxel: float, *, device="cpu", lam: float = 0.9, n_eps: int = 25,
                 k_r: float = 4.0, max_nodes: int = 512, refine: int = 8, tolerance: float = 1e-2,
                 compact: float = 0.0, up=(0.0, 1.0, 0.0), steps: str = "device"):
        if radius <= 0 or voxel <= 0:
            raise ValueError(f"radius ({radius}) and voxel ({voxel}) must be positive")
        self.h, self.voxel, self.device = float(radius), float(voxel), wp.get_device(device)
        self.lam, self.n_eps, self.k_r, self.max_nodes, self.refine = lam, n_eps, k_r, max_nodes, refine
        self.tolerance, self.compact = tolerance, compact
        if steps not in ("device", "host"):
            raise ValueError(f"steps must be 'device' or 'host', not {steps!r}")
        self.steps = steps
        self.up = np.asarray(up, float) / np.linalg.norm(up)
        #: when a dict: seconds per phase of the last calls are added to it, the device synchronised
        #: after each phase (``benchmarks/bench_surface.py``); ``None`` (default): no synchronisation
        self.timings: dict[str, float] | None = None
        self._open: list[list] = []  # [name, time of the phases nested in it [s]] of each open phase
        self._hash_grids: dict[tuple, wp.HashGrid] = {}

    @contextmanager
    def _phase(self, name: str):
        if self.timings is None:
            yield
            return
        wp.synchronize_device(self.device)
        t0 = time.perf_counter()
        self._open.append([name, 0.0])
        try:
            yield
        finally:
            wp.synchronize_device(self.device)
            spent = time.perf_counter() - t0
            key = " / ".join(n for n, _ in self._open)  # a nested phase is named after the ones around it
            inner = self._open.pop()[1]
            if self._open:
                self._open[-1][1] += spent
            # a phase's own time, its nested phases' left out: the phases add up to the whole
            self.timings[key] = self.timings.get(key, 0.0) + spent - inner

    def hash_grid(self, x: wp.array, span, radius: float) -> wp.HashGrid:
        """A ``wp.HashGrid`` built over the points ``x`` for queries of ``radius`` [m], their bounding box
        measuring ``span`` (3,) [m].

        It has a cell of side ``radius`` per ``radius`` of the box along each axis (at most 256, and 2²⁴
        cells in all): a hash grid smaller than the box folds distant cells onto one bucket, and every
        query then reads the points of all of them."""
        dims = np.clip(np.ceil(np.asarray(span, float) / radius).astype(int) + 1, 1, 256)
        while dims.prod() > 1 << 24:
            dims = np.maximum(dims // 2, 1)
        key = tuple(int(d) for d in dims)
        grid = self._hash_grids.get(key)
        if grid is None:  # kept: a hash grid of these dimensions is rebuilt, not allocated, next time
            grid = self._hash_grids[key] = wp.HashGrid(*key, device=self.device)
        grid.build(x, radius)
        return grid

    def kernels(self, x: wp.array, span):
        """Smoothed centres, G matrices, reaches [m] and neighbour counts of the points ``x``, whose bounding
        box measures ``span`` (3,) [m]."""
        n, dev = x.shape[0], self.device
        grid = self.hash_grid(x, span, self.h)
        centre = wp.empty(n, dtype=wp.vec3, device=dev)
        G = wp.empty(n, dtype=wp.mat33, device=dev)
        reach = wp.empty(n, dtype=wp.vec3, device=dev)
        nb = wp.empty(n, dtype=wp.int32, device=dev)
        wp.launch(anisotropy, dim=n, inputs=[grid.id, x, self.h, self.lam, self.n_eps, self.k_r, centre, G, reach, nb],
                  device=dev)
        return centre, G, reach, nb

    def grid(self, *point_sets: np.ndarray):
        """``(lower [m], voxel [m], shape)`` of a node grid padded past every kernel around the points."""
        pad = self.h * self.k_r ** (2.0 / 3.0)  # the longest semi-axis a stretched kernel can have
        lo, hi = self.bounding_box(*point_sets)
        lo, hi = lo - pad, hi + pad
        dx = max(self.voxel, float((hi - lo).max()) / (self.max_nodes - 4))
        lo = np.floor(lo / dx) * dx  # nodes on one lattice of dx: a base splatted on two frames' grids agrees
        shape = tuple(int(v) for v in np.ceil((hi - lo) / dx).astype(int) + 3)
        return lo - dx, dx, shape

    def bounding_box(self, *point_sets) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` (3,) float64 [m] of the non-empty point sets: host arrays on the host, device
        arrays on the device (``bounds``, one read-back)."""
        sets = [p for p in point_sets if len(p)]
        if not any(isinstance(p, wp.array) for p in sets):
            pts = np.concatenate(sets)
            return pts.min(axis=0).astype(np.float64), pts.max(axis=0).astype(np.float64)
        box = wp.array([np.inf] * 3 + [-np.inf] * 3, dtype=float, device=self.device)
        for p in sets:
            wp.launch(bounds, dim=len(p), inputs=[self.upload(p), box], device=self.device)
        box = box.numpy().astype(np.float64)
        return box[:3], box[3:]

    def splat_field(self, points: np.ndarray, volumes: np.ndarray, lower, dx: float, shape) -> wp.array:
        """φ of the points on the node grid ``(lower, dx, shape)`` (zero without points)."""
        return self.splat_counted(points, volumes, lower, dx, shape)[0]

    def splat_counted(self, points: np.ndarray, volumes: np.ndarray, lower, dx: float, shape):
        """``(φ, neighbour counts (N,) int32 on the device)`` of the points on the node grid ``(lower, dx,
        shape)``; the counts are the points within h of each (itself included), Yu & Turk's test of an
        isolated particle (read back only by the caller that needs them)."""
        with self._phase("upload"):
            field = wp.zeros(shape, dtype=float, device=self.device)
            if not len(points):
                return field, wp.zeros(0, dtype=wp.int32, device=self.device)
            x, vol = self.upload(points), self.upload(volumes, float)
        with self._phase("neighbourhoods + anisotropy"):
            centre, G, reach, nb = self.kernels(x, self.span(points, dx, shape))
        with self._phase("splat"):
            wp.launch(splat, dim=len(points), inputs=[centre, G, reach, vol, wp.vec3(*lower), dx, field],
                      device=self.device)
        return field, nb

    def upload(self, a, dtype=wp.vec3) -> wp.array:
        """A host array as a float32 device array of ``dtype`` (a device array as it is)."""
        if isinstance(a, wp.array):
            return a
        return wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=dtype, device=self.device)

    @staticmethod
    def span(points, dx: float, shape) -> np.ndarray:
        """(3,) [m]: the points' bounding box (host points) or the grid's, which holds them (device points)."""
        if isinstance(points, wp.array):
            return dx * np.asarray(shape, float)
        return np.ptp(points, axis=0)

    def thin_points(self, x: wp.array, vol: wp.array, neighbours: wp.array, dx: float, shape):
        """``(the points of thin features (M,) vec3 [m], their volume [m³])`` on the device: ``thin_features``
        as Warp kernels (``neighbours.near_flagged``, ``neighbours.select``)."""
        a = self.thin_support * self.h
        lone, n_lone = flag_at_most(neighbours, self.n_eps)
        if n_lone == 0:
            return x[:0], 0.0
        grid = self.hash_grid(x, self.span(x, dx, shape), a)
        return select(near_flagged(grid, x, lone, a), x, vol)

    def thin_features(self, points: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
        """(N,) bool: the points of thin features: those with at most N_ε neighbours within h (Yu & Turk's
        isolated particles: a lone frozen drop, an icicle one or two drops thick) and every point within the
        thin field's support a of one, so that an icicle's drops next to the ice it hangs from, which count
        that ice among their neighbours, stay joined to it."""
        from scipy.spatial import cKDTree

        lone = neighbours <= self.n_eps
        if not lone.any():
            return lone
        a = self.thin_support * self.h
        d, _ = cKDTree(points[lone]).query(points, distance_upper_bound=a)
        return lone | (d < a)

    def thin_field(self, points: np.ndarray, lower, dx: float, shape) -> wp.array:
        """The thin-feature field F of the points (N, 3) [m] on the node grid: Σ_i (1 − |x − x_i|²/a²)³ / B_i,
        spherical kernels of support a = ``thin_support`` · h (past a neighbour one link away),
        each normalised by its own neighbourhood's sum B_i (``thin_blobs``; Shepard 1968), so that F is about 1
        at every point and falls off over a: one level τ of F gives a chain, a pair of chains and a lone
        frozen drop each about its own volume [1]."""
        a = self.thin_support * self.h
        dev = self.device
        n = len(points)
        x = self.upload(points)
        grid = self.hash_grid(x, self.span(points, dx, shape), a)
        G = wp.empty(n, dtype=wp.mat33, device=dev)
        reach = wp.empty(n, dtype=wp.vec3, device=dev)
        vol = wp.empty(n, dtype=float, device=dev)
        wp.launch(thin_blobs, dim=n, inputs=[grid.id, x, a, G, reach, vol], device=dev)
        field = wp.zeros(shape, dtype=float, device=dev)
        wp.launch(splat, dim=n, inputs=[x, G, reach, vol, wp.vec3(*lower), dx, field], device=dev)
        return field

    def field(self, points: np.ndarray, volumes: np.ndarray):
        """φ on a padded node grid around the points: ``(field, lower [m], voxel [m])``."""
        lower, dx, shape = self.grid(points)
        return self.splat_field(points, volumes, lower, dx, shape), lower, dx

    def _mesh(self, field, lower, dx, level):
        hi = lower + dx * (np.asarray(field.shape) - 1)
        with self._phase("marching cubes"):
            verts, tris = IsoSurfaceMarchingCubes.extract(field, float(level), lower=wp.vec3(*lower),
                                                          upper=wp.vec3(*hi))
        if self.timings is not None:
            self.timings["marching-cubes passes"] = self.timings.get("marching-cubes passes", 0) + 1
        with self._phase("mesh volume"):
            vol = wp.zeros(1, dtype=wp.float64, device=self.device)
            if tris.shape[0]:
                wp.launch(enclosed_volume, dim=tris.shape[0] // 3,
                          inputs=[verts, tris, wp.vec3(*(0.5 * (lower + hi))), vol], device=self.device)
            volume = float(vol.numpy()[0]) * self._winding
        return verts, tris, volume

    def _histogram(self, field, mask=None, mask_level: float = 0.0):
        """``(max, counts)`` of φ over the nodes (those where ``mask`` < ``mask_level`` when given)."""
        with self._phase("histogram"):
            fmax = wp.zeros(1, dtype=float, device=self.device)
            wp.launch(field_max, dim=field.shape, inputs=[field, fmax], device=self.device)
            hist = wp.zeros(HIST_BINS, dtype=wp.int32, device=self.device)
            wp.launch(histogram, dim=field.shape, inputs=[field, fmax, mask if mask is not None else field,
                                                          float(mask_level), int(mask is not None), hist],
                      device=self.device)
            return float(fmax.numpy()[0]), hist.numpy().astype(np.float64)

    @staticmethod
    def _level_for(volume, fmax, hist, dx):
        """The φ at which the nodes above it hold ``volume`` (linear inside a histogram bin)."""
        width = fmax / len(hist)
        above = np.cumsum(hist[::-1])[::-1] * dx**3  # above[b]: volume of the nodes with φ >= b·width
        b = int(np.searchsorted(-above, -volume, side="left"))  # first bin whose lower edge holds less
        b = min(max(b, 1), len(hist) - 1)
        inside = above[b - 1] - above[b]
        frac = 0.0 if inside <= 0 else (above[b - 1] - volume) / inside
        return max(width * (b - 1 + min(max(frac, 0.0), 1.0)), 1e-6 * fmax)

    def _solve(self, target: float, fmax: float, hist, dx: float, mesh_at) -> tuple:
        """The level whose mesh (``mesh_at(level) -> (verts, tris, volume)``) encloses ``target`` [m³]:
        from the histogram, then the node count's bias removed and regula falsi once bracketed."""
        c = self._level_for(target, fmax, hist, dx)
        best = (c, *mesh_at(c))
        want, vol = target, best[3]
        below, above = (None, None)  # (level, volume) with the volume above / below the target
        for _ in range(self.refine):
            if abs(best[3] - target) <= self.tolerance * target:
                break
            if vol > target:
                below = (c, vol) if below is None or c > below[0] else below
            else:
                above = (c, vol) if above is None or c < above[0] else above
            if below is not None and above is not None:  # bracketed: regula falsi on the mesh volume
                c = below[0] + (above[0] - below[0]) * (below[1] - target) / max(below[1] - above[1], 1e-30)
            else:  # the node count's bias, seen on the mesh, corrected
                want = max(want + (target - vol), 1e-3 * target)
                c = self._level_for(want, fmax, hist, dx)
            trial = (c, *mesh_at(c))
            vol = trial[3]
            if abs(vol - target) < abs(best[3] - target):
                best = trial
        return best

    def _finish(self, best, target, particles, dx, host: bool = True) -> Surface:
        """The surface of a solved level: host arrays, or (``host`` False) device arrays, faces wound outwards."""
        c, verts, tris, vol = best
        if not host:
            faces = wp.empty(tris.shape[0], dtype=wp.int32, device=self.device)
            if self._winding < 0 and tris.shape[0]:
                wp.launch(reverse_winding, dim=tris.shape[0] // 3, inputs=[tris, faces], device=self.device)
            else:
                faces = tris
            return Surface(verts, faces, float(c), vol, target, particles, dx)
        with self._phase("mesh to host"):
            faces = tris.numpy().reshape(-1, 3)
            if self._winding < 0:
                faces = faces[:, ::-1].copy()
            return Surface(verts.numpy(), np.ascontiguousarray(faces, dtype=np.int32), float(c), vol, target,
                           particles, dx)

    def inputs(self, points, volumes) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) and volumes (N,) as host arrays: float64 on the host path (scipy's and numpy's steps),
        as given (float32 from a run's file) on the device path, which uploads them as float32."""
        dtype = np.float64 if self.steps == "host" else None
        return np.asarray(points, dtype=dtype).reshape(-1, 3), np.asarray(volumes, dtype=dtype).reshape(-1)

    def surface(self, points: np.ndarray, volumes: np.ndarray, host: bool = True) -> Surface:
        """The closed surface of the points ``(N, 3)`` [m] enclosing their volume Σ ``volumes`` [m³]
        (``host`` False: left on the device, ``Surface.host``)."""
        points, volumes = self.inputs(points, volumes)
        target = float(volumes.sum(dtype=np.float64))
        if len(points) == 0:
            return empty_surface(target, self.voxel)
        if self.steps == "device":  # uploaded once; the grid from their bounds on the device
            with self._phase("upload"):
                points, volumes = self.upload(points), self.upload(volumes, float)
        field, lower, dx = self.field(points, volumes)
        fmax, hist = self._histogram(field)
        best = self._solve(target, fmax, hist, dx, lambda c: self._mesh(field, lower, dx, c))
        return self._finish(best, target, len(points), dx, host)

    def compacted(self, points, base, base_volumes: np.ndarray, phi: wp.array, lower, dx: float, shape=None):
        """The layer's points (N, 3) [m] moved along the base's normal to the height of the solid below them.

        Each point's foot b is its nearest base sample moved half the base's lattice spacing
        d = ∛(median base volume) towards it (the bark); its height h above b becomes
        ∫₀ʰ min(1, φ/``compact``) ds along the normal (``compact_on_base``), ``phi`` the layer's own
        field: a porous column shrinks to the thickness of the solid it holds, a full one (φ ≥
        ``compact``) keeps its shape. Points within d/2 of a base sample stay. The move's upward part
        (along ``up``) is dropped: the porous deposit that compaction closes is rain that froze where
        it landed, on the upper side; ice below the branch hangs from it (icicles, frozen pendant drops),
        and pressed onto the bark it would be lifted onto the underside. Beside the branch the move is
        sideways and kept; below it, only its sideways part.
        On the device path (``steps="device"``) ``points`` and ``base`` may be device arrays and the result
        stays on the device (the nearest sample by ``neighbours.nearest``); on the host path, a host array.
        """
        d = float(np.median(np.cbrt(base_volumes)))
        dev = self.device
        x = self.upload(points)
        if self.steps == "device":
            b = self.upload(base)
            span = dx * np.asarray(shape, float)
            # cells of 2h, first query radius h: where the bark is farther than h, the growing queries visit
            # fewer cells than over cells of h (compaction's step in benchmarks/bench_surface.py)
            idx, dist = nearest(self.hash_grid(b, span, 2.0 * self.h), b, x, self.h, float(np.linalg.norm(span)))
            foot = wp.empty_like(x)
            wp.launch(foot_on_base, dim=x.shape[0], inputs=[x, b, idx, dist, d, foot], device=dev)
        else:
            from scipy.spatial import cKDTree

            dist, idx = cKDTree(base).query(points)
            n = (points - base[idx]) / np.maximum(dist, 1e-30)[:, None]
            foot = self.upload(np.where((dist > 0.5 * d)[:, None], base[idx] + 0.5 * d * n, points))
        out = wp.empty_like(x)
        wp.launch(compact_on_base, dim=x.shape[0],
                  inputs=[x, foot, phi, wp.vec3(*lower), dx, float(self.compact), wp.vec3(*self.up), out], device=dev)
        return out if self.steps == "device" else out.numpy().astype(np.float64)

    def base_key(self, base: np.ndarray, base_volumes: np.ndarray, dx: float) -> str:
        """A key of a base's mesh and level on grids of voxel ``dx`` (``surface_on``'s ``solids``): a hash of
        its samples, their volumes and every setting the level depends on."""
        digest = hashlib.blake2b(digest_size=16)
        for a in (base, base_volumes):
            digest.update(np.ascontiguousarray(a).tobytes())
        digest.update(repr((dx, self.h, self.lam, self.n_eps, self.k_r, self.refine, self.tolerance,
                            str(self.device))).encode())
        return digest.hexdigest()

    def surface_on(self, points: np.ndarray, volumes: np.ndarray, base: np.ndarray,
                   base_volumes: np.ndarray, host: bool = True, solids: dict | None = None) -> tuple[Surface, Surface]:
        """Surfaces of a layer grown on a base (ice on the branch): ``(layer, base)``.

        The base is meshed alone, at the level c_b that encloses Σ ``base_volumes``. The
        layer is the part of {φ_layer + φ_base ≥ c} outside the base {φ_base ≥ c_b}, c solved
        so that it encloses Σ ``volumes``: the field ψ = min(φ_layer + φ_base − c, c_b − φ_base)
        at level 0 (module docs, porosity). Its inner face is the base's surface, so the layer
        sits on the base instead of floating where the porous cloud happens to be densest.
        Thin features (the layer's points with at most N_ε neighbours, Yu & Turk's isolated
        particles) are kept in place by compaction and added as the level set {F ≥ τ} of their own
        normalised field (``thin_field``), τ solved for their own volume: ψ = min(max(φ_layer + φ_base
        − c, (c/τ)(F − τ)), c_b − φ_base), c then solved for the whole layer's volume (module docs).
        ``host`` False: the layer is left on the device (``Surface.host``), the base is always a host copy.
        ``solids``: a cache of the base's ``(level, surface)`` by ``base_key``, so that a branch that stays the
        same is meshed once per run: the grid's nodes lie on one lattice of the voxel (``grid``), so the
        base's field, splatted again on a later frame's larger grid (it is needed there for ψ), is the same
        at every node, and so are its level set and its mesh.
        """
        points, volumes = self.inputs(points, volumes)
        base, base_volumes = self.inputs(base, base_volumes)
        if len(points) == 0 or len(base) == 0:
            return self.surface(points, volumes, host), self.surface(base, base_volumes)
        on_device = self.steps == "device"
        if on_device:  # uploaded once; the grid from their bounds on the device
            with self._phase("upload"):
                x, vol, base_x = self.upload(points), self.upload(volumes, float), self.upload(base)
            lower, dx, shape = self.grid(x, base_x)
        else:
            x, vol, base_x = points, volumes, base
            lower, dx, shape = self.grid(points, base)
        with self._phase("solid: field"):
            phi_b = self.splat_field(base_x, base_volumes, lower, dx, shape)
        target_b = float(base_volumes.sum(dtype=np.float64))
        key = self.base_key(base, base_volumes, dx) if solids is not None else None
        if key in (solids or {}):
            c_b, base_surface = solids[key]
        else:
            with self._phase("solid: level and mesh"):
                fmax, hist = self._histogram(phi_b)
                best_b = self._solve(target_b, fmax, hist, dx, lambda c: self._mesh(phi_b, lower, dx, c))
                c_b, base_surface = best_b[0], self._finish(best_b, target_b, len(base), dx)
            if solids is not None:
                solids[key] = (c_b, base_surface)
        if self.compact:
            with self._phase("compaction"):
                x = self.compacted(x, base_x, base_volumes,
                                   self.splat_field(x, vol, lower, dx, shape), lower, dx, shape)
        with self._phase("layer: field"):
            phi, nb = self.splat_counted(x, vol, lower, dx, shape)
        with self._phase("thin features"):
            if on_device:
                thin_x, thin_volume = self.thin_points(self.upload(x), self.upload(vol, float), nb, dx, shape)
                has_thin = int(thin_x.shape[0] > 0)
            else:
                thin = self.thin_features(x, nb.numpy())
                thin_x, thin_volume, has_thin = x[thin], float(volumes[thin].sum()), int(thin.any())
            psi = wp.empty(shape, dtype=float, device=self.device)
            F, tau = phi, 1.0  # no thin features: F unused (has_thin = 0)
            if has_thin:
                F = self.thin_field(thin_x, lower, dx, shape)
                fmax, hist = self._histogram(F, phi_b, c_b)

                def thin_at(t):
                    wp.launch(layer_outside_base, dim=shape, inputs=[F, F, phi_b, float(t), 1.0, 0, float(c_b), psi],
                              device=self.device)
                    return self._mesh(psi, lower, dx, 0.0)

                tau = self._solve(thin_volume, fmax, hist, dx, thin_at)[0]
        with self._phase("layer: level and mesh"):
            wp.launch(add_fields, dim=shape, inputs=[phi, phi_b], device=self.device)  # φ_layer + φ_base
            total = phi
            fmax, hist = self._histogram(total, phi_b, c_b)

            def mesh_at(c):
                wp.launch(layer_outside_base, dim=shape, inputs=[total, F, phi_b, float(c), float(tau), has_thin,
                                                                 float(c_b), psi], device=self.device)
                return self._mesh(psi, lower, dx, 0.0)

            target = float(volumes.sum(dtype=np.float64))
            best = self._solve(target, fmax, hist, dx, mesh_at)
            layer = self._finish(best, target, len(points), dx, host)
            c, verts, tris = best[:3]
            flag = wp.zeros(tris.shape[0] // 3, dtype=wp.int32, device=self.device)
            if tris.shape[0]:
                wp.launch(faces_on_base, dim=tris.shape[0] // 3,
                          inputs=[verts, tris, total, F, phi_b, float(c), float(tau), has_thin, float(c_b),
                                  wp.vec3(*lower), dx, flag], device=self.device)
            layer.on_base = flag.numpy().astype(bool) if host else flag
        return layer, base_surface
