"""Host-side sampling of solid objects as particles (scene builders use it).

All samplers return positions [m] as float64 arrays of shape (n, 3). ``spacing`` is
the distance between neighbouring samples (2·r_d packs particles of radius r_d edge to
edge); the outermost samples of a tube lie at ``radius − r_d`` from its axis, so the
union of the particle spheres has the nominal radius.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _frame(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n1 = np.cross(t, a)
    n1 /= np.linalg.norm(n1)
    return n1, np.cross(t, n1)


def ring_radii(radius: float, r_d: float, spacing: float, layers: int) -> list[float]:
    """Radii of the concentric sample rings of a tube: outermost radius − r_d, inwards by spacing."""
    out = []
    rho = radius - r_d
    k = 0
    while rho > 0.25 * spacing and (layers == 0 or k < layers):
        out.append(rho)
        rho -= spacing
        k += 1
    if layers == 0 or k < layers:
        out.append(0.0)
    return out


def sample_tube(a, b, radius: float, r_d: float, spacing: float, layers: int = 0) -> np.ndarray:
    """Rings of samples filling (``layers = 0``) or lining a tube from a to b (ends included)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = float(np.linalg.norm(b - a))
    if L == 0.0:
        return np.zeros((0, 3))
    t = (b - a) / L
    n1, n2 = _frame(t)
    ns = max(1, int(round(L / spacing)))
    s = (np.arange(ns) + 0.5) * (L / ns)
    pts = []
    for rho in ring_radii(radius, r_d, spacing, layers):
        m = max(1, int(round(2.0 * math.pi * rho / spacing))) if rho > 0 else 1
        th = 2.0 * math.pi * (np.arange(m) + 0.5 * (len(pts) % 2)) / m
        ring = rho * (np.cos(th)[:, None] * n1 + np.sin(th)[:, None] * n2)
        pts.append((a + s[:, None, None] * t + ring[None, :, :]).reshape(-1, 3))
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def distance_to_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance [m] of points p (n, 3) to a polyline (m, 3)."""
    d = np.full(len(p), np.inf)
    for a, b in zip(poly[:-1], poly[1:]):
        ab = b - a
        t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-30), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(p - (a + t[:, None] * ab), axis=1))
    return d


def fibonacci_sphere(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    rr = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    th = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([rr * np.cos(th), rr * np.sin(th), z], axis=1)


def sample_polyline(polylines: list[np.ndarray], radius: float, r_d: float, spacing: float,
                    layers: int = 0) -> np.ndarray:
    """Tubes along every polyline (a forked branch is several polylines sharing a point), with
    spherical joints so a bend has no gap on its outer side and rounded end caps (water can
    run round a tip and hang from it); duplicates closer than spacing/2 are merged."""
    pts = []
    for poly in polylines:
        poly = np.asarray(poly, float)
        for a, b in zip(poly[:-1], poly[1:]):
            pts.append(sample_tube(a, b, radius, r_d, spacing, layers))
        for j in poly:  # rounded joints and end caps
            for rho in ring_radii(radius, r_d, spacing, layers):
                if rho <= 0:
                    continue
                n = max(8, int(round(4.0 * math.pi * rho**2 / spacing**2)))
                pts.append(j + rho * fibonacci_sphere(n))
    p = np.concatenate(pts) if pts else np.zeros((0, 3))
    return merge_close(p, 0.5 * spacing)


def tube_estimate(length: float, radius: float, r_d: float, spacing: float, layers: int = 0) -> int:
    """How many samples :func:`sample_tube` makes for a tube of this length (before sampling it)."""
    per_ring = sum(max(1, round(2.0 * math.pi * rho / spacing)) if rho > 0 else 1
                   for rho in ring_radii(radius, r_d, spacing, layers))
    return max(1, round(length / spacing)) * per_ring


def polyline_estimate(polylines: list[np.ndarray], radius: float, r_d: float, spacing: float, layers: int = 0) -> int:
    """Samples of :func:`sample_polyline` before merging, computed without sampling: plan
    time stays bounded however long the polylines are."""
    joint = sum(max(8, round(4.0 * math.pi * rho**2 / spacing**2)) for rho in ring_radii(radius, r_d, spacing, layers)
                if rho > 0)
    n = 0
    for poly in polylines:
        poly = np.asarray(poly, float)
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        n += sum(tube_estimate(float(L), radius, r_d, spacing, layers) for L in seg if L > 0) + len(poly) * joint
    return n


def mesh_estimate(V: np.ndarray, F: np.ndarray, spacing: float, fill: bool) -> int:
    """Samples of :func:`sample_mesh` before merging (surface lattice + filled bounding box), without sampling."""
    T = V[F]
    L = np.max(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2), axis=1)
    m = np.maximum(1, np.ceil(L / spacing))
    n = float(np.sum((m + 1) * (m + 2) / 2))
    if fill:
        n += float(np.prod(np.ceil((V.max(0) - V.min(0)) / spacing)))
    return int(min(n, 2**62))


def merge_close(p: np.ndarray, tol: float) -> np.ndarray:
    """Drop points closer than tol to an earlier kept point (host, once).

    The close pairs come from a k-d tree; the sequential rule is then settled in rounds:
    a point with a kept earlier neighbour goes, one whose earlier neighbours have all gone
    stays (each round settles at least the first open point, so the result is the
    sequential one)."""
    if len(p) == 0:
        return p
    from scipy.spatial import cKDTree

    pairs = np.sort(cKDTree(p).query_pairs(tol, output_type="ndarray"), axis=1).reshape(-1, 2)
    pairs = pairs[np.sum((p[pairs[:, 0]] - p[pairs[:, 1]]) ** 2, axis=1) < tol * tol]
    earlier, later = pairs[:, 0], pairs[:, 1]
    state = np.full(len(p), -1, dtype=np.int8)  # -1 open, 0 gone, 1 kept
    while (state < 0).any():
        kept_before = np.bincount(later[state[earlier] == 1], minlength=len(p)) > 0
        open_before = np.bincount(later[state[earlier] < 0], minlength=len(p)) > 0
        undecided = state < 0
        state[undecided & kept_before] = 0
        state[undecided & ~kept_before & ~open_before] = 1
    return p[state == 1]


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of a Wavefront OBJ file (polygons fan-triangulated)."""
    verts, tris = [], []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "v":
            verts.append([float(c) for c in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(c.split("/")[0]) for c in parts[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            for k in range(1, len(idx) - 1):
                tris.append([idx[0], idx[k], idx[k + 1]])
    if not verts or not tris:
        raise ValueError(f"{path}: no vertices or faces")
    return np.asarray(verts, float), np.asarray(tris, np.int64)


def inside_mesh(p: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Parity of crossings of a +x ray (closed mesh); host, vectorised per triangle."""
    cross = np.zeros(len(p), dtype=np.int64)
    eps = 1e-12
    for a, b, c in V[F]:
        # intersect the ray p + s*(1,0,0) with the triangle (Möller–Trumbore)
        e1, e2 = b - a, c - a
        d = np.array([1.0, 0.0, 0.0])
        h = np.cross(d, e2)
        det = e1 @ h
        if abs(det) < eps:
            continue
        s = p - a
        u = (s @ h) / det
        q = np.cross(s, e1)
        v = (q @ d) / det
        t = (q @ e2) / det
        cross += ((u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)).astype(np.int64)
    return cross % 2 == 1


def sample_mesh(V: np.ndarray, F: np.ndarray, spacing: float, fill: bool = True) -> np.ndarray:
    """Samples on every triangle (area-proportional barycentric lattice) and, with ``fill``,
    on a lattice inside the closed mesh."""
    pts = []
    for a, b, c in V[F]:
        L = max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b))
        m = max(1, int(math.ceil(L / spacing)))
        for i in range(m + 1):
            for j in range(m + 1 - i):
                u, v = i / m, j / m
                pts.append(a + u * (b - a) + v * (c - a))
    surf = np.asarray(pts)
    out = [surf]
    if fill:
        lo, hi = V.min(0), V.max(0)
        axes = [np.arange(lo[d] + 0.5 * spacing, hi[d], spacing) for d in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        if len(grid):
            grid = grid + 1e-7 * np.array([0.3, 0.7, 0.1])  # keep rays off edges
            out.append(grid[inside_mesh(grid, V, F)])
    return merge_close(np.concatenate(out), 0.5 * spacing)
