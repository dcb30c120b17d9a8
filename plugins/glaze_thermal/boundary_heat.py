"""The heat conduction draws from held cells and held walls: the energy ledger's conduction term.

Conduction moves heat between free cells (that sum cancels) and across the links from a
free cell to a held cell or a held wall (a reservoir). Over one θ-scheme substep the heat
a free cell i receives through its held links is

    Q_i = C_cell · s · Σ_links w · (T_held − [θ·T_i' + (1 − θ)·T_i]),   s = a·dt/h²,

with the link weights of the solver (1 to a held cell, 1/θ_φ to a held cell with the
sub-cell boundary, 2 to a held wall half a cell away) and T_i = T_i' − δ_i the value
before the substep. It is evaluated from the discrete link fluxes, not from the change of
the free cells, so that the energy ledger's residual also sees the solver's own error
(the CG tolerance). Explicit Euler's fluxes are those at the current T, evaluated before each substep (θ = 1 there).
"""

from __future__ import annotations

import warp as wp

from .conduction import THETA_MIN


@wp.kernel
def held_link_heat(T: wp.array3d(dtype=wp.float32), delta: wp.array3d(dtype=wp.float32),
                   theta_now: wp.array(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8),
                   phi: wp.array3d(dtype=wp.float32), subcell: int, held: int, T_wall: float,
                   C_s: float, out: wp.array(dtype=wp.float64)):
    i, j, k = wp.tid()
    if fixed[i, j, k] != wp.uint8(0):
        return
    nx = T.shape[0]
    ny = T.shape[1]
    nz = T.shape[2]
    theta = theta_now[0]
    Ti = T[i, j, k] - (1.0 - theta) * delta[i, j, k]  # θ-weighted value over the substep
    q = float(0.0)
    for axis in range(3):
        n = nx
        if axis == 1:
            n = ny
        if axis == 2:
            n = nz
        for side in range(2):
            step = 2 * side - 1
            ii = i
            jj = j
            kk = k
            if axis == 0:
                ii = i + step
            if axis == 1:
                jj = j + step
            if axis == 2:
                kk = k + step
            qq = ii
            if axis == 1:
                qq = jj
            if axis == 2:
                qq = kk
            if qq >= 0 and qq < n:
                if fixed[ii, jj, kk] != wp.uint8(0):
                    wgt = float(1.0)
                    if subcell != 0:
                        pi = phi[i, j, k]
                        pj = phi[ii, jj, kk]
                        th = float(1.0)
                        if pi < 0.0 and pj > 0.0:
                            th = wp.clamp(pi / (pi - pj), THETA_MIN, 1.0)
                        wgt = 1.0 / th
                    q += wgt * (T[ii, jj, kk] - Ti)
            elif held != 0 and n > 1:
                q += 2.0 * (T_wall - Ti)
    if q != 0.0:
        wp.atomic_add(out, 0, wp.float64(C_s) * wp.float64(q))
