"""The link weights of conduction's 7-point stencil: what lies across each face of a free cell.

One ``@wp.func`` shared by the conduction operator (:mod:`.conduction`) and the energy ledger's heat drawn
from held cells and walls (:mod:`.boundary_heat`), so that both read the same weights and neither imports
the other.
"""

from __future__ import annotations

import warp as wp

THETA_MIN = wp.constant(0.01)
"""The smallest fraction of a cell the sub-cell boundary may lie at (keeps 1/θ finite)."""


@wp.func
def face_link(fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32), subcell: int, held: int,
              i: int, j: int, k: int, f: int) -> wp.vec2:
    """(weight, what is across) of face f (= 2·axis + side) of free cell (i, j, k), weight in units of 1/h².

    Across: 1 a free cell (weight 1), 0 a held value — a held cell (weight 1, or 1/θ with
    ``subcell``) or a held wall (weight 2: the wall is h/2 away) — and −1 nothing (an
    insulated wall, or the missing z-neighbours of a 2-D scene)."""
    axis = f // 2
    step = 2 * (f % 2) - 1
    n = fixed.shape[axis]
    c = wp.vec3i(i, j, k)
    c[axis] = c[axis] + step
    if c[axis] < 0 or c[axis] >= n:
        if held != 0 and n > 1:
            return wp.vec2(2.0, 0.0)
        return wp.vec2(0.0, -1.0)
    if fixed[c[0], c[1], c[2]] == wp.uint8(0):
        return wp.vec2(1.0, 1.0)
    wgt = float(1.0)
    if subcell != 0:
        pi = phi[i, j, k]
        pj = phi[c[0], c[1], c[2]]
        theta = float(1.0)
        if pi < 0.0 and pj > 0.0:
            theta = wp.clamp(pi / (pi - pj), THETA_MIN, 1.0)
        wgt = 1.0 / theta
    return wp.vec2(wgt, 0.0)
