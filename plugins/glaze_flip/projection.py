"""Pressure projection ∇·u = 0 on the liquid cells only (paper §3.1, incompressibility).

Discretisation (Bridson's free-surface MAC scheme with the face weights of Batty, Bertails &
Bridson 2007): unknown q = p·dt/ρ [m²/s] in every LIQUID cell; every other cell (air, an open
wall, the open part of a solid cell's face) holds q = 0 (free surface, Dirichlet). Each face f
of a liquid cell has an open fraction w_f ∈ [0, 1] (``face_weight_u/v/w`` when P2G computes the
solid's sub-cell geometry, ``solid = "levelset"``; otherwise 0 beside a solid cell or closed wall
and 1 elsewhere: the staircase). With W_c = Σ_f w_f

    (W_c + ε)·q_c − Σ_liquid nbrs w_f·q_n = −h·Σ_f w_f·u_f,out             (A q = b)

(the solid part of a face moves with the solid, 0), then u_f ← u_f − (q_hi − q_lo)/h on every
face of a liquid cell with w_f > 0, and the residual is r = −h²·(∇·u)_w. ε = 0 whenever some
liquid cell has an open face to a q = 0 cell; when none does (a closed box full of liquid:
pure Neumann, A singular) ε = 1e-6 makes A definite (a device flag set while the system is
built, no read-back). A liquid cell with no open face is decoupled (q = 0).

Cost follows the liquid: P2G gathers the liquid cells into a compact list
(``cell_liquid_list``, ``cell_liquid_slot``, ``grid_liquid_cells``); every solver kernel
is launched over min(cells, particle capacity) threads (a liquid cell holds at least one
particle), padded to 256 and capped at 2^18, and loops over the live entries with that
stride; the velocity update is
done from the list too (each liquid cell updates its low faces, and its high faces that
border air). The empty part of the box costs nothing here but zeroing ``cell_p``.

- ``projection/pcg``: Jacobi-preconditioned conjugate gradients, stopping when
  ‖r‖₂ ≤ ``tolerance``·‖b‖₂ or the RMS divergence ≤ ``absolute_tolerance`` [1/s], or after
  ``max_iterations``; the loop is a ``wp.capture_while`` on a device flag (a conditional
  node inside a CUDA graph; eager runs read the flag). Warm-started from the last
  pressure by default. After convergence the true residual b − A q is recomputed and CG
  restarted from it (``refinements`` times, default 1; ``max_iterations`` bounds the total),
  because in float32 the recursive residual drifts below the true one on large systems
  (measured: 128³ dam break, first step, relative divergence 1.3e-4 without, 2.3e-5 with).
- ``projection/jacobi``: a fixed number of weighted-Jacobi sweeps (warm-started), cheaper
  per substep and graph-friendly, leaving more divergence: the trade is reported by
  ``diagnostics()``.

Dot products are block-reduced with Warp tiles and accumulated in float64.
"""

from __future__ import annotations

import math

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams

from . import common
from .common import BLOCK, axis_step, kind_at, padded, unflatten
from .fields import FACE_FIELDS, FACE_WEIGHT_FIELDS, LIQUID, LIST_FIELDS, SOLID_CELL

EPS_DIAG = 1.0e-6

# scal slots: 0 rz, 1 pAp, 2 rz_new, 3 rz0, 4 rr, 5 bb, 6 rr_new, 7 div_sq (diagnostics)
N_SCAL = 8


class PCGParams(StageParams):
    tolerance: float = Field(1.0e-5, gt=0.0, lt=1.0, description="relative residual ‖r‖/‖b‖ at which CG stops [1]")
    absolute_tolerance: float = Field(1.0e-6, ge=0.0, le=1.0e3,
                                      description="RMS divergence at which CG stops regardless [1/s]")
    max_iterations: int = Field(500, ge=1, le=100_000, description="CG iterations at most per solve [1]")
    warm_start: bool = Field(True, description="start from the previous substep's pressure")
    refinements: int = Field(1, ge=0, le=10,
                             description="restarts from the true residual after CG converges (float32 CG's recursive "
                                         "residual drifts from the true one on large systems); each costs one pass "
                                         "when already converged [1]")


class JacobiParams(StageParams):
    iterations: int = Field(40, ge=1, le=100_000, description="weighted-Jacobi sweeps per solve [1]")
    omega: float = Field(0.9, gt=0.0, le=1.0, description="Jacobi weight ω [1]")
    warm_start: bool = Field(True, description="start from the previous substep's pressure")


@wp.func
def open_weight(kind: wp.array3d(dtype=wp.int32), ow: int, wu: wp.array3d(dtype=wp.float32),
                wv: wp.array3d(dtype=wp.float32), ww: wp.array3d(dtype=wp.float32), use_w: int, c: wp.vec3i,
                axis: int, d: int) -> float:
    """w_f of the face between cell c and its neighbour c + d·e_axis: the open fraction ``face_weight_*`` when
    the solid geometry is given (use_w), else 0 beside a solid cell or closed wall and 1 elsewhere."""
    n = c + axis_step(axis, d)
    if use_w == 0:
        if kind_at(kind, ow, n[0], n[1], n[2]) == SOLID_CELL:
            return 0.0
        return 1.0
    f = c
    if d > 0:
        f = n
    if f[axis] < 0 or f[axis] > kind.shape[axis]:
        return 0.0
    if axis == 0:
        return wu[f[0], f[1], f[2]]
    if axis == 1:
        return wv[f[0], f[1], f[2]]
    return ww[f[0], f[1], f[2]]


@wp.func
def neighbour(kind: wp.array3d(dtype=wp.int32), ow: int, offset: wp.array(dtype=wp.int32),
              q: wp.array(dtype=wp.float32),
              wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
              ww: wp.array3d(dtype=wp.float32), use_w: int,
              c: wp.vec3i, axis: int, d: int) -> wp.vec2:
    """(w_f, q_n) of cell c's neighbour c + d·e_axis: the open fraction of the face between them and the
    neighbour's unknown if it is liquid, 0 otherwise (air, or the open part of a solid cell's face)."""
    w = open_weight(kind, ow, wu, wv, ww, use_w, c, axis, d)
    if w <= 0.0:
        return wp.vec2(0.0, 0.0)
    n = c + axis_step(axis, d)
    if kind_at(kind, ow, n[0], n[1], n[2]) == LIQUID:
        flat = (n[0] * kind.shape[1] + n[1]) * kind.shape[2] + n[2]
        return wp.vec2(w, q[offset[flat]])
    return wp.vec2(w, 0.0)


@wp.func
def apply_poisson(kind: wp.array3d(dtype=wp.int32), ow: int, offset: wp.array(dtype=wp.int32),
                  x: wp.array(dtype=wp.float32), wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
                  ww: wp.array3d(dtype=wp.float32), use_w: int, c: wp.vec3i, a: int, diag: float,
                  eps: float) -> float:
    """(A x)_a = (W_c + ε)·x_a − Σ_f w_f·x_n (diag = W_c)."""
    s = diag * x[a]
    for axis in range(3):
        for d in range(2):
            nb = neighbour(kind, ow, offset, x, wu, wv, ww, use_w, c, axis, 2 * d - 1)
            s -= nb[0] * nb[1]
    return s + eps * x[a]


@wp.func
def open_flux(kind: wp.array3d(dtype=wp.int32), ow: int,
              wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
              ww: wp.array3d(dtype=wp.float32), use_w: int, u: wp.array3d(dtype=wp.float32),
              v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32), c: wp.vec3i) -> float:
    """Σ_f ±w_f·u_f: the outward flux of cell c through the open part of its faces, per unit face area [m/s]
    (the solid's part moves with the solid, 0)."""
    flux = float(0.0)
    for axis in range(3):
        for d in range(2):
            wf = open_weight(kind, ow, wu, wv, ww, use_w, c, axis, 2 * d - 1)
            f = c + axis_step(axis, d)
            uf = float(0.0)
            if axis == 0:
                uf = u[f[0], f[1], f[2]]
            elif axis == 1:
                uf = v[f[0], f[1], f[2]]
            else:
                uf = w[f[0], f[1], f[2]]
            flux += float(2 * d - 1) * wf * uf
    return flux


@wp.func
def regularisation(dirichlet: wp.array(dtype=wp.int32)) -> float:
    """ε of the system: 0 when some liquid cell touches air, EPS_DIAG for a pure Neumann system."""
    if dirichlet[0] != 0:
        return 0.0
    return EPS_DIAG


@wp.kernel
def init_system(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), kind: wp.array3d(dtype=wp.int32),
                open_walls: wp.array(dtype=wp.int32), u: wp.array3d(dtype=wp.float32),
                v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32), cell_p: wp.array3d(dtype=wp.float32),
                wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32), ww: wp.array3d(dtype=wp.float32),
                use_w: int, p_to_q: float, warm: int, h: float, q: wp.array(dtype=wp.float32),
                b: wp.array(dtype=wp.float32), diag: wp.array(dtype=wp.float32), dirichlet: wp.array(dtype=wp.int32),
                stride: int):
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        i = c[0]
        j = c[1]
        k = c[2]
        ow = open_walls[0]
        flux = open_flux(kind, ow, wu, wv, ww, use_w, u, v, w, c)
        n = float(0.0)
        for axis in range(3):
            for d in range(2):
                wf = open_weight(kind, ow, wu, wv, ww, use_w, c, axis, 2 * d - 1)
                n += wf
                nn = c + axis_step(axis, 2 * d - 1)
                if wf > 0.0 and kind_at(kind, ow, nn[0], nn[1], nn[2]) != LIQUID:
                    dirichlet[0] = 1
        b[a] = -h * flux
        if n <= 0.0:  # enclosed by solids: decoupled, q = 0 (its flux is 0)
            n = 1.0
        diag[a] = n
        q0 = float(0.0)
        if warm != 0:
            q0 = cell_p[i, j, k] * p_to_q
        q[a] = q0


@wp.kernel
def init_residual(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
                  offset: wp.array(dtype=wp.int32),
              wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
              ww: wp.array3d(dtype=wp.float32), use_w: int, q: wp.array(dtype=wp.float32),
                  b: wp.array(dtype=wp.float32),
                  diag: wp.array(dtype=wp.float32), r: wp.array(dtype=wp.float32), z: wp.array(dtype=wp.float32),
                  p: wp.array(dtype=wp.float32), scal: wp.array(dtype=wp.float64), dirichlet: wp.array(dtype=wp.int32),
                  stride: int):
    rz = wp.float64(0.0)
    rr = wp.float64(0.0)
    bb = wp.float64(0.0)
    eps = regularisation(dirichlet)
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        ri = b[a] - apply_poisson(kind, open_walls[0], offset, q, wu, wv, ww, use_w, c, a, diag[a], eps)
        zi = ri / (diag[a] + eps)
        r[a] = ri
        z[a] = zi
        p[a] = zi
        rz += wp.float64(ri) * wp.float64(zi)
        rr += wp.float64(ri) * wp.float64(ri)
        bb += wp.float64(b[a]) * wp.float64(b[a])
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(rz)), offset=(0,))
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(rr)), offset=(4,))
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(bb)), offset=(5,))


@wp.kernel
def cg_start(scal: wp.array(dtype=wp.float64), active: wp.array(dtype=wp.int32), iters: wp.array(dtype=wp.int32),
             rel2: float, abs2: float, restart: int, max_iterations: int, count: wp.array(dtype=wp.int32)):
    scal[3] = scal[0]
    if restart == 0:
        iters[0] = 0
    active[0] = 1
    if iters[0] >= max_iterations:
        active[0] = 0
    if scal[4] <= wp.float64(rel2) * scal[5] or scal[4] <= wp.float64(abs2) * wp.float64(count[0]):
        active[0] = 0


@wp.kernel
def cg_apply(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), kind: wp.array3d(dtype=wp.int32),
             open_walls: wp.array(dtype=wp.int32), offset: wp.array(dtype=wp.int32),
                wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
                ww: wp.array3d(dtype=wp.float32), use_w: int,
             p: wp.array(dtype=wp.float32),
             diag: wp.array(dtype=wp.float32), Ap: wp.array(dtype=wp.float32), scal: wp.array(dtype=wp.float64),
             dirichlet: wp.array(dtype=wp.int32), stride: int):
    pap = wp.float64(0.0)
    eps = regularisation(dirichlet)
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        s = apply_poisson(kind, open_walls[0], offset, p, wu, wv, ww, use_w, c, a, diag[a], eps)
        Ap[a] = s
        pap += wp.float64(p[a]) * wp.float64(s)
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(pap)), offset=(1,))


@wp.kernel
def cg_update(count: wp.array(dtype=wp.int32), p: wp.array(dtype=wp.float32), Ap: wp.array(dtype=wp.float32),
              diag: wp.array(dtype=wp.float32), q: wp.array(dtype=wp.float32), r: wp.array(dtype=wp.float32),
              z: wp.array(dtype=wp.float32), scal: wp.array(dtype=wp.float64), dirichlet: wp.array(dtype=wp.int32),
              stride: int):
    rz = wp.float64(0.0)
    rr = wp.float64(0.0)
    pap = scal[1]
    n = count[0]
    if pap <= wp.float64(0.0):
        n = 0
    alpha = wp.float32(0.0)
    if n > 0:
        alpha = wp.float32(scal[0] / pap)
    eps = regularisation(dirichlet)
    for a in range(wp.tid(), n, stride):
        q[a] = q[a] + alpha * p[a]
        ri = r[a] - alpha * Ap[a]
        r[a] = ri
        zi = ri / (diag[a] + eps)
        z[a] = zi
        rz += wp.float64(ri) * wp.float64(zi)
        rr += wp.float64(ri) * wp.float64(ri)
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(rz)), offset=(2,))
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(rr)), offset=(6,))


@wp.kernel
def cg_direction(count: wp.array(dtype=wp.int32), z: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32),
                 scal: wp.array(dtype=wp.float64), stride: int):
    for a in range(wp.tid(), count[0], stride):
        beta = wp.float32(0.0)
        if scal[0] > wp.float64(0.0):
            beta = wp.float32(scal[2] / scal[0])
        p[a] = z[a] + beta * p[a]


@wp.kernel
def cg_swap(scal: wp.array(dtype=wp.float64), active: wp.array(dtype=wp.int32), iters: wp.array(dtype=wp.int32),
            rel2: float, abs2: float, max_iterations: int, count: wp.array(dtype=wp.int32)):
    iters[0] = iters[0] + 1
    broke = scal[1] <= wp.float64(0.0)
    scal[0] = scal[2]
    scal[4] = scal[6]
    scal[1] = wp.float64(0.0)
    scal[2] = wp.float64(0.0)
    scal[6] = wp.float64(0.0)
    converged = scal[4] <= wp.float64(rel2) * scal[5] or scal[4] <= wp.float64(abs2) * wp.float64(count[0])
    if converged or broke or scal[4] != scal[4] or iters[0] >= max_iterations:
        active[0] = 0


@wp.kernel
def jacobi_sweep(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), kind: wp.array3d(dtype=wp.int32),
                 open_walls: wp.array(dtype=wp.int32), offset: wp.array(dtype=wp.int32),
                wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
                ww: wp.array3d(dtype=wp.float32), use_w: int,
                 q_in: wp.array(dtype=wp.float32), b: wp.array(dtype=wp.float32), diag: wp.array(dtype=wp.float32),
                 omega: float, q_out: wp.array(dtype=wp.float32), dirichlet: wp.array(dtype=wp.int32), stride: int):
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        ow = open_walls[0]
        s = b[a]
        for axis in range(3):
            for d in range(2):
                nb = neighbour(kind, ow, offset, q_in, wu, wv, ww, use_w, c, axis, 2 * d - 1)
                s += nb[0] * nb[1]
        q_out[a] = (1.0 - omega) * q_in[a] + omega * s / (diag[a] + regularisation(dirichlet))


@wp.kernel
def subtract_gradient(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                      kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
                      offset: wp.array(dtype=wp.int32),
              wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
              ww: wp.array3d(dtype=wp.float32), use_w: int, q: wp.array(dtype=wp.float32),
                      inv_h: float, q_to_p: float, u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32),
                      w: wp.array3d(dtype=wp.float32), cell_p: wp.array3d(dtype=wp.float32), stride: int):
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        ow = open_walls[0]
        qc = q[a]
        cell_p[c[0], c[1], c[2]] = qc * q_to_p
        for axis in range(3):
            lo = neighbour(kind, ow, offset, q, wu, wv, ww, use_w, c, axis, -1)
            if lo[0] > 0.0:  # face between c − e and c: (partly) open
                g = (qc - lo[1]) * inv_h
                if axis == 0:
                    u[c[0], c[1], c[2]] = u[c[0], c[1], c[2]] - g
                elif axis == 1:
                    v[c[0], c[1], c[2]] = v[c[0], c[1], c[2]] - g
                else:
                    w[c[0], c[1], c[2]] = w[c[0], c[1], c[2]] - g
            n = c + axis_step(axis, 1)
            hi = open_weight(kind, ow, wu, wv, ww, use_w, c, axis, 1)
            if hi > 0.0 and kind_at(kind, ow, n[0], n[1], n[2]) != LIQUID:  # high face borders q = 0 (air)
                g = (0.0 - qc) * inv_h
                if axis == 0:
                    u[n[0], n[1], n[2]] = u[n[0], n[1], n[2]] - g
                elif axis == 1:
                    v[n[0], n[1], n[2]] = v[n[0], n[1], n[2]] - g
                else:
                    w[n[0], n[1], n[2]] = w[n[0], n[1], n[2]] - g


@wp.kernel
def measure_divergence(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                       kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
              wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
              ww: wp.array3d(dtype=wp.float32), use_w: int,
                       u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32),
                       w: wp.array3d(dtype=wp.float32), inv_h: float, div_max: wp.array(dtype=wp.float32), scal: wp.array(dtype=wp.float64), stride: int):
    d2 = wp.float64(0.0)
    dmax = float(0.0)
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        d = open_flux(kind, open_walls[0], wu, wv, ww, use_w, u, v, w, c) * inv_h
        dmax = wp.max(dmax, wp.abs(d))
        d2 += wp.float64(d) * wp.float64(d)
    wp.atomic_max(div_max, 0, dmax)
    wp.tile_atomic_add(scal, wp.tile_sum(wp.tile(d2)), offset=(7,))


class _Projection(Stage):
    slot = "projection"
    reads = (*FACE_FIELDS, "cell_kind", "grid_open_walls", *LIST_FIELDS)
    writes = (*FACE_FIELDS, "cell_p")

    def setup(self, state) -> None:
        ctx, dev = self.ctx, self.ctx.device
        g = ctx.grid
        self.h = g.cell_size
        self.rho = ctx.materials.liquid.density
        self.q_to_p = self.rho / ctx.dt
        self.cap = max(1, min(g.cell_count, state.capacity))
        self.size = padded(self.cap)
        self.dim = min(self.size, common.MAX_LIST_THREADS)  # launch dim of every list kernel (grid-stride loops)
        self.offset = state.cell_liquid_slot.flatten()
        self.cells = state.cell_liquid_list.flatten()
        self.count = state.grid_liquid_cells
        self.vec = {n: wp.zeros(self.size, dtype=wp.float32, device=dev)
                    for n in ("q", "b", "diag", "r", "z", "p", "Ap")}
        self.scal = wp.zeros(N_SCAL, dtype=wp.float64, device=dev)
        self.div_max = wp.zeros(1, dtype=wp.float32, device=dev)
        self.dirichlet = wp.zeros(1, dtype=wp.int32, device=dev)
        self.use_w = int(all(state.has(n) for n in FACE_WEIGHT_FIELDS))
        none = wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.weights = [getattr(state, n) if self.use_w else none for n in FACE_WEIGHT_FIELDS]

    def _system(self, state) -> None:
        v = self.vec
        self.dirichlet.zero_()
        wp.launch(init_system, dim=self.dim,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, state.face_u, state.face_v,
                          state.face_w, state.cell_p, *self.weights, self.use_w, 1.0 / self.q_to_p, 1 if self.params.warm_start else 0, self.h,
                          v["q"], v["b"], v["diag"], self.dirichlet, self.dim], device=self.ctx.device)

    def _residual(self, state) -> None:
        v = self.vec
        self.scal.zero_()
        wp.launch(init_residual, dim=self.dim, block_dim=BLOCK,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, self.offset, *self.weights,
                          self.use_w, v["q"], v["b"],
                          v["diag"], v["r"], v["z"], v["p"], self.scal, self.dirichlet, self.dim],
                  device=self.ctx.device)

    def _apply(self, state) -> None:
        state.cell_p.zero_()
        wp.launch(subtract_gradient, dim=self.dim,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, self.offset, *self.weights,
                          self.use_w, self.vec["q"], 1.0 / self.h, self.q_to_p, state.face_u, state.face_v, state.face_w, state.cell_p, self.dim],
                  device=self.ctx.device)

    def divergence(self, state) -> dict[str, float]:
        """Divergence of the face velocity on the liquid cells of the last projection [1/s] (reads back)."""
        dev = self.ctx.device
        self.div_max.zero_()
        scal = wp.zeros(N_SCAL, dtype=wp.float64, device=dev)
        wp.launch(measure_divergence, dim=self.dim, block_dim=BLOCK,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, *self.weights, self.use_w,
                          state.face_u, state.face_v, state.face_w, 1.0 / self.h, self.div_max, scal, self.dim], device=dev)
        n = int(self.count.numpy()[0])
        own = self.scal.numpy()
        bb = float(own[5])
        rms_before = math.sqrt(bb / n) / self.h**2 if n else 0.0
        rms = math.sqrt(float(scal.numpy()[7]) / n) if n else 0.0
        return {"liquid_cells": n, "divergence_max_per_s": float(self.div_max.numpy()[0]),
                "divergence_rms_per_s": rms, "divergence_rms_before_per_s": rms_before,
                "divergence_relative": rms / rms_before if rms_before > 0 else 0.0}


class PCGProjection(_Projection):
    """Pressure projection on the liquid cells by Jacobi-preconditioned CG with a tolerance (graph-capturable)."""

    name = "pcg"
    Params = PCGParams

    def setup(self, state) -> None:
        super().setup(state)
        dev = self.ctx.device
        self.active = wp.zeros(1, dtype=wp.int32, device=dev)
        self.iters = wp.zeros(1, dtype=wp.int32, device=dev)
        self.rel2 = self.params.tolerance**2
        # RMS divergence d_abs over the n liquid cells ⇔ ‖r‖² = n·(h²·d_abs)² (n is read on the device)
        self.abs2 = (self.params.absolute_tolerance * self.h**2) ** 2

    def step(self, state) -> None:
        dev = self.ctx.device
        self._system(state)
        self._residual(state)
        for restart in range(1 + self.params.refinements):
            if restart:
                self._residual(state)  # true residual b − A q of the current q (float32 CG drifts from it)
            wp.launch(cg_start, dim=1, inputs=[self.scal, self.active, self.iters, self.rel2, self.abs2, restart,
                                               self.params.max_iterations, self.count], device=dev)
            wp.capture_while(self.active, self._iterate, state=state)
        self._apply(state)

    def _iterate(self, state) -> None:
        v, dev = self.vec, self.ctx.device
        wp.launch(cg_apply, dim=self.dim, block_dim=BLOCK,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, self.offset, *self.weights,
                          self.use_w, v["p"], v["diag"], v["Ap"], self.scal, self.dirichlet, self.dim], device=dev)
        wp.launch(cg_update, dim=self.dim, block_dim=BLOCK,
                  inputs=[self.count, v["p"], v["Ap"], v["diag"], v["q"], v["r"], v["z"], self.scal, self.dirichlet,
                          self.dim],
                  device=dev)
        wp.launch(cg_direction, dim=self.dim, inputs=[self.count, v["z"], v["p"], self.scal, self.dim], device=dev)
        wp.launch(cg_swap, dim=1, inputs=[self.scal, self.active, self.iters, self.rel2, self.abs2,
                                          self.params.max_iterations, self.count], device=dev)

    def diagnostics(self, state) -> dict[str, float]:
        out = self.divergence(state)
        s = self.scal.numpy()
        out["cg_iterations_last"] = int(self.iters.numpy()[0])
        out["cg_relative_residual_last"] = math.sqrt(float(s[4]) / float(s[5])) if s[5] > 0 else 0.0
        n = max(out["liquid_cells"], 1)
        out["cg_converged_last"] = int(s[4] <= self.rel2 * s[5] or s[4] <= self.abs2 * n)
        return out


class JacobiProjection(_Projection):
    """Pressure projection on the liquid cells by a fixed number of weighted-Jacobi sweeps (cheap, approximate)."""

    name = "jacobi"
    Params = JacobiParams

    def setup(self, state) -> None:
        super().setup(state)
        self.tmp = wp.zeros(self.size, dtype=wp.float32, device=self.ctx.device)

    def step(self, state) -> None:
        dev, v = self.ctx.device, self.vec
        self._system(state)
        src, dst = v["q"], self.tmp
        for _ in range(self.params.iterations):
            wp.launch(jacobi_sweep, dim=self.dim,
                      inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, self.offset,
                              *self.weights, self.use_w, src, v["b"],
                              v["diag"], self.params.omega, dst, self.dirichlet, self.dim], device=dev)
            src, dst = dst, src
        if src is not v["q"]:
            wp.copy(v["q"], src)
        self._residual(state)  # residual of the result, for the diagnostics (one extra pass)
        self._apply(state)

    def diagnostics(self, state) -> dict[str, float]:
        out = self.divergence(state)
        s = self.scal.numpy()
        out["jacobi_iterations"] = self.params.iterations
        out["jacobi_relative_residual_last"] = math.sqrt(float(s[4]) / float(s[5])) if s[5] > 0 else 0.0
        return out
