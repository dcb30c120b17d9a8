"""The heat conduction draws from held cells and held walls: the energy ledger's conduction term.

Conduction moves heat between free cells (that sum cancels) and across the links from a
free cell to a held cell or a held wall (a reservoir). Over one θ-scheme substep the heat
a free cell i receives through its held links is

    Q_i = C_cell · s · Σ_links w · (T_held − [θ·T_i' + (1 − θ)·T_i]),   s = a·dt/h²,

with the solver's own link weights (``face_link``: 1 to a held cell, 1/θ_φ to a held cell
with the sub-cell boundary, 2 to a held wall half a cell away) and T_i = T_i' − δ_i the value
before the substep. It is evaluated from the discrete link fluxes, not from the change of
the free cells, so that the energy ledger's residual also sees the solver's own error
(the CG tolerance). Explicit Euler's fluxes are those at the current T, evaluated before each substep (θ = 1 there).
"""

from __future__ import annotations

import warp as wp

from .links import face_link


@wp.kernel
def held_link_heat(T: wp.array3d(dtype=wp.float32), delta: wp.array3d(dtype=wp.float32),
                   theta_now: wp.array(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8),
                   phi: wp.array3d(dtype=wp.float32), subcell: int, held: int, T_wall: float,
                   C_s: float, out: wp.array(dtype=wp.float64)):
    i, j, k = wp.tid()
    if fixed[i, j, k] != wp.uint8(0):
        return
    theta = theta_now[0]
    Ti = T[i, j, k] - (1.0 - theta) * delta[i, j, k]  # θ-weighted value over the substep
    q = float(0.0)
    for f in range(6):
        link = face_link(fixed, phi, subcell, held, i, j, k, f)
        if link[1] == 0.0:  # a held value across: a held cell, or a held wall
            axis = f // 2
            c = wp.vec3i(i, j, k)
            c[axis] = c[axis] + 2 * (f % 2) - 1
            Tj = T_wall
            if c[axis] >= 0 and c[axis] < fixed.shape[axis]:
                Tj = T[c[0], c[1], c[2]]
            q += link[0] * (Tj - Ti)
    if q != 0.0:
        wp.atomic_add(out, 0, wp.float64(C_s) * wp.float64(q))
