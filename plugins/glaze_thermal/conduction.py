"""Cell conduction ∂T/∂t = a∇²T (paper eq. 7) on the grid medium.

The 7-point Laplacian on cells (2-D scenes, one cell thick, get no z-neighbours);
cells marked in ``cell_T_fixed`` hold their value (Dirichlet); domain walls are either
insulated (zero flux) or held at ``wall_temperature`` (the wall sits on the boundary
face, half a cell from the cell centre). With ``held_boundary = "subcell"`` the held value
applies on the surface φ = 0 of the signed-distance field ``cell_phi`` (negative in free
cells, positive in held ones) instead of at the held cell's centre: the free–held link
gets the weight 1/θ, θ = φ_i/(φ_i − φ_j) ∈ [0.01, 1] (Gibou et al. 2002), which makes a
curved held boundary second-order accurate instead of first-order (staircase).

- ``crank_nicolson`` (θ = ½, second order in time, A-stable; its first
  ``rannacher_steps`` substeps are backward Euler, Rannacher's start-up, which damps the
  ringing CN otherwise gives on rough initial data when dt·a/h² ≫ 1) and ``backward_euler``
  (θ = 1, first order, L-stable: no oscillation at very large dt·a/h²) solve
  (I − θ·dt·a·L) δ = dt·a·L T for the increment δ = T' − T with the core's one
  preconditioned CG (``glaze_core.solvers``; ``preconditioner`` Jacobi or a multigrid
  V-cycle), matrix-free (``HeatOperator``: the rows are the cells not held at assembly,
  so held air costs nothing; a free cell's faces to held cells and walls are Dirichlet
  faces with the weights above, read on the fly). On grids larger than the band below, the
  rows follow the change (``glaze_core.tiles``): each substep a pass over the free cells marks
  the 8³-cell tiles holding a cell whose s·L T could change its float32 temperature
  (|s·L T| > |T|·2⁻²⁴), the rows are the free cells of those tiles grown by ``band_tiles``
  tiles — 14 decay lengths √(θ·s) of the implicit step's response, where it has fallen to
  e⁻¹⁴ ≈ 1e-6 of its source — and a free cell outside the rows holds δ = 0 (a Dirichlet face
  for the rows beside it); uniform free air costs one pass, not a solve. Measured on the CPU
  (a 10 K hot spot in a 128² disc, s = 0.2, 40 substeps): 3,456 rows instead of 8,224, the
  temperatures within one float32 ulp (3e-5 K) of the solve on every free cell
  (docs/performance.md, docs/results/2026-12-16-issue10-cpu/: in a scene where rain crosses the whole box the
  band soon covers it). The loop is a
  ``wp.capture_while`` on a device flag that the solver clears on convergence (‖r‖ ≤ ``tolerance``·‖b‖, or the RMS residual ≤
  ``absolute_tolerance``) or after ``max_iterations``: inside a CUDA graph it is a
  conditional node (no host read-back); run eagerly it reads the flag. CG starts from the
  last increment (``warm_start``) and restarts once from the true residual. Solving for
  the increment keeps float32 round-off relative to the change, not to 273 K.
- ``explicit_euler``: T' = T + dt·a·L T, stable only for dt ≤ h²/(a·c_max) with c_max
  the largest diagonal coefficient (2·dims, 3·dims with held walls). Beyond that it
  substeps by default (``beyond_limit = "substep"``) or refuses at assembly
  (``"refuse"``).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.physics import T_MELT
from glaze_core.solvers import Operator, OperatorFuncs, make_solver
from glaze_core.solvers.stencil import neighbour_flat
from glaze_core.tiles import TILE, ActiveTiles, mark_around

from .boundary_heat import held_link_heat
from .links import face_link


class ConductionParams(StageParams):
    diffusivity: float | None = Field(None, gt=0.0, le=1.0,
                                      description="thermal diffusivity a [m²/s]; default: the medium's k/(ρc)")
    walls: Literal["insulated", "held"] = Field("insulated", description="domain-wall condition")
    wall_temperature: float = Field(T_MELT, gt=0.0, le=2000.0, description="temperature of held walls [K]")
    held_boundary: Literal["cell", "subcell"] = Field(
        "cell", description="where a held cell's value applies: its centre, or the surface cell_phi = 0")


class ImplicitParams(ConductionParams):
    tolerance: float = Field(1.0e-6, gt=0.0, lt=1.0,
                             description="relative residual ‖r‖/‖b‖ at which CG stops [1]")
    absolute_tolerance: float = Field(1.0e-7, ge=0.0, le=1.0,
                                      description="RMS residual per cell at which CG stops regardless [K]")
    max_iterations: int = Field(200, ge=1, le=100_000, description="CG iterations at most per solve [1]")
    refinements: int = Field(1, ge=0, le=10, description="CG restarts from the true residual after convergence [1]")
    warm_start: bool = Field(True, description="start CG from the last substep's increment (else from 0)")
    preconditioner: Literal["jacobi", "multigrid"] = Field(
        "jacobi", description="Jacobi (diagonal), or one multigrid V-cycle per iteration (worth it when dt·a/h² ≫ 1)")


class CrankNicolsonParams(ImplicitParams):
    rannacher_steps: int = Field(2, ge=0, le=1000,
                                 description="backward-Euler substeps at the start (Rannacher smoothing) [1]")


class ExplicitParams(ConductionParams):
    beyond_limit: Literal["substep", "refuse"] = Field(
        "substep", description="what to do when dt exceeds the stability limit")
    safety: float = Field(0.9, gt=0.0, le=1.0, description="fraction of the stability limit used per substep [1]")


HALF_ULP = wp.constant(2.0**-24)
"""Half a unit in the last place of a float32, relative: an increment below |T|·HALF_ULP does not change T."""


@wp.func
def neighbour_sum(T: wp.array3d(dtype=wp.float32), i: int, j: int, k: int, held: int, T_wall: float,
                  fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32), subcell: int) -> float:
    """Σ over the faces of free cell (i, j, k) of w (T_j − T_i) (``face_link``'s weights), in units of 1/h²."""
    Ti = T[i, j, k]
    s = float(0.0)
    for f in range(6):
        link = face_link(fixed, phi, subcell, held, i, j, k, f)
        if link[1] >= 0.0:
            Tj = T_wall
            c = wp.vec3i(i, j, k)
            c[f // 2] = c[f // 2] + 2 * (f % 2) - 1
            if c[0] >= 0 and c[1] >= 0 and c[2] >= 0 and c[0] < T.shape[0] and c[1] < T.shape[1] and c[2] < T.shape[2]:
                Tj = T[c[0], c[1], c[2]]
            s += link[0] * (Tj - Ti)
    return s


@wp.struct
class HeatOperator:
    """The arrays I − θ·s·L reads (matrix-free). Rows: the cells held nowhere at assembly — with ``listed`` the
    list ``cells`` (flat indices) and ``slot`` (cell → row), else every cell (row = flat index); a cell held later
    is the decoupled row δ = 0. θ of the substep on the device, s = dt·a/h²."""

    cells: wp.array(dtype=wp.int32)
    slot: wp.array(dtype=wp.int32)
    listed: int
    fixed: wp.array3d(dtype=wp.uint8)
    phi: wp.array3d(dtype=wp.float32)
    subcell: int
    held: int
    theta_now: wp.array(dtype=wp.float32)
    s: float


@wp.func
def heat_cell(op: HeatOperator, a: int) -> int:
    if op.listed != 0:
        return op.cells[a]
    return a


@wp.func
def heat_face(op: HeatOperator, a: int, flat: int, f: int) -> wp.vec2:
    """(θ·s·w, sort) of face f: linked to a free cell, Dirichlet to a held cell or wall, none otherwise."""
    ny = op.fixed.shape[1]
    nz = op.fixed.shape[2]
    i = flat // (ny * nz)
    j = (flat // nz) % ny
    k = flat % nz
    if op.fixed[i, j, k] != wp.uint8(0):
        return wp.vec2(0.0, -1.0)
    link = face_link(op.fixed, op.phi, op.subcell, op.held, i, j, k, f)
    if link[1] > 0.0 and op.listed != 0:
        if op.slot[neighbour_flat(flat, f, ny, nz)] < 0:  # a free cell that is no row this substep: δ = 0 there
            link[1] = 0.0
    return wp.vec2(op.theta_now[0] * op.s * link[0], link[1])


@wp.func
def heat_across(op: HeatOperator, flat: int, f: int) -> int:
    n = neighbour_flat(flat, f, op.fixed.shape[1], op.fixed.shape[2])
    if op.listed != 0:
        return op.slot[n]
    return n


HEAT = OperatorFuncs(HeatOperator, heat_cell, heat_face, heat_across)


@wp.kernel
def assemble_rhs(op: HeatOperator, count: wp.array(dtype=wp.int32), T: wp.array3d(dtype=wp.float32), T_wall: float,
                 warm: int, delta: wp.array(dtype=wp.float32), b: wp.array(dtype=wp.float32),
                 dense: wp.array(dtype=wp.float32), from_dense: int, stride: int):
    """b = s·L T and the start δ of each row (0 in held cells, and everywhere without ``warm``); ``from_dense``:
    the warm start is the last δ of the row's cell on the grid (the rows change between substeps)."""
    ny = T.shape[1]
    nz = T.shape[2]
    for a in range(wp.tid(), count[0], stride):
        flat = heat_cell(op, a)
        i = flat // (ny * nz)
        j = (flat // nz) % ny
        k = flat % nz
        if op.fixed[i, j, k] != wp.uint8(0):
            b[a] = 0.0
            delta[a] = 0.0
        else:
            b[a] = op.s * neighbour_sum(T, i, j, k, op.held, T_wall, op.fixed, op.phi, op.subcell)
            if warm == 0:
                delta[a] = 0.0
            elif from_dense != 0:
                delta[a] = dense[flat]


@wp.kernel
def select_theta(substep: wp.array(dtype=wp.int32), startup_steps: int, theta_startup: float, theta_main: float,
                 theta_now: wp.array(dtype=wp.float32)):
    """θ of this substep (backward Euler during the start-up), and count the substep."""
    if substep[0] < startup_steps:
        theta_now[0] = theta_startup
    else:
        theta_now[0] = theta_main
    substep[0] = substep[0] + 1


@wp.kernel
def add_increment(op: HeatOperator, count: wp.array(dtype=wp.int32), T: wp.array(dtype=wp.float32),
                  delta: wp.array(dtype=wp.float32), dense: wp.array(dtype=wp.float32), stride: int):
    """T += δ on the rows (T flattened); with listed rows also copy δ onto the grid (``dense``, flattened)."""
    for a in range(wp.tid(), count[0], stride):
        c = heat_cell(op, a)
        T[c] = T[c] + delta[a]
        if op.listed != 0:
            dense[c] = delta[a]


@wp.kernel
def mark_changing(free: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), T: wp.array3d(dtype=wp.float32),
                  fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32), subcell: int, held: int,
                  T_wall: float, s: float, n: wp.vec3i, tshape: wp.vec3i, mark: wp.array(dtype=wp.int32),
                  stride: int):
    """Mark the tile of every free cell whose right-hand side s·L T could change its temperature in float32:
    |s·L T| above half a unit in the last place of T (|T|·2⁻²⁴)."""
    for a in range(wp.tid(), count[0], stride):
        flat = free[a]
        c = wp.vec3i(flat // (n[1] * n[2]), (flat // n[2]) % n[1], flat % n[2])
        Tc = T[c[0], c[1], c[2]]
        if wp.abs(s * neighbour_sum(T, c[0], c[1], c[2], held, T_wall, fixed, phi, subcell)) > wp.abs(Tc) * HALF_ULP:
            mark_around(c, 0, n, tshape, mark)


@wp.kernel
def release_rows(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), slot: wp.array(dtype=wp.int32),
                 kept: wp.array(dtype=wp.int32), kept_count: wp.array(dtype=wp.int32), stride: int):
    """Before the rows are rebuilt: the last substep's rows lose their slot (−1: no row) and are kept for
    ``forget_rows``."""
    for a in range(wp.tid(), count[0], stride):
        c = cells[a]
        slot[c] = -1
        kept[a] = c
    if wp.tid() == 0:
        kept_count[0] = count[0]


@wp.func
def free_cell(fixed: wp.array3d(dtype=wp.uint8), i: int, j: int, k: int) -> bool:
    """The rows of the implicit solve are the free cells (not held at a temperature)."""
    return fixed[i, j, k] == wp.uint8(0)


@wp.kernel
def forget_rows(cells: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), dense: wp.array(dtype=wp.float32),
                stride: int):
    """δ = 0 on the grid at the last substep's rows (after the warm start read it)."""
    for a in range(wp.tid(), count[0], stride):
        dense[cells[a]] = 0.0


@wp.kernel
def explicit_step(T: wp.array3d(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32),
                  subcell: int, s: float, held: int, T_wall: float, T_out: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    if fixed[i, j, k] != wp.uint8(0):
        T_out[i, j, k] = T[i, j, k]
        return
    T_out[i, j, k] = T[i, j, k] + s * neighbour_sum(T, i, j, k, held, T_wall, fixed, phi, subcell)


BAND_DECAY_LENGTHS = 14.0
"""Width of the band of rows kept around the cells whose temperature changes, in decay lengths of the implicit
step's response: (I − θ·s·L)⁻¹ falls off as exp(−d/ℓ) with distance d [cells], ℓ = √(θ·s), so at d = 14·ℓ a
change is e⁻¹⁴ ≈ 1e-6 of its source, the CG's default tolerance (taken with θ = 1, the start-up's)."""


def band_tiles(s: float) -> int:
    """Tiles of ``TILE`` cells the rows reach beyond a changing cell's tile, for s = dt·a/h² (at least 1)."""
    return max(1, math.ceil(BAND_DECAY_LENGTHS * math.sqrt(s) / int(TILE)))


class _Conduction(Stage):
    slot = "conduction"
    reads = ("cell_T", "cell_T_fixed")
    writes = ("cell_T",)

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        self.subcell = 1 if params.held_boundary == "subcell" else 0
        if self.subcell:
            self.reads = (*self.reads, "cell_phi")

    def phi(self, state) -> wp.array:
        """The signed-distance field, or the held mask as a dummy argument when subcell is off."""
        return state.cell_phi if self.subcell else self._no_phi

    def setup(self, state) -> None:
        self._no_phi = wp.zeros((1, 1, 1), dtype=wp.float32, device=self.ctx.device)
        self.reservoir = wp.zeros(1, dtype=wp.float64, device=self.ctx.device)  # heat from held cells/walls [J]

    def record_reservoir_heat(self, state, delta, theta) -> None:
        """Add the heat the free cells received through held links this substep (energy ledger)."""
        C_s = self.ctx.materials.medium.volumetric_heat_capacity * self.ctx.grid.cell_volume * self.s
        wp.launch(held_link_heat, dim=self.ctx.grid.shape,
                  inputs=[state.cell_T, delta, theta, state.cell_T_fixed, self.phi(state), self.subcell, self.held,
                          self.params.wall_temperature, C_s, self.reservoir], device=self.ctx.device)

    @property
    def diffusivity(self) -> float:
        """a [m²/s], times the storm's time-lapse k (the scene's ``time_lapse``; docs/ice.md)."""
        a = self.params.diffusivity or self.ctx.materials.medium.diffusivity
        return a * self.ctx.scene.lapse

    @property
    def held(self) -> int:
        return 1 if self.params.walls == "held" else 0

    @property
    def dims(self) -> int:
        return sum(1 for n in self.ctx.grid.shape if n > 1)


class _ThetaConduction(_Conduction):
    Params = ImplicitParams
    theta = 0.5

    @property
    def startup_steps(self) -> int:
        return 0

    def setup(self, state) -> None:
        super().setup(state)
        dev, g, prm = self.ctx.device, self.ctx.grid, self.params
        n = g.cell_count
        self.substep = wp.zeros(1, dtype=wp.int32, device=dev)
        self.theta_now = wp.zeros(1, dtype=wp.float32, device=dev)
        self.s = self.ctx.dt * self.diffusivity / g.cell_size**2
        self.op = HeatOperator()
        self.op.fixed, self.op.phi, self.op.subcell, self.op.held = (state.cell_T_fixed, self.phi(state),
                                                                     self.subcell, self.held)
        self.op.theta_now, self.op.s = self.theta_now, self.s
        free = np.flatnonzero(state.cell_T_fixed.numpy().ravel() == 0).astype(np.int32)
        rows = len(free)
        self.held_links = rows < n or bool(self.held)  # else the ledger's conduction term is 0: not computed
        self.active = None
        band = band_tiles(self.s)
        tshape = [math.ceil(k / int(TILE)) for k in g.shape]
        if rows and 2 * band + 1 < max(tshape):  # the band can leave part of the grid out: rows follow the change
            self.active = ActiveTiles(g.shape, dev, dilate=band, keep_last=False)
            self.free = wp.array(free, dtype=wp.int32, device=dev)
            self.free_count = wp.array([rows], dtype=wp.int32, device=dev)
            self.op.listed = 1
            self.op.cells = wp.zeros(rows, dtype=wp.int32, device=dev)
            self.op.slot = wp.full(n, -1, dtype=wp.int32, device=dev)
            self.kept = wp.zeros(rows, dtype=wp.int32, device=dev)
            self.kept_count = wp.zeros(1, dtype=wp.int32, device=dev)
            count = wp.zeros(1, dtype=wp.int32, device=dev)
        else:
            self.op.listed = 1 if rows < n else 0  # held cells present: solve on the free ones only
            if self.op.listed:
                slot = np.zeros(n, dtype=np.int32)
                slot[free] = np.arange(rows, dtype=np.int32)
                self.op.cells = wp.array(np.pad(free, (0, 1 if rows == 0 else 0)), dtype=wp.int32, device=dev)
                self.op.slot = wp.array(slot, dtype=wp.int32, device=dev)
            else:
                self.op.cells = self.op.slot = wp.zeros(1, dtype=wp.int32, device=dev)
            count = wp.array([rows], dtype=wp.int32, device=dev)
        self.system = Operator(HEAT, self.op, count, rows, g.shape, dev, diagonal=prm.preconditioner != "multigrid")
        self.system.mass.fill_(1.0)
        self.solver = make_solver(self.system, dev, prm.preconditioner, tolerance=prm.tolerance,
                                  absolute_tolerance=prm.absolute_tolerance, max_iterations=prm.max_iterations,
                                  refinements=prm.refinements, alloc=self._borrow_but_x(state))
        # ΔT [K] on the grid for the energy ledger: a 3-D view of the solution when every cell is a row, else its
        # own array (0 where no row is) that add_increment fills; no free cell at all: no held link, no ledger term
        self.increment = None
        if not self.op.listed:
            self.increment = self.solver.x.reshape(g.shape)
        elif rows:
            self.increment = wp.zeros(g.shape, dtype=wp.float32, device=dev)
        self._dense = self.increment.flatten() if self.op.listed and rows else self.solver.x

    def _borrow_but_x(self, state):
        """``alloc(shape, dtype, name)`` for the solver: the CG's x (the increment δ: the next substep's warm start
        and the ledger's ΔT) is the stage's own; b (assembled every step), r, z, p and the V-cycle's levels (rebuilt
        by every solve) live only during the step, so they borrow from the state's scratch pool
        (``glaze_core.scratch``) and share bytes with the other stages' temporaries."""
        def alloc(shape, dtype, name=""):
            if name == "cg.x":
                return wp.zeros(shape, dtype=dtype, device=self.ctx.device)
            return state.scratch.borrow(self, shape, dtype, name)
        return alloc

    def _follow_change(self, state) -> None:
        """The rows of this substep: the free cells of the tiles within ``band_tiles`` of a changing cell."""
        act, sys = self.active, self.system
        wp.launch(mark_changing, dim=sys.dim,
                  inputs=[self.free, self.free_count, state.cell_T, state.cell_T_fixed, self.phi(state), self.subcell,
                          self.held, self.params.wall_temperature, self.s, act.n, act.tshape, act.mark, sys.dim],
                  device=self.ctx.device)
        act.update()
        wp.launch(release_rows, dim=sys.dim, inputs=[self.op.cells, sys.count, self.op.slot, self.kept,
                                                     self.kept_count, sys.dim], device=self.ctx.device)
        act.list_cells(free_cell, state.cell_T_fixed, sys.count, self.op.cells, self.op.slot)

    def step(self, state) -> None:
        dev, sol, sys = self.ctx.device, self.solver, self.system
        wp.launch(select_theta, dim=1, inputs=[self.substep, self.startup_steps, 1.0, self.theta, self.theta_now],
                  device=dev)
        following = self.active is not None
        if following:
            self._follow_change(state)
        sys.launch(assemble_rhs, state.cell_T, self.params.wall_temperature, 1 if self.params.warm_start else 0,
                   sol.x, sol.b, self._dense, int(following))
        if following:  # the grid's δ is 0 but on this substep's rows again (the ledger reads it)
            wp.launch(forget_rows, dim=sys.dim, inputs=[self.kept, self.kept_count, self._dense, sys.dim], device=dev)
        sol.solve()
        sys.launch(add_increment, state.cell_T.flatten(), sol.x, self._dense)
        if self.increment is not None and self.held_links:
            self.record_reservoir_heat(state, self.increment, self.theta_now)

    def diagnostics(self, state) -> dict[str, float]:
        st = self.solver.stats()
        return {"cg_iterations_last": st["iterations"], "cg_residual_rms_last_K": st["residual_rms"],
                "cg_relative_residual_last": st["relative_residual"],
                "diffusivity_m2_s": self.diffusivity, "reservoir_heat_J": float(self.reservoir.numpy()[0])}


class CrankNicolsonConduction(_ThetaConduction):
    """Cell conduction ∂T/∂t = a∇²T by Crank–Nicolson (eq. 7), preconditioned CG, stable at any dt."""

    name = "crank_nicolson"
    Params = CrankNicolsonParams
    theta = 0.5

    @property
    def startup_steps(self) -> int:
        return self.params.rannacher_steps


class BackwardEulerConduction(_ThetaConduction):
    """Cell conduction by backward Euler: first order, L-stable (no ringing at huge dt)."""

    name = "backward_euler"
    theta = 1.0


class ExplicitEulerConduction(_Conduction):
    """Cell conduction by explicit Euler; substeps (or refuses) beyond dt ≤ h²/(a·c_max)."""

    name = "explicit_euler"
    Params = ExplicitParams

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        if self.subcell:
            raise ValueError("held_boundary = 'subcell' is supported by the implicit schemes only "
                             "(its 1/θ weights can make the explicit limit arbitrarily small)")
        c_max = (3 if self.held else 2) * max(self.dims, 1)
        self.dt_limit = ctx.grid.cell_size**2 / (self.diffusivity * c_max)
        n = max(1, math.ceil(ctx.dt / (self.params.safety * self.dt_limit)))
        if n > 1 and self.params.beyond_limit == "refuse":
            raise ValueError(f"dt = {ctx.dt:.4g} s exceeds the explicit stability limit {self.dt_limit:.4g} s "
                             f"(h²/(a·{c_max})); use beyond_limit = 'substep' or an implicit scheme")
        self.substeps = n

    def setup(self, state) -> None:
        super().setup(state)
        self.tmp = wp.zeros(self.ctx.grid.shape, dtype=wp.float32, device=self.ctx.device)
        self.s = (self.ctx.dt / self.substeps) * self.diffusivity / self.ctx.grid.cell_size**2
        # the ledger evaluates explicit fluxes at the current T: weight 1 on the "new" value, δ unused
        self._at_current_T = wp.ones(1, dtype=wp.float32, device=self.ctx.device)

    def step(self, state) -> None:
        for _ in range(self.substeps):
            self.record_reservoir_heat(state, self.tmp, self._at_current_T)
            wp.launch(explicit_step, dim=self.ctx.grid.shape,
                      inputs=[state.cell_T, state.cell_T_fixed, self._no_phi, 0, self.s, self.held,
                              self.params.wall_temperature, self.tmp], device=self.ctx.device)
            wp.copy(state.cell_T, self.tmp)

    def diagnostics(self, state) -> dict[str, float]:
        return {"substeps": self.substeps, "dt_limit_s": self.dt_limit, "diffusivity_m2_s": self.diffusivity,
                "reservoir_heat_J": float(self.reservoir.numpy()[0])}
