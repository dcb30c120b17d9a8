"""Forces on the MAC-grid velocity: gravity, wind, viscosity (paper §3.1, the external force F and μ).

Applied to every face that carries liquid (face mark 1; P2G makes these exactly the
non-solid faces of liquid cells), launched over P2G's compact list of liquid cells, so the
cost follows the liquid, not the box:

- gravity: u ← u + g·dt.
- wind, a prescribed air velocity U(x) (``uniform``: U = ``wind``; ``power``: the
  atmospheric power law U(y) = ``wind``·((y − ``wind_ground``)/``wind_reference_height``)^α
  above the ground height and 0 below, y being the vertical axis), acting on the liquid
  as a linear drag relaxation du/dt = k·(U − u) with rate k = ``wind_rate`` [1/s],
  integrated exactly over the substep: u ← U + (u − U)·exp(−k·dt) (stable at any dt,
  never overshoots U). ``wind_applies_to = "surface"`` drags only faces next to an air
  cell (the exposed skin and single drops); ``"all"`` every liquid face. A physical
  estimate for a drop of radius r with drag coefficient C_d is
  k ≈ (3/8)·C_d·(ρ_air/ρ_liquid)·|U − u|/r (≈ 2.4 s⁻¹ for r = 1 mm, C_d = 0.5, 10 m/s).
- viscosity μ: u ← u + ν·dt·∇²u on faces between two liquid cells (ν = μ/ρ_liquid; the
  neighbour faces that hold no liquid are left out, which is a zero-stress free surface;
  solid faces are no-slip: with P2G's level set (``cell_solid_phi``) the wall is placed at its
  sub-cell distance by a ghost value (a film's speed depends on where the wall is: Nusselt's
  ū ∝ δ²), with staircase solids the solid face holds 0). Explicit, stable for
  ν·dt_v/h² ≤ 1/(2·D) with D the grid's dimensions (2 or 3): the stage splits the substep
  into n = ⌈ν·dt·2D/(0.9·h²)⌉ sweeps, fixed at assembly, and refuses more than
  ``viscosity_max_sweeps`` (then use more substeps). For water at 0 °C (μ = 1.79e-3 Pa·s)
  on h = 1 mm cells one sweep covers dt ≤ 0.084 s in 3-D.
"""

from __future__ import annotations

import math
from typing import Literal

import warp as wp
from pydantic import Field, field_validator

from glaze_core import Stage, StageParams

from . import common
from .common import AIR, axis_step, kind_at, padded
from .faces import interior_face_kernel, liquid_face_kernel
from .fields import FACE_FIELDS, FACE_MARK_FIELDS, LIST_FIELDS, FaceMarks

from glaze_core.model import Acceleration, Length, Velocity
from glaze_core.physics import G


class ForcesParams(StageParams):
    gravity: Acceleration = Field((0.0, -G, 0.0), description="gravitational acceleration g [m/s²], each |g_i| ≤ 1000")
    wind: Velocity = Field((0.0, 0.0, 0.0), description="wind velocity U (at the reference height for 'power') "
                                                      "[m/s], each |U_i| ≤ 200")
    wind_profile: Literal["uniform", "power"] = Field("uniform", description="shape of the wind field")
    wind_ground: float = Field(0.0, ge=-1.0e4, le=1.0e4, description="height y where the power profile is 0 [m]")
    wind_reference_height: Length(1.0e4) = Field(1.0,
                                         description="height above the ground where U = wind (power profile) [m]")
    wind_exponent: float = Field(1.0 / 7.0, ge=0.0, le=1.0, description="power-law exponent α [1]")
    wind_rate: float = Field(1.0, ge=0.0, le=1.0e4, description="drag relaxation rate k toward the wind [1/s]")
    wind_applies_to: Literal["surface", "all"] = Field("surface",
                                                       description="liquid faces the wind drags: next to air, or all")
    viscosity: float = Field(1.79e-3, ge=0.0, le=1.0e3, description="dynamic viscosity μ of the liquid [Pa·s]")
    viscosity_max_sweeps: int = Field(1000, ge=1, le=100_000,
                                      description="most explicit viscosity sweeps per substep before refusing [1]")

    @field_validator("gravity")
    @classmethod
    def _g(cls, v):
        if any(abs(c) > 1000.0 for c in v):
            raise ValueError("each gravity component must lie within ±1000 m/s²")
        return v

    @field_validator("wind")
    @classmethod
    def _w(cls, v):
        if any(abs(c) > 200.0 for c in v):
            raise ValueError("each wind component must lie within ±200 m/s")
        return v


@wp.func
def face_exposed(kind: wp.array3d(dtype=wp.int32), open_walls: int, axis: int, i: int, j: int, k: int) -> bool:
    """True when a cell beside the face is air or has an air 6-neighbour."""
    for side in range(2):
        c = wp.vec3i(i, j, k) - axis_step(axis, 1 - side)
        if kind_at(kind, open_walls, c[0], c[1], c[2]) == AIR:
            return True
        for a in range(3):
            for d in range(2):
                n = c + axis_step(a, 2 * d - 1)
                if kind_at(kind, open_walls, n[0], n[1], n[2]) == AIR:
                    return True
    return False


@wp.struct
class BodyForces:
    """The body-force parameters of a substep (``force_face``): g·dt [m/s], the wind [m/s], its profile (1: power
    law, u(z) = wind·(z/ref_height)^alpha above ``ground`` [m]), the relaxation 1 − e^(−rate·dt) [1], whether only
    faces near air feel it, the grid's origin y and cell size [m]."""

    g_dt: wp.vec3
    wind: wp.vec3
    profile: int
    ground: float
    ref_height: float
    alpha: float
    relax: float
    surface_only: int
    origin_y: float
    h: float


@wp.func
def force_face(face: wp.array3d(dtype=wp.float32), mark: FaceMarks,
               kind: wp.array3d(dtype=wp.int32), ow: int, axis: int, f: wp.vec3i, a: BodyForces):
    """Gravity and wind drag on face f of ``axis`` (skipped unless it holds liquid)."""
    if int(mark[f[0], f[1], f[2]]) <= 0:  # empty (0) or solid (−1, velocity held at 0)
        return
    wind = a.wind[axis]
    u = face[f[0], f[1], f[2]] + a.g_dt[axis]
    if a.relax > 0.0:
        if a.surface_only == 0 or face_exposed(kind, ow, axis, f[0], f[1], f[2]):
            U = wind
            if a.profile == 1:
                y = a.origin_y + (float(f[1]) + 0.5) * a.h
                if axis == 1:
                    y = a.origin_y + float(f[1]) * a.h
                z = y - a.ground
                U = 0.0
                if z > 0.0:
                    U = wind * wp.pow(z / a.ref_height, a.alpha)
            u = U + (u - U) * (1.0 - a.relax)
    face[f[0], f[1], f[2]] = u


@wp.func
def face_phi(phi: wp.array3d(dtype=wp.float32), axis: int, f: wp.vec3i) -> float:
    """Level set at face f of ``axis``: the mean of the cells on its two sides (one at the domain's edge)."""
    lo = f - axis_step(axis, 1)
    s = float(0.0)
    n = float(0.0)
    if lo[axis] >= 0:
        s += phi[lo[0], lo[1], lo[2]]
        n += 1.0
    if f[axis] < phi.shape[axis]:
        s += phi[f[0], f[1], f[2]]
        n += 1.0
    return s / n


@wp.func
def diffuse_face(face_in: wp.array3d(dtype=wp.float32), mark: FaceMarks, axis: int, f: wp.vec3i,
                 s: float, phi: wp.array3d(dtype=wp.float32), use_phi: int, h: float,
                 face_out: wp.array3d(dtype=wp.float32)):
    """One explicit sweep of u_f += s·Σ_n (u_n − u_f) over the 6 neighbour faces n of the same axis. A neighbour
    with no liquid is left out (zero-stress free surface); a solid one gives no-slip: with the level set, the
    wall lies θ = φ_f/h of the way to it and the ghost value u_f·(1 − 1/θ) vanishes there (ghost fluid, θ ≥ ¼);
    with staircase solids the solid face holds 0."""
    u = face_in[f[0], f[1], f[2]]
    lap = float(0.0)
    theta = float(1.0)
    if use_phi != 0:
        theta = wp.clamp(face_phi(phi, axis, f) / h, 0.25, 1.0)
    for a in range(3):
        for d in range(2):
            n = f + axis_step(a, 2 * d - 1)
            if n[0] >= 0 and n[0] < face_in.shape[0] and n[1] >= 0 and n[1] < face_in.shape[1] and \
                    n[2] >= 0 and n[2] < face_in.shape[2]:
                m = int(mark[n[0], n[1], n[2]])
                if use_phi != 0 and m <= 0 and face_phi(phi, axis, n) < 0.0:
                    lap -= u / theta  # ghost u·(1 − 1/θ) minus u
                elif m != 0:  # liquid, or solid (velocity 0)
                    lap += face_in[n[0], n[1], n[2]] - u
    face_out[f[0], f[1], f[2]] = u + s * lap


@wp.struct
class Viscosity:
    """One explicit viscosity sweep's parameters: s = ν·dt/h² [1], the solid level set [m] (if ``use_phi``), h [m]."""

    s: float
    phi: wp.array3d(dtype=wp.float32)
    use_phi: int
    h: float


@wp.func
def diffuse_into(face: wp.array3d(dtype=wp.float32), mark: FaceMarks,
                 out: wp.array3d(dtype=wp.float32), axis: int, f: wp.vec3i, a: Viscosity):
    """The sweep at an interior face, into the scratch array ``out``."""
    diffuse_face(face, mark, axis, f, a.s, a.phi, a.use_phi, a.h, out)


@wp.func
def copy_back(face: wp.array3d(dtype=wp.float32), mark: FaceMarks,
              swept: wp.array3d(dtype=wp.float32), axis: int, f: wp.vec3i, a: Viscosity):
    """The swept value of an interior face back into the face array."""
    face[f[0], f[1], f[2]] = swept[f[0], f[1], f[2]]


class GravityWindViscosity(Stage):
    """Gravity, wind drag toward a prescribed air velocity (exact exponential), explicit viscosity μ."""

    slot = "forces"
    name = "gravity_wind"
    Params = ForcesParams
    reads = (*FACE_FIELDS, *FACE_MARK_FIELDS, "cell_kind", "grid_open_walls", *LIST_FIELDS)
    writes = FACE_FIELDS

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        h = ctx.grid.cell_size
        self.dims = max(1, sum(1 for n in ctx.grid.shape if n > 1))
        self.nu = params.viscosity / ctx.materials.liquid.density
        self.dt_limit = (0.9 * h * h / (2.0 * self.dims * self.nu)) if self.nu > 0 else math.inf
        self.sweeps = 0 if self.nu == 0 else max(1, math.ceil(ctx.dt / self.dt_limit))
        if self.sweeps > params.viscosity_max_sweeps:
            raise ValueError(f"viscosity: dt = {ctx.dt:.4g} s needs {self.sweeps} explicit sweeps "
                             f"(limit ν·dt/h² ≤ 1/{2 * self.dims}, dt ≤ {self.dt_limit:.4g} s per sweep), more than "
                             f"viscosity_max_sweeps = {params.viscosity_max_sweeps}; raise simulation.substeps")

    def setup(self, state) -> None:
        g = self.ctx.grid
        self.h = g.cell_size
        self.origin_y = g.origin[1]
        self.relax = 1.0 - math.exp(-self.params.wind_rate * self.ctx.dt)
        self.s = self.nu * (self.ctx.dt / max(self.sweeps, 1)) / self.h**2
        # a liquid cell holds at least one particle; grid-stride loops over the list beyond MAX_LIST_THREADS
        self.dim = min(padded(max(1, min(g.cell_count, state.capacity))), common.MAX_LIST_THREADS)
        self.cells = state.cell_liquid_list.flatten()
        self.use_phi = int(state.has("cell_solid_phi"))
        self.phi = state.cell_solid_phi if self.use_phi else wp.zeros((1, 1, 1), dtype=wp.float32, device=self.ctx.device)
        # the sweep's output faces [m/s], float32, each shaped like its face field (u, v, w): written and read inside
        # one step, so borrowed (shared with other stages' scratch)
        self.tmp = [state.scratch.borrow(self, getattr(state, n).shape, wp.float32, f"tmp_{n}")
                    for n in FACE_FIELDS] if self.sweeps else []
        p = self.params
        self.body = BodyForces()
        self.body.g_dt = wp.vec3(*p.gravity) * self.ctx.dt
        self.body.wind = wp.vec3(*p.wind)
        self.body.profile = 1 if p.wind_profile == "power" else 0
        self.body.ground = p.wind_ground
        self.body.ref_height = p.wind_reference_height
        self.body.alpha = p.wind_exponent
        self.body.relax = self.relax
        self.body.surface_only = 1 if p.wind_applies_to == "surface" else 0
        self.body.origin_y = self.origin_y
        self.body.h = self.h
        self.viscosity = Viscosity()
        self.viscosity.s, self.viscosity.phi, self.viscosity.use_phi, self.viscosity.h = (self.s, self.phi,
                                                                                          self.use_phi, self.h)
        self.kernels = (liquid_face_kernel(force_face, BodyForces), interior_face_kernel(diffuse_into, Viscosity),
                        interior_face_kernel(copy_back, Viscosity))

    def step(self, state) -> None:
        dev = self.ctx.device
        faces = [getattr(state, n) for n in FACE_FIELDS]
        masses = [getattr(state, n) for n in FACE_MARK_FIELDS]
        common = [self.cells, state.grid_liquid_cells, state.cell_kind, state.grid_open_walls, *faces, *masses]
        forces, sweep, back = self.kernels
        wp.launch(forces, dim=self.dim, inputs=[*common, self.body, self.dim], device=dev)
        for _ in range(self.sweeps):
            wp.launch(sweep, dim=self.dim, inputs=[*common, *self.tmp, self.viscosity, self.dim], device=dev)
            wp.launch(back, dim=self.dim, inputs=[*common, *self.tmp, self.viscosity, self.dim], device=dev)

    def diagnostics(self, state) -> dict[str, float]:
        return {"viscosity_sweeps": self.sweeps, "viscosity_dt_limit_s": self.dt_limit}
