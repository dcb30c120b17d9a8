"""Adhesion of the liquid to the solid, on the MAC grid before the pressure solve (``adhesion/wetting``).

The water film clings to the branch and its ice because wetting lowers its energy: separating a unit
area of liquid from a solid costs the work of adhesion (Young–Dupré; e.g. de Gennes, Brochard-Wyart &
Quéré, *Capillarity and Wetting Phenomena*, Springer 2004, §1.1–1.2)

    W_a = γ (1 + cos θ_c)   [J/m² = N/m]

with γ the liquid's surface tension (water at 0 °C: 0.0756 N/m) and θ_c its contact angle on the solid
(water wets ice: θ_c ≈ 0). The grid has no surface tension, so the stage spreads this interaction over a
band of thickness δ at the solid's surface, as continuum-surface-force models spread surface tension over
the interface (Brackbill, Kothe & Zemach 1992, J. Comput. Phys. 100:335): liquid at distance φ from the
solid has the potential energy ρ·a·min(φ, δ) per unit volume, so a layer of the band is held to the solid
by the stress

    σ_a = W_a / δ   [Pa]   (the wetting pressure: pulling the layer off by δ costs σ_a·δ = W_a),

i.e. a body force ρ·a = σ_a/δ on it, an acceleration toward the solid

    a = γ (1 + cos θ_c) / (ρ δ²)   [m/s²]   along −∇φ for 0 < φ < δ, 0 beyond.

The band is the capillary length δ = l_c = √(γ/(ρ g₀)) (2.7 mm for water; g₀ = 9.81 m/s²), the scale on
which surface tension holds liquid against gravity and the size of the drops that leave a wetted surface
(Tate 1864, Phil. Mag. 27:176: a drop hanging from a contact of radius r detaches at m·g = 2π r γ). Then
a = (1 + cos θ_c)·g₀: a film on the underside hangs (a > g) exactly when the liquid wets the solid
(θ_c < 90°), and the band holds at most σ_a/(ρ g₀) = (1 + cos θ_c)·l_c of liquid per unit area — for a
circular contact of radius r a holding force W_a·π r²/l_c, Tate's 2π r γ at r = 2 l_c/(1 + cos θ_c).
``band`` sets another δ [m] (a follows as γ(1 + cos θ_c)/(ρ δ²)).

Discretely, u_f ← u_f − a·dt·(φ̃_hi − φ̃_lo)/h on every liquid face (face mark 1), φ̃ = min(max(φ, 0), δ)
at the two cells the face separates: the discrete gradient of the potential a·φ̃, a conservative force like
gravity. The pressure projection that follows does with it what it does with gravity against a floor:
where the film lies on the solid it builds the pressure that cancels the normal pull (no flow into the
solid), leaving the film attached and free to run along the surface; at the film's free surface (p = 0)
the pull is not cancelled, so liquid farther than δ from the solid, where only gravity acts, runs off
and drips. A static film within δ under a ceiling is an equilibrium (its free surface an equipotential of
a·φ̃ + g·y).

φ: P2G's level set ``cell_solid_phi`` (``solid = "levelset"``) is exact only up to its cap h − r_d, short
of the band, so the stage computes its own distance over the band: φ(c) = min_j |x_c − x_j| − r_d over the
fixed particles j at the cell centres within ⌈(δ + r_d)/h + ½⌉ cells of each (one scatter pass with
atomic min, as ``solid.py``), only from the particles at the solid's surface (one of the 27 cells around
them outside the solid in P2G's level set): the cost follows the surface, not the branch's volume. An exact
distance matters: an approximate one (e.g. chamfer steps from the cap, off by up to h/3) has wells of a·Δφ
deeper than gravity's drop along a cell of the surface, which trap the film.

Launched over the liquid cells for the faces (each updates its low faces and its high faces that border
air, so every liquid face once). Put it between ``forces`` and ``projection``.
"""

from __future__ import annotations

import math

import warp as wp
from pydantic import Field

from glaze_core import FieldSpec, Stage, StageParams

from . import common
from glaze_core.gridfuncs import cell_of
from glaze_core.model import Length
from glaze_core.physics import G, is_fixed

from .common import axis_step, padded
from .faces import liquid_face_kernel
from .fields import FACE_FIELDS, FACE_MARK_FIELDS, LIST_FIELDS, FaceMarks


OUTSIDE_BAND = wp.constant(1.0e3)
"""``cell_wetting_phi`` of a cell beyond the band [m]."""

WETTING_FIELDS = (
    FieldSpec("cell_wetting_phi", "cell", wp.float32, "m",
              "distance from each cell centre to the surface of the solid (the ICE and SOLID particles' spheres of "
              "radius r_d), exact within the adhesion band δ and 1e3 beyond it (adhesion/wetting); film within the "
              "band is attached to the solid", fill=1.0e3),
)


class WettingParams(StageParams):
    surface_tension: float = Field(0.0756, ge=0.0, le=1.0,
                                   description="surface tension γ of the liquid [N/m] (water at 0 °C: 0.0756)")
    contact_angle: float = Field(0.0, ge=0.0, le=180.0,
                                 description="contact angle θ_c of the liquid on the solid [degree] (water on ice: "
                                             "≈ 0, fully wetting; 180 = no adhesion)")
    band: Length(0.1) | None = Field(None,
                               description="thickness δ of the adhesion band [m]; default the capillary length "
                                           "√(γ/(ρ g₀)), g₀ = 9.81 m/s² (2.7 mm for water)")


@wp.kernel
def scatter_band_distance(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                          solid_phi: wp.array3d(dtype=wp.float32), origin: wp.vec3, inv_h: float, h: float, r: float,
                          reach: int, band: float, phi: wp.array3d(dtype=wp.float32)):
    """φ = min_j |x_c − x_j| − r over the fixed particles j near the surface (one of the 27 cells around j lies
    outside the solid in P2G's level set; deeper ones are never the nearest to a cell outside), at the cell
    centres within ``reach`` cells of each, where it is below δ (atomic min into ``phi``, which starts at
    OUTSIDE_BAND)."""
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_fixed(phase[i]):
        return
    p = x[i]
    c = cell_of(p, origin, inv_h, phi.shape[0], phi.shape[1], phi.shape[2])
    surface = int(0)
    for o in range(27):
        n = wp.vec3i(c[0] + o % 3 - 1, c[1] + (o / 3) % 3 - 1, c[2] + o / 9 - 1)
        if n[0] >= 0 and n[0] < phi.shape[0] and n[1] >= 0 and n[1] < phi.shape[1] and n[2] >= 0 and \
                n[2] < phi.shape[2]:
            if solid_phi[n[0], n[1], n[2]] > 0.0:
                surface = 1
    if surface == 0:
        return
    for a in range(c[0] - reach, c[0] + reach + 1):
        if a >= 0 and a < phi.shape[0]:
            for b in range(c[1] - reach, c[1] + reach + 1):
                if b >= 0 and b < phi.shape[1]:
                    for k in range(c[2] - reach, c[2] + reach + 1):
                        if k >= 0 and k < phi.shape[2]:
                            centre = origin + (wp.vec3(float(a), float(b), float(k)) + wp.vec3(0.5, 0.5, 0.5)) * h
                            d = wp.length(centre - p) - r
                            if d < band:
                                wp.atomic_min(phi, a, b, k, d)


@wp.func
def band_phi(phi: wp.array3d(dtype=wp.float32), c: wp.vec3i, band: float) -> float:
    """The adhesion potential's distance min(max(φ, 0), δ) at cell c [m]."""
    return wp.clamp(phi[c[0], c[1], c[2]], 0.0, band)


@wp.struct
class Pull:
    """The adhesion's parameters: the band distance φ [m] per cell, the band δ [m], a·dt/h [1/s]."""

    phi: wp.array3d(dtype=wp.float32)
    band: float
    a_dt_over_h: float


@wp.func
def pull_face(face: wp.array3d(dtype=wp.float32), mark: FaceMarks,
              kind: wp.array3d(dtype=wp.int32), ow: int, axis: int, f: wp.vec3i, a: Pull):
    """u_f −= a·dt·(φ̃_hi − φ̃_lo)/h on face f of ``axis`` when it holds liquid and both cells are in the domain."""
    if int(mark[f[0], f[1], f[2]]) <= 0:  # empty (0) or solid (−1)
        return
    lo = f - axis_step(axis, 1)
    if lo[axis] < 0 or f[axis] >= a.phi.shape[axis]:
        return
    d = band_phi(a.phi, f, a.band) - band_phi(a.phi, lo, a.band)
    face[f[0], f[1], f[2]] = face[f[0], f[1], f[2]] - a.a_dt_over_h * d


def adhesion_acceleration(surface_tension: float, contact_angle_deg: float, density: float, band: float) -> float:
    """a = γ(1 + cos θ_c)/(ρ δ²) [m/s²]: the wetting pressure γ(1 + cos θ_c)/δ spread over the band δ."""
    return surface_tension * (1.0 + math.cos(math.radians(contact_angle_deg))) / (density * band * band)


def capillary_length(surface_tension: float, density: float) -> float:
    """l_c = √(γ/(ρ g₀)) [m]."""
    return math.sqrt(surface_tension / (density * G))


class WettingAdhesion(Stage):
    """Adhesion toward the solid within a band δ of its surface, a = γ(1 + cos θ_c)/(ρ δ²), before the projection."""

    slot = "adhesion"
    name = "wetting"
    Params = WettingParams
    reads = ("particle_x", "particle_phase", *FACE_FIELDS, *FACE_MARK_FIELDS, "cell_solid_phi", "cell_kind",
             "grid_open_walls", *LIST_FIELDS)
    writes = (*FACE_FIELDS, "cell_wetting_phi")

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        rho = ctx.materials.liquid.density
        if params.band is not None:
            self.band = params.band
        elif params.surface_tension > 0.0:
            self.band = capillary_length(params.surface_tension, rho)
        else:
            self.band = ctx.grid.cell_size  # no adhesion (γ = 0): any band
        self.acceleration = adhesion_acceleration(params.surface_tension, params.contact_angle, rho, self.band)
        self.reach = math.ceil((self.band + ctx.particle_radius) / ctx.grid.cell_size + 0.5)  # cells

    def setup(self, state) -> None:
        g = self.ctx.grid
        self.a_dt_over_h = self.acceleration * self.ctx.dt / g.cell_size
        self.dim = min(padded(max(1, min(g.cell_count, state.capacity))), common.MAX_LIST_THREADS)
        self.cells = state.cell_liquid_list.flatten()
        self.phi = state.cell_wetting_phi
        self.origin = wp.vec3(*g.origin)
        self.pull = Pull()
        self.pull.phi, self.pull.band, self.pull.a_dt_over_h = self.phi, self.band, self.a_dt_over_h
        self.kernel = liquid_face_kernel(pull_face, Pull)

    def step(self, state) -> None:
        dev, g = self.ctx.device, self.ctx.grid
        self.phi.fill_(OUTSIDE_BAND)
        wp.launch(scatter_band_distance, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_phase, state.particle_count, state.cell_solid_phi,
                          self.origin, 1.0 / g.cell_size, g.cell_size, self.ctx.particle_radius, self.reach, self.band, self.phi],
                  device=dev)
        wp.launch(self.kernel, dim=self.dim,
                  inputs=[self.cells, state.grid_liquid_cells, state.cell_kind, state.grid_open_walls,
                          *(getattr(state, n) for n in FACE_FIELDS), *(getattr(state, n) for n in FACE_MARK_FIELDS),
                          self.pull, self.dim], device=dev)

    def diagnostics(self, state) -> dict[str, float]:
        return {"acceleration_m_s2": self.acceleration, "band_m": self.band, "band_reach_cells": self.reach,
                "wetting_pressure_Pa": self.acceleration * self.ctx.materials.liquid.density * self.band}
