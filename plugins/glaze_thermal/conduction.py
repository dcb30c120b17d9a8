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
  (I − θ·dt·a·L) δ = dt·a·L T for the increment δ = T' − T by Jacobi-preconditioned
  conjugate gradients, matrix-free. The loop is a ``wp.capture_while`` on a device flag
  that the solver clears on convergence or after ``max_iterations``: inside a CUDA graph
  it is a conditional node (no host read-back); run eagerly it reads the flag. Solving for the
  increment keeps float32 round-off relative to the change, not to 273 K.
- ``explicit_euler``: T' = T + dt·a·L T, stable only for dt ≤ h²/(a·c_max) with c_max
  the largest diagonal coefficient (2·dims, 3·dims with held walls). Beyond that it
  substeps by default (``beyond_limit = "substep"``) or refuses at assembly
  (``"refuse"``).
"""

from __future__ import annotations

import math
from typing import Literal

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams


class ConductionParams(StageParams):
    diffusivity: float | None = Field(None, gt=0.0, le=1.0,
                                      description="thermal diffusivity a [m²/s]; default: the medium's k/(ρc)")
    walls: Literal["insulated", "held"] = Field("insulated", description="domain-wall condition")
    wall_temperature: float = Field(273.15, gt=0.0, le=2000.0, description="temperature of held walls [K]")
    held_boundary: Literal["cell", "subcell"] = Field(
        "cell", description="where a held cell's value applies: its centre, or the surface cell_phi = 0")


class ImplicitParams(ConductionParams):
    tolerance: float = Field(1.0e-6, gt=0.0, lt=1.0,
                             description="relative residual (preconditioned norm) at which CG stops [1]")
    absolute_tolerance: float = Field(1.0e-7, ge=0.0, le=1.0,
                                      description="RMS residual per cell at which CG stops regardless [K]")
    max_iterations: int = Field(200, ge=1, le=100_000, description="CG iterations launched per solve [1]")


class CrankNicolsonParams(ImplicitParams):
    rannacher_steps: int = Field(2, ge=0, le=1000,
                                 description="backward-Euler substeps at the start (Rannacher smoothing) [1]")


class ExplicitParams(ConductionParams):
    beyond_limit: Literal["substep", "refuse"] = Field(
        "substep", description="what to do when dt exceeds the stability limit")
    safety: float = Field(0.9, gt=0.0, le=1.0, description="fraction of the stability limit used per substep [1]")


THETA_MIN = wp.constant(0.01)
SHARDS = wp.constant(256)


@wp.func
def add_to_shard(part: wp.array2d(dtype=wp.float64), row: int, i: int, j: int, k: int, ny: int, nz: int,
                 value: wp.float64):
    """Atomic add of a dot-product term into one of SHARDS partial sums of ``row``.

    Neighbouring threads hit different addresses, so a reduction over millions of cells
    does not serialise on one atomic; ``fold_shards`` adds the partials up afterwards. Zero
    terms (uniform regions, held cells) issue no atomic at all."""
    if value != wp.float64(0.0):
        wp.atomic_add(part, row, ((i * ny + j) * nz + k) % SHARDS, value)


@wp.kernel
def fold_shards(part: wp.array2d(dtype=wp.float64), row: int, scal: wp.array(dtype=wp.float64), slot: int):
    """scal[slot] += Σ part[row, :], and clear the partials for the next reduction."""
    s = wp.tid()
    wp.atomic_add(scal, slot, part[row, s])
    part[row, s] = wp.float64(0.0)


@wp.func
def neighbour_sum(T: wp.array3d(dtype=wp.float32), i: int, j: int, k: int, held: int, T_wall: float,
                  use_fixed_as_zero: int, fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32),
                  subcell: int):
    """Σ over the 6 neighbours of w_ij (T_j − T_i) and Σ w_ij (the diagonal), in units of 1/h².

    w = 1 between cells, 2 to a held wall (the wall is h/2 away), 1/θ to a held cell with
    ``subcell`` on. With ``use_fixed_as_zero`` the values of held cells and walls are taken
    as 0 (the operator on increments)."""
    nx = T.shape[0]
    ny = T.shape[1]
    nz = T.shape[2]
    Ti = T[i, j, k]
    s = float(0.0)
    d = float(0.0)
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
            q = ii
            if axis == 1:
                q = jj
            if axis == 2:
                q = kk
            if q >= 0 and q < n:
                Tj = T[ii, jj, kk]
                wgt = float(1.0)
                if fixed[ii, jj, kk] != wp.uint8(0):
                    if use_fixed_as_zero != 0:
                        Tj = 0.0
                    if subcell != 0:
                        pi = phi[i, j, k]
                        pj = phi[ii, jj, kk]
                        theta = float(1.0)
                        if pi < 0.0 and pj > 0.0:
                            theta = wp.clamp(pi / (pi - pj), THETA_MIN, 1.0)
                        wgt = 1.0 / theta
                s += wgt * (Tj - Ti)
                d += wgt
            elif held != 0 and n > 1:
                Tw = T_wall
                if use_fixed_as_zero != 0:
                    Tw = 0.0
                s += 2.0 * (Tw - Ti)
                d += 2.0
    return wp.vec2(s, d)


@wp.kernel
def cg_init(T: wp.array3d(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32),
            subcell: int, s: float, theta_now: wp.array(dtype=wp.float32), held: int, T_wall: float,
            delta: wp.array3d(dtype=wp.float32), r: wp.array3d(dtype=wp.float32),
            z: wp.array3d(dtype=wp.float32), p: wp.array3d(dtype=wp.float32), diag: wp.array3d(dtype=wp.float32),
            part: wp.array2d(dtype=wp.float64)):
    i, j, k = wp.tid()
    theta = theta_now[0]
    delta[i, j, k] = 0.0
    if fixed[i, j, k] != wp.uint8(0):
        r[i, j, k] = 0.0
        z[i, j, k] = 0.0
        p[i, j, k] = 0.0
        diag[i, j, k] = 1.0
        return
    nd = neighbour_sum(T, i, j, k, held, T_wall, 0, fixed, phi, subcell)
    b = s * nd[0]
    dg = 1.0 + theta * s * nd[1]
    diag[i, j, k] = dg
    r[i, j, k] = b
    zi = b / dg
    z[i, j, k] = zi
    p[i, j, k] = zi
    add_to_shard(part, 0, i, j, k, T.shape[1], T.shape[2], wp.float64(b) * wp.float64(zi))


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
def cg_start(scal: wp.array(dtype=wp.float64), active: wp.array(dtype=wp.int32), iters: wp.array(dtype=wp.int32),
             stop2: float):
    scal[3] = scal[0]
    iters[0] = 0
    active[0] = 1
    if scal[0] <= wp.float64(stop2):
        active[0] = 0


@wp.kernel
def cg_apply(p: wp.array3d(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32),
             subcell: int, s: float, theta_now: wp.array(dtype=wp.float32), held: int,
             Ap: wp.array3d(dtype=wp.float32), part: wp.array2d(dtype=wp.float64)):
    i, j, k = wp.tid()
    theta = theta_now[0]
    if fixed[i, j, k] != wp.uint8(0):
        Ap[i, j, k] = 0.0
        return
    nd = neighbour_sum(p, i, j, k, held, 0.0, 1, fixed, phi, subcell)
    v = p[i, j, k] - theta * s * nd[0]
    Ap[i, j, k] = v
    add_to_shard(part, 1, i, j, k, p.shape[1], p.shape[2], wp.float64(p[i, j, k]) * wp.float64(v))


@wp.kernel
def cg_update(p: wp.array3d(dtype=wp.float32), Ap: wp.array3d(dtype=wp.float32), diag: wp.array3d(dtype=wp.float32),
              delta: wp.array3d(dtype=wp.float32), r: wp.array3d(dtype=wp.float32), z: wp.array3d(dtype=wp.float32),
              scal: wp.array(dtype=wp.float64), part: wp.array2d(dtype=wp.float64)):
    i, j, k = wp.tid()
    pap = scal[1]
    if pap <= wp.float64(0.0):
        return
    alpha = wp.float32(scal[0] / pap)
    delta[i, j, k] = delta[i, j, k] + alpha * p[i, j, k]
    ri = r[i, j, k] - alpha * Ap[i, j, k]
    r[i, j, k] = ri
    zi = ri / diag[i, j, k]
    z[i, j, k] = zi
    add_to_shard(part, 2, i, j, k, r.shape[1], r.shape[2], wp.float64(ri) * wp.float64(zi))


@wp.kernel
def cg_direction(z: wp.array3d(dtype=wp.float32), p: wp.array3d(dtype=wp.float32), scal: wp.array(dtype=wp.float64)):
    i, j, k = wp.tid()
    beta = wp.float32(0.0)
    if scal[0] > wp.float64(0.0):
        beta = wp.float32(scal[2] / scal[0])
    p[i, j, k] = z[i, j, k] + beta * p[i, j, k]


@wp.kernel
def cg_swap(scal: wp.array(dtype=wp.float64), active: wp.array(dtype=wp.int32), iters: wp.array(dtype=wp.int32),
            rel2: float, abs2: float, max_iterations: int):
    iters[0] = iters[0] + 1
    scal[0] = scal[2]
    scal[1] = wp.float64(0.0)
    scal[2] = wp.float64(0.0)
    converged = scal[0] <= wp.float64(rel2) * scal[3] or scal[0] <= wp.float64(abs2)
    if converged or scal[0] != scal[0] or iters[0] >= max_iterations:
        active[0] = 0


@wp.kernel
def add_increment(T: wp.array3d(dtype=wp.float32), delta: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    T[i, j, k] = T[i, j, k] + delta[i, j, k]


@wp.kernel
def explicit_step(T: wp.array3d(dtype=wp.float32), fixed: wp.array3d(dtype=wp.uint8), phi: wp.array3d(dtype=wp.float32),
                  subcell: int, s: float, held: int, T_wall: float, T_out: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    if fixed[i, j, k] != wp.uint8(0):
        T_out[i, j, k] = T[i, j, k]
        return
    nd = neighbour_sum(T, i, j, k, held, T_wall, 0, fixed, phi, subcell)
    T_out[i, j, k] = T[i, j, k] + s * nd[0]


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

    @property
    def diffusivity(self) -> float:
        return self.params.diffusivity or self.ctx.materials.medium.diffusivity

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
        dev, shape = self.ctx.device, self.ctx.grid.shape
        self._work = {n: wp.zeros(shape, dtype=wp.float32, device=dev) for n in ("delta", "r", "z", "p", "Ap", "diag")}
        self.scal = wp.zeros(4, dtype=wp.float64, device=dev)
        self.part = wp.zeros((3, int(SHARDS)), dtype=wp.float64, device=dev)
        self.active = wp.zeros(1, dtype=wp.int32, device=dev)
        self.iters = wp.zeros(1, dtype=wp.int32, device=dev)
        self.substep = wp.zeros(1, dtype=wp.int32, device=dev)
        self.theta_now = wp.zeros(1, dtype=wp.float32, device=dev)
        self.s = self.ctx.dt * self.diffusivity / self.ctx.grid.cell_size**2
        n = self.ctx.grid.cell_count
        self.rel2 = self.params.tolerance**2
        self.abs2 = (self.params.absolute_tolerance**2) * n

    def step(self, state) -> None:
        w, dev, shape = self._work, self.ctx.device, self.ctx.grid.shape
        T, fixed, th = state.cell_T, state.cell_T_fixed, self.theta_now
        wp.launch(select_theta, dim=1, inputs=[self.substep, self.startup_steps, 1.0, self.theta, self.theta_now],
                  device=dev)
        self.scal.zero_()
        wp.launch(cg_init, dim=shape, inputs=[T, fixed, self.phi(state), self.subcell, self.s, th, self.held, self.params.wall_temperature,
                                              w["delta"], w["r"], w["z"], w["p"], w["diag"], self.part], device=dev)
        wp.launch(fold_shards, dim=int(SHARDS), inputs=[self.part, 0, self.scal, 0], device=dev)
        wp.launch(cg_start, dim=1, inputs=[self.scal, self.active, self.iters, self.abs2], device=dev)
        wp.capture_while(self.active, self._iterate, fixed=fixed, phi=self.phi(state))
        wp.launch(add_increment, dim=shape, inputs=[T, w["delta"]], device=dev)

    def _iterate(self, fixed, phi) -> None:
        """One preconditioned CG iteration (6 launches; each dot product is a sharded atomic sum and a fold)."""
        w, dev, shape, th = self._work, self.ctx.device, self.ctx.grid.shape, self.theta_now
        wp.launch(cg_apply, dim=shape, inputs=[w["p"], fixed, phi, self.subcell, self.s, th, self.held, w["Ap"],
                                               self.part], device=dev)
        wp.launch(fold_shards, dim=int(SHARDS), inputs=[self.part, 1, self.scal, 1], device=dev)
        wp.launch(cg_update, dim=shape, inputs=[w["p"], w["Ap"], w["diag"], w["delta"], w["r"], w["z"], self.scal,
                                                self.part], device=dev)
        wp.launch(fold_shards, dim=int(SHARDS), inputs=[self.part, 2, self.scal, 2], device=dev)
        wp.launch(cg_direction, dim=shape, inputs=[w["z"], w["p"], self.scal], device=dev)
        wp.launch(cg_swap, dim=1, inputs=[self.scal, self.active, self.iters, self.rel2, self.abs2,
                                          self.params.max_iterations], device=dev)

    def diagnostics(self, state) -> dict[str, float]:
        rz = float(self.scal.numpy()[0])
        return {"cg_iterations_last": int(self.iters.numpy()[0]),
                "cg_residual_rms_last_K": math.sqrt(max(rz, 0.0) / self.ctx.grid.cell_count),
                "diffusivity_m2_s": self.diffusivity}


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

    def step(self, state) -> None:
        for _ in range(self.substeps):
            wp.launch(explicit_step, dim=self.ctx.grid.shape,
                      inputs=[state.cell_T, state.cell_T_fixed, self._no_phi, 0, self.s, self.held,
                              self.params.wall_temperature, self.tmp], device=self.ctx.device)
            wp.copy(state.cell_T, self.tmp)

    def diagnostics(self, state) -> dict[str, float]:
        return {"substeps": self.substeps, "dt_limit_s": self.dt_limit, "diffusivity_m2_s": self.diffusivity}
