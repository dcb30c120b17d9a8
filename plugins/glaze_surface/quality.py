"""How smooth a reconstructed surface is: measures that tell a clear glaze layer from a chain of blobs.

- ``components``: connected pieces of the mesh (faces sharing edges); a layer on a branch is one.
- ``largest_share``: the largest piece's share of the enclosed volume [1].
- ``mean_abs_curvature`` [1/m]: the area-weighted mean of the absolute mean curvature |H|, from
  the discrete integral ∫|H| dA = ½ Σ_e |θ_e| ℓ_e over the mesh's edges (θ_e the angle between
  the normals of the two faces of edge e, ℓ_e its length; Meyer, Desbrun, Schröder & Barr 2003,
  "Discrete differential-geometry operators for triangulated 2-manifolds", Visualization and
  Mathematics III, 35–57) divided by the area. A sphere of radius R gives 1/R; a bubbly surface of
  small blobs many times the 1/R of its smooth envelope.
- ``area_per_volume`` [1/m]: the outer area (faces on the base left out) over the enclosed volume;
  a layer of thickness t on a wide base has about 1/t, blobs of radius a 3/a.
"""

from __future__ import annotations

import numpy as np

from .reconstruct import Surface


def smoothness(s: Surface) -> dict[str, float]:
    """The measures of the module docs for one closed surface (zeros for an empty one)."""
    import trimesh

    if len(s.faces) == 0:
        return {"components": 0, "largest_share": 0.0, "mean_abs_curvature": 0.0, "area_per_volume": 0.0}
    m = trimesh.Trimesh(s.vertices.astype(np.float64), s.faces, process=False)
    labels = trimesh.graph.connected_component_labels(m.face_adjacency, node_count=len(m.faces))
    tri = m.triangles - m.triangles.mean(axis=(0, 1))
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    per = np.bincount(labels, weights=signed)
    edges = m.face_adjacency_edges
    lengths = np.linalg.norm(m.vertices[edges[:, 0]] - m.vertices[edges[:, 1]], axis=1)
    total_h = 0.5 * float(np.sum(np.abs(m.face_adjacency_angles) * lengths))
    outer = m.area_faces if s.on_base is None else m.area_faces[~s.on_base]
    vol = float(signed.sum())
    return {"components": int(labels.max() + 1), "largest_share": float(per.max() / vol) if vol > 0 else 0.0,
            "mean_abs_curvature": total_h / float(m.area), "area_per_volume": float(outer.sum()) / vol if vol > 0
            else 0.0}
