"""Pressure projection ∇·u = 0 on the liquid cells only (paper §3.1, incompressibility).

Discretisation (Bridson's free-surface MAC scheme, with Batty, Bertails & Bridson's 2007
face weights): unknown q = p·dt/ρ [m²/s] in every LIQUID cell; AIR cells (and open walls)
hold q = 0 (free surface, Dirichlet); SOLID cells and closed walls are Neumann (their
faces keep the solid velocity 0). For a liquid cell c with faces f of open fraction
w_f ∈ [0, 1] (``face_weight_u/v/w`` when a solid-geometry stage allocates them, else 1;
always 0 on a face touching a solid cell or closed wall)

    Σ_f w_f·(q_c − q_n) + ε·q_c = −h·Σ_faces u_out,   q_n = 0 for air        (A q = b)

then u_f ← u_f − (q_hi − q_lo)/h on every face touching a liquid cell and no solid, and
the residual is r = −h²·(∇·u). ε = 0 whenever some liquid cell touches air; when none
does (a closed box full of liquid: pure Neumann, A singular) ε = 1e-6 makes A definite
(a device flag set while the system is built, no read-back). A liquid cell with no
open face is decoupled (q = b). The rows are assembled in the stencil form of
``glaze_core.solvers.stencil`` (g = +w_f to liquid, −w_f to air, 0 to solid) and solved by
the core's one CG (``glaze_core.solvers.cg``).

Cost follows the liquid: P2G gathers the liquid cells into a compact list
(``cell_liquid_list``, ``cell_liquid_slot``, ``grid_liquid_cells``); every solver kernel
is launched over min(cells, particle capacity) threads (a liquid cell holds at least one
particle), capped at 2^18, and loops over the live entries with that stride; the
velocity update is done from the list too (each liquid cell updates its low faces, and
its high faces that border air). The empty part of the box costs nothing here but
zeroing ``cell_p`` (and, with ``preconditioner = "multigrid"``, the coarse levels: at
most 1/7 of the fine cells).

- ``projection/pcg``: preconditioned conjugate gradients (``preconditioner``: ``"multigrid"``,
  one V-cycle per iteration, McAdams, Sifakis & Teran 2010; or ``"jacobi"``), stopping when
  ‖r‖₂ ≤ ``tolerance``·‖b‖₂ or the RMS divergence ≤ ``absolute_tolerance`` [1/s], or after
  ``max_iterations``; the loop is a ``wp.capture_while`` on a device flag (a conditional
  node inside a CUDA graph; eager runs read the flag). Warm-started from the last
  pressure by default. After convergence the true residual b − A q is recomputed and CG
  restarted from it (``refinements`` times, default 1; ``max_iterations`` bounds the total),
  because in float32 the recursive residual drifts below the true one on large systems
  (measured with the Jacobi-PCG: 128³ dam break, first step, relative divergence 1.3e-4
  without, 2.3e-5 with).
- ``projection/jacobi``: a fixed number of weighted-Jacobi sweeps (warm-started), cheaper
  per substep and graph-friendly, leaving more divergence: the trade is reported by
  ``diagnostics()``.
"""

from __future__ import annotations

import math
from typing import Literal

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.solvers import ConjugateGradient, StencilSystem, make_solver, stencil
from glaze_core.solvers.cg import BB, RR

from . import common
from .common import BLOCK, axis_step, kind_at, padded, unflatten
from .fields import AIR, FACE_FIELDS, FACE_WEIGHT_FIELDS, LIQUID, LIST_FIELDS, SOLID_CELL

EPS_DIAG = wp.constant(1.0e-6)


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
    preconditioner: Literal["jacobi", "multigrid"] = Field(
        "multigrid", description="Jacobi (diagonal), or one multigrid V-cycle per iteration (MGPCG, McAdams et al. "
                                 "2010): more work per iteration, an iteration count nearly independent of the grid")


class JacobiParams(StageParams):
    iterations: int = Field(40, ge=1, le=100_000, description="weighted-Jacobi sweeps per solve [1]")
    omega: float = Field(0.9, gt=0.0, le=1.0, description="Jacobi weight ω [1]")
    warm_start: bool = Field(True, description="start from the previous substep's pressure")


@wp.func
def neighbour(kind: wp.array3d(dtype=wp.int32), ow: int, offset: wp.array(dtype=wp.int32),
              q: wp.array(dtype=wp.float32),
              c: wp.vec3i, axis: int, d: int) -> wp.vec2:
    """(is non-solid, q of the neighbour: its unknown if liquid, 0 for air) of cell c's neighbour c + d·e_axis."""
    n = c + axis_step(axis, d)
    kd = kind_at(kind, ow, n[0], n[1], n[2])
    if kd == SOLID_CELL:
        return wp.vec2(0.0, 0.0)
    if kd == LIQUID:
        flat = (n[0] * kind.shape[1] + n[1]) * kind.shape[2] + n[2]
        return wp.vec2(1.0, q[offset[flat]])
    return wp.vec2(1.0, 0.0)


@wp.func
def open_weight(fw: wp.array3d(dtype=wp.float32), weighted: int, i: int, j: int, k: int) -> float:
    """Open fraction w_f of a face from ``face_weight_*`` (1 where those fields are not allocated)."""
    if weighted == 0:
        return 1.0
    return fw[i, j, k]


@wp.kernel
def assemble_system(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                    kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
                    u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
                    wu: wp.array3d(dtype=wp.float32), wv: wp.array3d(dtype=wp.float32),
                    ww: wp.array3d(dtype=wp.float32), weighted: int, cell_p: wp.array3d(dtype=wp.float32),
                    p_to_q: float, warm: int, h: float, g: wp.array2d(dtype=wp.float32), q: wp.array(dtype=wp.float32),
                    b: wp.array(dtype=wp.float32), dirichlet: wp.array(dtype=wp.int32), stride: int):
    """The stencil rows of the liquid cells: g = +w_f to a liquid neighbour, −w_f to air (q = 0), 0 to a solid."""
    ow = open_walls[0]
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        i = c[0]
        j = c[1]
        k = c[2]
        flux = (u[i + 1, j, k] - u[i, j, k]) + (v[i, j + 1, k] - v[i, j, k]) + (w[i, j, k + 1] - w[i, j, k])
        for f in range(6):
            axis = f // 2
            side = f % 2
            nn = c + axis_step(axis, 2 * side - 1)
            kd = kind_at(kind, ow, nn[0], nn[1], nn[2])
            gf = float(0.0)
            if kd != SOLID_CELL:
                fc = c + axis_step(axis, side)
                if axis == 0:
                    gf = open_weight(wu, weighted, fc[0], fc[1], fc[2])
                elif axis == 1:
                    gf = open_weight(wv, weighted, fc[0], fc[1], fc[2])
                else:
                    gf = open_weight(ww, weighted, fc[0], fc[1], fc[2])
                if kd == AIR:
                    gf = -gf
                    if gf < 0.0:
                        dirichlet[0] = 1
            g[a, f] = gf
        b[a] = -h * flux
        q0 = float(0.0)
        if warm != 0:
            q0 = cell_p[i, j, k] * p_to_q
        q[a] = q0


@wp.kernel
def set_regularisation(dirichlet: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32)):
    """The diagonal term ε: 0 when some liquid cell touches air, EPS_DIAG for a pure Neumann system."""
    if dirichlet[0] != 0:
        mass[0] = 0.0
    else:
        mass[0] = EPS_DIAG


@wp.kernel
def subtract_gradient(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                      kind: wp.array3d(dtype=wp.int32), open_walls: wp.array(dtype=wp.int32),
                      offset: wp.array(dtype=wp.int32), q: wp.array(dtype=wp.float32), inv_h: float,
                      q_to_p: float, u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32),
                      w: wp.array3d(dtype=wp.float32), cell_p: wp.array3d(dtype=wp.float32), stride: int):
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        ow = open_walls[0]
        qc = q[a]
        cell_p[c[0], c[1], c[2]] = qc * q_to_p
        for axis in range(3):
            lo = neighbour(kind, ow, offset, q, c, axis, -1)
            if lo[0] > 0.0:  # face between c − e and c: not solid
                g = (qc - lo[1]) * inv_h
                if axis == 0:
                    u[c[0], c[1], c[2]] = u[c[0], c[1], c[2]] - g
                elif axis == 1:
                    v[c[0], c[1], c[2]] = v[c[0], c[1], c[2]] - g
                else:
                    w[c[0], c[1], c[2]] = w[c[0], c[1], c[2]] - g
            n = c + axis_step(axis, 1)
            if kind_at(kind, ow, n[0], n[1], n[2]) == AIR:  # high face borders air: q_air = 0
                g = (0.0 - qc) * inv_h
                if axis == 0:
                    u[n[0], n[1], n[2]] = u[n[0], n[1], n[2]] - g
                elif axis == 1:
                    v[n[0], n[1], n[2]] = v[n[0], n[1], n[2]] - g
                else:
                    w[n[0], n[1], n[2]] = w[n[0], n[1], n[2]] - g


@wp.kernel
def measure_divergence(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                       kind: wp.array3d(dtype=wp.int32), u: wp.array3d(dtype=wp.float32),
                       v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32), inv_h: float,
                       div_max: wp.array(dtype=wp.float32), d2_sum: wp.array(dtype=wp.float64), stride: int):
    d2 = wp.float64(0.0)
    dmax = float(0.0)
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(cells[a], kind.shape[1], kind.shape[2])
        i = c[0]
        j = c[1]
        k = c[2]
        d = ((u[i + 1, j, k] - u[i, j, k]) + (v[i, j + 1, k] - v[i, j, k]) + (w[i, j, k + 1] - w[i, j, k])) * inv_h
        dmax = wp.max(dmax, wp.abs(d))
        d2 += wp.float64(d) * wp.float64(d)
    wp.atomic_max(div_max, 0, dmax)
    wp.tile_atomic_add(d2_sum, wp.tile_sum(wp.tile(d2)), offset=(0,))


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
        self.dim = min(self.cap, common.MAX_LIST_THREADS)  # launch dim of the stage's list kernels (grid-stride)
        self.offset = state.cell_liquid_slot.flatten()
        self.cells = state.cell_liquid_list.flatten()
        self.count = state.grid_liquid_cells
        self.system = StencilSystem.allocate(self.cells, self.count, self.offset, self.cap, g.shape, dev)
        self.weighted = 1 if state.has(FACE_WEIGHT_FIELDS[0]) else 0
        self._no_weight = wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.div_max = wp.zeros(1, dtype=wp.float32, device=dev)
        self.dirichlet = wp.zeros(1, dtype=wp.int32, device=dev)

    def _weights(self, state) -> list:
        if self.weighted:
            return [getattr(state, n) for n in FACE_WEIGHT_FIELDS]
        return [self._no_weight] * 3

    def _system(self, state, solver) -> None:
        """Assemble the stencil rows, b and the start q into ``solver`` (launches only)."""
        sys, dev = self.system, self.ctx.device
        self.dirichlet.zero_()
        wp.launch(assemble_system, dim=self.dim,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, state.face_u, state.face_v,
                          state.face_w, *self._weights(state), self.weighted, state.cell_p, 1.0 / self.q_to_p,
                          1 if self.params.warm_start else 0, self.h, sys.g, solver.x, solver.b, self.dirichlet,
                          self.dim], device=dev)
        wp.launch(set_regularisation, dim=1, inputs=[self.dirichlet, sys.mass], device=dev)

    def _apply(self, state, q) -> None:
        state.cell_p.zero_()
        wp.launch(subtract_gradient, dim=self.dim,
                  inputs=[self.cells, self.count, state.cell_kind, state.grid_open_walls, self.offset, q,
                          1.0 / self.h, self.q_to_p, state.face_u, state.face_v, state.face_w, state.cell_p, self.dim],
                  device=self.ctx.device)

    def divergence(self, state) -> dict[str, float]:
        """Divergence of the face velocity on the liquid cells of the last projection [1/s] (reads back)."""
        dev = self.ctx.device
        self.div_max.zero_()
        d2 = wp.zeros(1, dtype=wp.float64, device=dev)
        wp.launch(measure_divergence, dim=padded(self.dim), block_dim=BLOCK,
                  inputs=[self.cells, self.count, state.cell_kind, state.face_u, state.face_v, state.face_w,
                          1.0 / self.h, self.div_max, d2, padded(self.dim)], device=dev)
        n = int(self.count.numpy()[0])
        bb = float(self.solver.scal.numpy()[BB])
        rms_before = math.sqrt(bb / n) / self.h**2 if n else 0.0
        rms = math.sqrt(float(d2.numpy()[0]) / n) if n else 0.0
        return {"liquid_cells": n, "divergence_max_per_s": float(self.div_max.numpy()[0]),
                "divergence_rms_per_s": rms, "divergence_rms_before_per_s": rms_before,
                "divergence_relative": rms / rms_before if rms_before > 0 else 0.0}


class PCGProjection(_Projection):
    """Pressure projection on the liquid cells by preconditioned CG with a tolerance (graph-capturable)."""

    name = "pcg"
    Params = PCGParams

    def setup(self, state) -> None:
        super().setup(state)
        prm = self.params
        # RMS divergence d_abs over the n liquid cells ⇔ RMS residual h²·d_abs per cell (n is read on the device)
        self.solver = make_solver(self.system, self.ctx.device, prm.preconditioner, tolerance=prm.tolerance,
                                  absolute_tolerance=prm.absolute_tolerance * self.h**2,
                                  max_iterations=prm.max_iterations, refinements=prm.refinements)

    def step(self, state) -> None:
        self._system(state, self.solver)
        self.solver.solve()
        self._apply(state, self.solver.x)

    def diagnostics(self, state) -> dict[str, float]:
        out = self.divergence(state)
        st = self.solver.stats()
        out["cg_iterations_last"] = st["iterations"]
        out["cg_relative_residual_last"] = st["relative_residual"]
        out["cg_converged_last"] = st["converged"]
        return out


class JacobiProjection(_Projection):
    """Pressure projection on the liquid cells by a fixed number of weighted-Jacobi sweeps (cheap, approximate)."""

    name = "jacobi"
    Params = JacobiParams

    def setup(self, state) -> None:
        super().setup(state)
        self.solver = ConjugateGradient(self.system, self.ctx.device, tolerance=0.5, absolute_tolerance=0.0,
                                        max_iterations=1)  # its vectors and residual only: no CG is run
        self.tmp = wp.zeros(self.cap, dtype=wp.float32, device=self.ctx.device)

    def step(self, state) -> None:
        dev, sol = self.ctx.device, self.solver
        self._system(state, sol)
        stencil.launch_prepare(self.system, dev)
        src, dst = sol.x, self.tmp
        for _ in range(self.params.iterations):
            stencil.launch_sweep(self.system, sol.b, src, dst, self.params.omega, False, dev)
            src, dst = dst, src
        if src is not sol.x:
            wp.copy(sol.x, src)
        sol.residual()  # residual of the result, for the diagnostics (one extra pass)
        self._apply(state, sol.x)

    def diagnostics(self, state) -> dict[str, float]:
        out = self.divergence(state)
        s = self.solver.scal.numpy()
        out["jacobi_iterations"] = self.params.iterations
        out["jacobi_relative_residual_last"] = math.sqrt(float(s[RR]) / float(s[BB])) if s[BB] > 0 else 0.0
        return out
