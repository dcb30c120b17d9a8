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
built, no read-back). A liquid cell with no open face is decoupled (q = b = 0).

The operator is given matrix-free in the form of ``glaze_core.solvers.stencil``
(``PressureOperator``: each face's w_f, linked to a liquid cell, Dirichlet to a q = 0 cell,
none where w_f = 0, read from the kinds and weights on the fly; the right-hand side, the
velocity update and the divergence read the same weights) and solved by the core's one CG
(``glaze_core.solvers.cg``).

Cost follows the liquid: P2G gathers the liquid cells into a compact list
(``cell_liquid_list``, ``cell_liquid_slot``, ``grid_liquid_cells``); every solver kernel
is launched over min(cells, particle capacity) threads (a liquid cell holds at least one
particle), capped at 2^18, and loops over the live entries with that stride; the
velocity update is done from the list too (each liquid cell updates its open low faces,
and its open high faces that border a q = 0 cell). The empty part of the box costs nothing here
(P2G zeroes ``cell_p`` where a cell stops being liquid; with ``preconditioner = "multigrid"``
the coarse levels are dense: at most 1/7 of the fine cells).

- ``projection/pcg``: preconditioned conjugate gradients (``preconditioner``: ``"multigrid"``,
  one V-cycle per iteration, McAdams, Sifakis & Teran 2010; ``"jacobi"``; or ``"auto"``, the
  multigrid for systems that can be large), stopping when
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
from glaze_core.errors import SimulationError
from glaze_core.solvers import ConjugateGradient, Operator, OperatorFuncs, make_solver, stencil
from glaze_core.solvers.cg import BB, RR

from . import common
from .common import BLOCK, axis_step, kind_at, padded, unflatten
from .fields import FACE_FIELDS, FACE_WEIGHT_FIELDS, LIQUID, LIST_FIELDS, SOLID_CELL

EPS_DIAG = wp.constant(1.0e-6)


AUTO_MULTIGRID_ROWS = 1 << 17
"""Unknowns (the bound min(cells, particle capacity)) from which ``preconditioner = "auto"`` takes the multigrid:
Jacobi-PCG's iterations grow with the liquid's extent (measured on CPU, cold dam break to 1e-6: 46, 95, 222 at
16³, 32³, 64³ cells, against 8, 10, 11 for the earlier V-cycle; ``benchmarks/mgpcg.py``, after 25 steps: Jacobi
102 at 32³, the default cycle 8, 10, 14 at 32³, 64³, 128³), while a cycle costs a fixed ~30–40 launches (41 at
128³), which small systems do not repay. A heuristic; the GPU crossover is measured by
``glaze bench`` (dam_break against dam_break_jacobi_pcg)."""


class BoundParams(StageParams):
    max_liquid_cells: int = Field(
        0, ge=0, le=2**31 - 1,
        description="most liquid cells the solver's vectors hold (0: min(cells, particle capacity), which always "
                    "suffices: a liquid cell holds a particle). A smaller bound saves 4 B per vector and cell it "
                    "leaves out; a substep with more liquid cells skips the projection and the run stops at its next "
                    "check with an error naming this parameter [1]")


class PCGParams(BoundParams):
    tolerance: float = Field(1.0e-5, gt=0.0, lt=1.0, description="relative residual ‖r‖/‖b‖ at which CG stops [1]")
    absolute_tolerance: float = Field(1.0e-6, ge=0.0, le=1.0e3,
                                      description="RMS divergence at which CG stops regardless [1/s]")
    max_iterations: int = Field(500, ge=1, le=100_000, description="CG iterations at most per solve [1]")
    warm_start: bool = Field(True, description="start from the previous substep's pressure")
    refinements: int = Field(1, ge=0, le=10,
                             description="restarts from the true residual after CG converges (float32 CG's recursive "
                                         "residual drifts from the true one on large systems); each costs one pass "
                                         "when already converged [1]")
    preconditioner: Literal["auto", "jacobi", "multigrid"] = Field(
        "auto", description="Jacobi (diagonal), or one multigrid V-cycle per iteration (MGPCG, McAdams et al. 2010: "
                            "~40 launches per iteration, an iteration count nearly independent of the grid); auto: "
                            f"multigrid where the system can exceed {AUTO_MULTIGRID_ROWS} unknowns "
                            "(min(cells, particle capacity)), else Jacobi")


class JacobiParams(BoundParams):
    iterations: int = Field(40, ge=1, le=100_000, description="weighted-Jacobi sweeps per solve [1]")
    omega: float = Field(0.9, gt=0.0, le=1.0, description="Jacobi weight ω [1]")
    warm_start: bool = Field(True, description="start from the previous substep's pressure")


@wp.struct
class PressureOperator:
    """The arrays the pressure operator reads (matrix-free): the liquid list and slots, the cell kinds with the open
    walls, and the face weights (``weighted`` 0: every non-solid face open, the arrays unread)."""

    cells: wp.array(dtype=wp.int32)
    slot: wp.array(dtype=wp.int32)
    kind: wp.array3d(dtype=wp.int32)
    open_walls: wp.array(dtype=wp.int32)
    wu: wp.array3d(dtype=wp.float32)
    wv: wp.array3d(dtype=wp.float32)
    ww: wp.array3d(dtype=wp.float32)
    weighted: int


@wp.func
def pressure_cell(op: PressureOperator, a: int) -> int:
    return op.cells[a]


@wp.func
def open_weight(op: PressureOperator, c: wp.vec3i, axis: int, d: int) -> float:
    """w_f of the face between cell c and c + d·e_axis: ``face_weight_*`` where allocated (``op.weighted``), else 0
    beside a solid cell or closed wall and 1 elsewhere (the staircase)."""
    n = c + axis_step(axis, d)
    if op.weighted == 0:
        if kind_at(op.kind, op.open_walls[0], n[0], n[1], n[2]) == SOLID_CELL:
            return 0.0
        return 1.0
    f = c
    if d > 0:
        f = n
    if axis == 0:
        return op.wu[f[0], f[1], f[2]]
    if axis == 1:
        return op.wv[f[0], f[1], f[2]]
    return op.ww[f[0], f[1], f[2]]


@wp.func
def is_liquid(op: PressureOperator, n: wp.vec3i) -> bool:
    return kind_at(op.kind, op.open_walls[0], n[0], n[1], n[2]) == LIQUID


@wp.func
def pressure_face(op: PressureOperator, a: int, flat: int, f: int) -> wp.vec2:
    """(w_f, sort) of face f of liquid cell ``flat``: none where w_f = 0, linked to a liquid cell, else Dirichlet
    (air, an open wall, or the open part of a solid cell's face: q = 0)."""
    c = unflatten(flat, op.kind.shape[1], op.kind.shape[2])
    axis = f // 2
    d = 2 * (f % 2) - 1
    w = open_weight(op, c, axis, d)
    if w <= 0.0:
        return wp.vec2(0.0, -1.0)
    if is_liquid(op, c + axis_step(axis, d)):
        return wp.vec2(w, 1.0)
    return wp.vec2(w, 0.0)


@wp.func
def open_flux(op: PressureOperator, u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32),
              w: wp.array3d(dtype=wp.float32), c: wp.vec3i) -> float:
    """Σ_f ±w_f·u_f: the outward flux of cell c through the open part of its faces, per unit face area [m/s]
    (the solid's part moves with the solid, 0)."""
    flux = float(0.0)
    for axis in range(3):
        for d in range(2):
            wf = open_weight(op, c, axis, 2 * d - 1)
            if wf > 0.0:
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
def pressure_across(op: PressureOperator, flat: int, f: int) -> int:
    return op.slot[stencil.neighbour_flat(flat, f, op.kind.shape[1], op.kind.shape[2])]


PRESSURE = OperatorFuncs(PressureOperator, pressure_cell, pressure_face, pressure_across)


@wp.kernel
def assemble_system(op: PressureOperator, count: wp.array(dtype=wp.int32), u: wp.array3d(dtype=wp.float32),
                    v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
                    cell_p: wp.array3d(dtype=wp.float32), p_to_q: float, warm: int, h: float,
                    q: wp.array(dtype=wp.float32), b: wp.array(dtype=wp.float32), dirichlet: wp.array(dtype=wp.int32),
                    stride: int):
    """b = −h·Σ_f w_f·u_out and the start q of each liquid cell; raise ``dirichlet`` where a liquid cell has an open
    face to a q = 0 cell."""
    for a in range(wp.tid(), count[0], stride):
        flat = op.cells[a]
        c = unflatten(flat, op.kind.shape[1], op.kind.shape[2])
        i = c[0]
        j = c[1]
        k = c[2]
        for f in range(6):
            if pressure_face(op, a, flat, f)[1] == 0.0:
                dirichlet[0] = 1
        b[a] = -h * open_flux(op, u, v, w, c)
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


@wp.func
def add_to_face(u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32),
                axis: int, f: wp.vec3i, value: float):
    if axis == 0:
        u[f[0], f[1], f[2]] = u[f[0], f[1], f[2]] + value
    elif axis == 1:
        v[f[0], f[1], f[2]] = v[f[0], f[1], f[2]] + value
    else:
        w[f[0], f[1], f[2]] = w[f[0], f[1], f[2]] + value


@wp.kernel
def subtract_gradient(op: PressureOperator, count: wp.array(dtype=wp.int32), q: wp.array(dtype=wp.float32),
                      inv_h: float, q_to_p: float, u: wp.array3d(dtype=wp.float32), v: wp.array3d(dtype=wp.float32),
                      w: wp.array3d(dtype=wp.float32), cell_p: wp.array3d(dtype=wp.float32), stride: int):
    """u_f −= (q_hi − q_lo)/h on every open face (w_f > 0) of a liquid cell: each cell its low faces, and its high
    faces that border a q = 0 cell; q is 0 outside the liquid."""
    ny = op.kind.shape[1]
    nz = op.kind.shape[2]
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(op.cells[a], ny, nz)
        qc = q[a]
        cell_p[c[0], c[1], c[2]] = qc * q_to_p
        for axis in range(3):
            if open_weight(op, c, axis, -1) > 0.0:  # face between c − e and c: (partly) open
                lo = c + axis_step(axis, -1)
                q_lo = float(0.0)
                if is_liquid(op, lo):
                    q_lo = q[op.slot[(lo[0] * ny + lo[1]) * nz + lo[2]]]
                add_to_face(u, v, w, axis, c, -(qc - q_lo) * inv_h)
            hi = c + axis_step(axis, 1)
            if open_weight(op, c, axis, 1) > 0.0 and not is_liquid(op, hi):  # high face borders q = 0
                add_to_face(u, v, w, axis, hi, qc * inv_h)


@wp.kernel
def measure_divergence(op: PressureOperator, count: wp.array(dtype=wp.int32), u: wp.array3d(dtype=wp.float32),
                       v: wp.array3d(dtype=wp.float32), w: wp.array3d(dtype=wp.float32), inv_h: float,
                       div_max: wp.array(dtype=wp.float32), d2_sum: wp.array(dtype=wp.float64), stride: int):
    """Largest |∇·u|_w and Σ (∇·u)_w² over the liquid cells (the weighted divergence the projection removes)."""
    d2 = wp.float64(0.0)
    dmax = float(0.0)
    for a in range(wp.tid(), count[0], stride):
        c = unflatten(op.cells[a], op.kind.shape[1], op.kind.shape[2])
        d = open_flux(op, u, v, w, c) * inv_h
        dmax = wp.max(dmax, wp.abs(d))
        d2 += wp.float64(d) * wp.float64(d)
    wp.atomic_max(div_max, 0, dmax)
    wp.tile_atomic_add(d2_sum, wp.tile_sum(wp.tile(d2)), offset=(0,))


@wp.kernel
def bound_rows(count: wp.array(dtype=wp.int32), bound: int, rows: wp.array(dtype=wp.int32),
               overflow: wp.array(dtype=wp.int32)):
    """rows = the liquid cells if they fit the solver's vectors, else 0 (no row is solved, nothing out of bounds)
    with the largest count seen raised in ``overflow`` (reported by ``check``)."""
    n = count[0]
    if n > bound:
        rows[0] = 0
        overflow[0] = wp.max(overflow[0], n)
    else:
        rows[0] = n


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
        self.cap = self.possible = max(1, min(g.cell_count, state.capacity))  # a liquid cell holds a particle
        bound = self.params.max_liquid_cells
        self.bounded = 0 < bound < self.cap
        if self.bounded:
            self.cap = bound
        self.dim = min(self.cap, common.MAX_LIST_THREADS)  # launch dim of the stage's list kernels (grid-stride)
        self.offset = state.cell_liquid_slot.flatten()
        self.cells = state.cell_liquid_list.flatten()
        # the rows solved [1], (1,) int32: P2G's liquid count, or (with a bound) that count where it fits and 0 where
        # it does not
        self.count = wp.zeros(1, dtype=wp.int32, device=dev) if self.bounded else state.grid_liquid_cells
        # (1,) int32 [1]: the largest liquid count beyond the bound (0: none)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=dev)
        self.weighted = int(all(state.has(n) for n in FACE_WEIGHT_FIELDS))
        self._no_weight = wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.op = PressureOperator()
        self.op.cells, self.op.slot, self.op.kind, self.op.open_walls = (self.cells, self.offset, state.cell_kind,
                                                                         state.grid_open_walls)
        self.op.wu, self.op.wv, self.op.ww = self._weights(state)
        self.op.weighted = self.weighted
        self.system = Operator(PRESSURE, self.op, self.count, self.cap, g.shape, dev, alloc=self.borrow(state),
                               diagonal=self.preconditioner() != "multigrid")
        self.div_max = wp.zeros(1, dtype=wp.float32, device=dev)
        self.dirichlet = wp.zeros(1, dtype=wp.int32, device=dev)
        self.use_w = int(all(state.has(n) for n in FACE_WEIGHT_FIELDS))
        none = wp.zeros((1, 1, 1), dtype=wp.float32, device=dev)
        self.weights = [getattr(state, n) if self.use_w else none for n in FACE_WEIGHT_FIELDS]

    def preconditioner(self) -> str:
        """The solve's preconditioner (known once ``self.cap`` is): Jacobi sweeps need the stored diagonal."""
        return "jacobi"

    def borrow(self, state):
        """``alloc(shape, dtype, name)`` lending from the state's scratch pool: every vector of the solve (the CG's,
        the diagonal, the V-cycle's levels, the sweeps' buffer) is rewritten from ``cell_p`` and the faces at every
        step, so it lives only during this stage's step (``glaze_core.scratch``)."""
        return lambda shape, dtype, name="": state.scratch.borrow(self, shape, dtype, name)

    def check(self, state) -> None:
        n = int(self.overflow.numpy()[0])
        if n:
            raise SimulationError(f"stage {self.key}: {n} liquid cells in a substep, more than max_liquid_cells = "
                                  f"{self.params.max_liquid_cells} the solver's vectors hold, so the projection was "
                                  f"skipped; raise this stage's params.max_liquid_cells (0: min(cells, particle "
                                  f"capacity) = {max(1, min(self.ctx.grid.cell_count, state.capacity))}, always "
                                  "enough)")

    def _weights(self, state) -> list:
        if self.weighted:
            return [getattr(state, n) for n in FACE_WEIGHT_FIELDS]
        return [self._no_weight] * 3

    def _system(self, state, solver) -> None:
        """Assemble the stencil rows, b and the start q into ``solver`` (launches only)."""
        sys, dev = self.system, self.ctx.device
        if self.bounded:
            wp.launch(bound_rows, dim=1, inputs=[state.grid_liquid_cells, self.cap, self.count, self.overflow],
                      device=dev)
        self.dirichlet.zero_()
        wp.launch(assemble_system, dim=self.dim,
                  inputs=[self.op, self.count, state.face_u, state.face_v, state.face_w, state.cell_p,
                          1.0 / self.q_to_p, 1 if self.params.warm_start else 0, self.h, solver.x, solver.b,
                          self.dirichlet, self.dim], device=dev)
        wp.launch(set_regularisation, dim=1, inputs=[self.dirichlet, sys.mass], device=dev)

    def _apply(self, state, q) -> None:
        # cell_p of the cells that are not liquid is 0: P2G zeroes it where a cell stops being liquid
        wp.launch(subtract_gradient, dim=self.dim,
                  inputs=[self.op, self.count, q, 1.0 / self.h, self.q_to_p, state.face_u, state.face_v, state.face_w,
                          state.cell_p, self.dim], device=self.ctx.device)

    def divergence(self, state) -> dict[str, float]:
        """Divergence of the face velocity on the liquid cells of the last projection [1/s] (reads back)."""
        dev = self.ctx.device
        self.div_max.zero_()
        d2 = wp.zeros(1, dtype=wp.float64, device=dev)
        wp.launch(measure_divergence, dim=padded(self.dim), block_dim=BLOCK,
                  inputs=[self.op, self.count, state.face_u, state.face_v, state.face_w, 1.0 / self.h, self.div_max,
                          d2, padded(self.dim)], device=dev)
        n = int(self.count.numpy()[0])
        bb = float(self.cg.scal.numpy()[BB])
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
        pre = self.preconditioner()
        self.solver = self.cg = make_solver(self.system, self.ctx.device, pre, tolerance=prm.tolerance,
                                            absolute_tolerance=prm.absolute_tolerance * self.h**2,
                                            max_iterations=prm.max_iterations, refinements=prm.refinements,
                                            alloc=self.borrow(state))

    def preconditioner(self) -> str:
        pre = self.params.preconditioner
        if pre == "auto":
            pre = "multigrid" if self.possible >= AUTO_MULTIGRID_ROWS else "jacobi"  # whatever max_liquid_cells
        return pre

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
        # the CG's vectors and residual only (no CG is run, so no ``solver`` attribute: the bench reports none)
        self.cg = ConjugateGradient(self.system, self.ctx.device, tolerance=0.5, absolute_tolerance=0.0,
                                    max_iterations=1, alloc=self.borrow(state))
        self.tmp = state.scratch.borrow(self, self.cap, wp.float32, "jacobi.tmp")

    def step(self, state) -> None:
        sol = self.cg
        self._system(state, sol)
        self.system.prepare()
        src, dst = sol.x, self.tmp
        for _ in range(self.params.iterations):
            self.system.sweep(sol.b, src, dst, self.params.omega, False)
            src, dst = dst, src
        if src is not sol.x:
            wp.copy(sol.x, src)
        sol.residual()  # residual of the result, for the diagnostics (one extra pass)
        self._apply(state, sol.x)

    def diagnostics(self, state) -> dict[str, float]:
        out = self.divergence(state)
        s = self.cg.scal.numpy()
        out["jacobi_iterations"] = self.params.iterations
        out["jacobi_relative_residual_last"] = math.sqrt(float(s[RR]) / float(s[BB])) if s[BB] > 0 else 0.0
        return out
