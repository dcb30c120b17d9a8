"""Volume-keeping smoothing of a reconstructed mesh: Taubin's λ|μ filter, then a normal offset to the volume.

Taubin's filter (Taubin, G. 1995, "A signal processing approach to fair surface design",
SIGGRAPH '95, 351–358) alternates a Laplacian step of +λ and one of μ < −λ: the voxel-scale
ripples of marching cubes and the bumps of single particles are damped while the shape at
larger scales is not shrunk, as plain Laplacian smoothing would. Vertices only move, so the
mesh stays closed and manifold. What little volume the filter changes is given back by moving
every free vertex along its normal by δ = (V_target − V)/A (A the area of the faces that
move), twice, so that the mesh again encloses the particles' volume. Vertices of the faces
on the base (ice on the branch) stay where they are: they lie on the bark.

The offset is restoration, not reconstruction: each pass moves a vertex at most one voxel
(``Surface.voxel``) and never past the target volume (δ found by bisection where the first-order
step would overshoot). Where the level set holds far less than its particles' volume (a coat of
layer growth's deposits thinner than a voxel, which marching cubes keeps only as fragments), an
unbounded δ would blow those fragments up into a shape many times the scene (1.7e9 times the
deposits' volume on a test slab); the fragments then grow by at most two voxels towards the
target, and ``level_set_volume``/``target_volume`` says how much the level set missed.
"""

from __future__ import annotations

import numpy as np

from .reconstruct import Surface


def _umbrella(vertices: np.ndarray, edges: np.ndarray, degree: np.ndarray) -> np.ndarray:
    """The umbrella Laplacian: each vertex's mean neighbour minus itself [m]."""
    acc = np.zeros_like(vertices)
    np.add.at(acc, edges[:, 0], vertices[edges[:, 1]])
    np.add.at(acc, edges[:, 1], vertices[edges[:, 0]])
    return acc / np.maximum(degree, 1)[:, None] - vertices


def _volume(v: np.ndarray, f: np.ndarray) -> float:
    t = v[f] - v.mean(axis=0)
    return float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2]))) / 6.0


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted unit vertex normals and the faces' area vectors (½ (b−a)×(c−a)) [m²]."""
    fn = 0.5 * np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1), 1e-30)[:, None], fn


def _offset(v0: float, volume_at, target: float, area: float, voxel: float) -> float:
    """The normal offset δ [m] of one restoring pass (module docs): (V_target − V)/A, at most one voxel either way,
    and where the mesh would pass its target volume on the way (a fragment far smaller than its volume grows faster
    than A·δ), the δ that reaches it, by bisection; ``v0`` the volume now [m³], ``volume_at(δ)`` the volume once
    every free vertex has moved δ along its normal [m³]."""
    delta = (target - v0) / area
    if voxel > 0:
        delta = float(np.clip(delta, -voxel, voxel))
    if (volume_at(delta) - target) * (v0 - target) >= 0.0:
        return delta  # still short of the target (or on it): the whole step
    lo, hi = 0.0, delta
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if (volume_at(mid) - target) * (v0 - target) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def taubin(s: Surface, iterations: int = 10, lam: float = 0.5, mu: float = -0.53) -> Surface:
    """The surface smoothed by ``iterations`` λ|μ passes, its enclosed volume restored (module docs)."""
    if len(s.faces) == 0 or iterations <= 0:
        return s
    v = s.vertices.astype(np.float64)
    f = s.faces
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    degree = np.bincount(e.ravel(), minlength=len(v)).astype(np.float64)
    free = np.ones(len(v), bool)
    if s.on_base is not None:
        free[f[s.on_base].ravel()] = False
    w = free[:, None].astype(np.float64)
    for _ in range(iterations):
        v = v + lam * w * _umbrella(v, e, degree)
        v = v + mu * w * _umbrella(v, e, degree)
    target = s.target_volume if s.target_volume > 0 else s.volume
    for _ in range(2):
        vn, fn = _vertex_normals(v, f)
        moving = free[f].any(axis=1)
        area = float(np.linalg.norm(fn[moving], axis=1).sum())
        if area <= 0:
            break
        step = w * vn
        v = v + step * _offset(_volume(v, f), lambda d, v=v, step=step: _volume(v + d * step, f), target, area,
                               s.voxel)
    return Surface(v.astype(np.float32), s.faces, s.level, _volume(v, f), s.target_volume, s.particles, s.voxel,
                   s.on_base, s.level_set_volume)
