"""Sticking (adhesion) force and contact with fixed particles (paper §3.2.2, eq. 8).

For every liquid particle i, over the particles j of its neighbour set N_i (its own
cell and the 6 face neighbours on the FLIP grid):

    F_i = Σ_j law(p_j − p_i, κ_j, ℓ),   κ_j = κ_liquid (0.5) or κ_solid (2.0, ICE or SOLID)

κ·d/|d|² is a force only if κ is in N·m (the paper prints "N"). Preset ``paper`` takes
the printed numbers as N·m; preset ``physical`` sets κ_liquid = γ·(2r_d)² (γ = 0.0756 N/m,
so F = γ·2r_d at contact, the surface-tension force along a particle's width) and
κ_solid = 4·κ_liquid (the paper's ratio).

The paper's law is law = κ·d/|d|² (``sticking/paper``). It is singular at d → 0 and,
at the paper's step (dt = 1 s, m ≈ 4 mg, κ = 0.5 N), stiff beyond any explicit
integration (κ/(m·|d|²)·dt² ≈ 10⁸). Two regularisations make it usable:

1. softening: law = κ·d/(|d|² + ε²), ε = ``softening``·r_d (bounded at d → 0);
2. a linearly implicit update: with the secant stiffness k_i = Σ_j |f_j|/|d_j|,
   Δv_i = (F_i/m_i)·dt / (1 + k_i·dt²/m_i). For k·dt² ≫ m this moves the particle at most
   to the force-weighted mean of its neighbours' offsets in one step (no overshoot, no
   blow-up at any dt or κ); for k·dt² ≪ m it is the explicit update.

Other laws (same kernel, a different ``@wp.func`` fused in at assembly):

- ``sticking/smooth``: κ·√e·d/ℓ²·exp(−|d|²/(2ℓ²)): zero at d = 0, peak κ/ℓ at |d| = ℓ
  (the paper's value there), smooth, short-ranged (ℓ = ``length``·r_d).
- ``sticking/none``: no force (contact handling only).

Contact: a liquid particle closer than 2·r_d to an ICE or SOLID particle (searched in the
3×3×3 cells around its cell, wider than the paper's 7 so that no contact across a cell
edge is missed) is pushed out along the joining line and loses its
velocity component into the surface (inelastic), so no liquid particle ends a substep
inside a fixed one. Fixed particles never move. With ``wall_friction`` f > 0 a particle
within ``wet_distance``·2·r_d of a fixed one keeps (1 − f) of its velocity per substep:
the no-slip drag of a water film thinner than a grid cell, which FLIP's free-slip solid
cells do not see. A grid advection (FLIP's ``advect/rk``) moves particles with the cell
velocity, not their own: ``hold`` h > 0 undoes h of the displacement since the last
substep of a particle that was wet then and is wet now (``particle_anchor`` keeps the
position; the compactor carries it along). With ``liquid_push`` > 0 overlapping liquid particles are also pushed
apart (each by half the overlap): without a pressure solve (``advect/ballistic``) water
then spreads as a film instead of collapsing onto one point. Each pass writes to scratch
arrays, so no thread reads a position another thread is writing. A wet particle (within ``wet_distance``·2·r_d of a fixed one) also loses any velocity
toward its nearest fixed particle: the adhesion holds it, it never drives it into the surface
at the next advection.

A law is a ``@wp.func`` ``law(d: wp.vec3, kappa: float, length: float) -> wp.vec3`` [N]; a
plugin provides a new one by subclassing :class:`StickingStage` with ``law = my_func``.
"""

from __future__ import annotations

import math
from typing import Literal

import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.gridfuncs import cell_of
from glaze_core.phases import SUPERCOOLED, WATER
from glaze_core.physics import G, is_fixed, is_liquid

from glaze_core.neighbours import CUBE, FACES, first_neighbour, nearest_fixed, next_neighbour, shared_bins

WATER_NU = 1.79e-6
"""Kinematic viscosity of water at 0 °C [m²/s] (1.79 mPa·s / 1000 kg/m³; CRC Handbook of Chemistry and Physics)."""


def nusselt_wall_friction(dt: float, r_d: float, nu: float = WATER_NU) -> float:
    """``wall_friction`` for a film thinner than a cell (the grid's no-slip does not resolve it): Nusselt's
    parabolic profile across a film of thickness e has the wall stress 3μū/e, so its mean speed decays as
    dū/dt = −3ν·ū/e², and 1 − exp(−3ν·dt/e²) of it goes per substep dt [s]; e = r_d, the particle radius [m];
    nu: kinematic viscosity [m²/s]. Used by the drainage test, the FLIP wet-growth scene and the refined
    icicle runs [1]."""
    return 1.0 - math.exp(-3.0 * nu * dt / r_d**2)


def nusselt_film_thickness(flux: float, nu: float = WATER_NU, g: float = G, rho: float = 1000.0) -> float:
    """Thickness δ [m] of Nusselt's film down a vertical wall that carries ``flux`` Γ [kg/(m·s)] per unit width:
    its mean speed is ū = g·δ²/(3ν) and Γ = ρ·ū·δ, so δ = (3νΓ/(ρg))^⅓ (nu [m²/s], g [m/s²], rho [kg/m³]).
    With ``nusselt_wall_friction(dt, δ)`` a film of particles thicker than δ feels the wall shear of the
    water's own film, and runs at its speed, instead of that of a film one particle radius thick."""
    return (3.0 * nu * flux / (rho * g)) ** (1.0 / 3.0)


SURFACE_TENSION = 0.0756  # N/m, water at 0 °C


class StickingParams(StageParams):
    preset: Literal["paper", "physical"] = Field("paper", description="source of κ when unset: 'paper' 0.5 / "
                                                                      "2.0 (Table 2), 'physical' γ·(2r_d)² and 4× that")
    kappa_liquid: float | None = Field(None, ge=0.0, le=1.0e4,
                                       description="κ of a liquid neighbour [N·m] (paper: 0.5, printed as N)")
    kappa_solid: float | None = Field(None, ge=0.0, le=1.0e4,
                                      description="κ of an ICE or SOLID neighbour [N·m] (paper: 2.0, printed as N)")
    kappa_scale: float = Field(1.0, ge=0.0, le=1.0e6, description="factor on both κ [1]")
    softening: float = Field(1.0, ge=1.0e-3, le=100.0, description="ε = softening·r_d in |d|² + ε² [1] (≥ 0.001)")
    length: float = Field(2.0, ge=1.0e-2, le=100.0, description="range ℓ = length·r_d of the smooth law [1] (≥ 0.01)")
    implicit: bool = Field(True, description="linearly implicit velocity update (stable at any dt)")
    contact_push: float = Field(1.0, ge=0.0, le=1.0,
                                description="fraction of the overlap with fixed particles removed per substep [1]")
    liquid_push: float = Field(0.0, ge=0.0, le=1.0,
                               description="fraction of the overlap of two liquid particles removed per pass: a "
                                           "granular stand-in for incompressibility when no pressure solve runs "
                                           "(particle-only pipelines); 0 = off [1]")
    hold: float = Field(0.0, ge=0.0, le=1.0,
                        description="fraction of a wet particle's displacement since the last substep that is "
                                    "undone (no-slip film on a surface under a grid advection, e.g. FLIP); "
                                    "0 = off [1]")
    contact_iterations: int = Field(2, ge=1, le=16, description="contact passes per substep [1]")
    wall_friction: float = Field(0.0, ge=0.0, le=1.0,
                                 description="fraction of a wet particle's velocity relative to the surface removed "
                                             "per substep (sub-grid no-slip of a film thinner than a cell) [1]")
    wet_distance: float = Field(1.5, ge=1.0, le=4.0,
                                description="a particle is wet on a surface within this × 2·r_d of a fixed one [1]")


@wp.func
def paper_law(d: wp.vec3, kappa: float, length: float) -> wp.vec3:
    """Eq. 8, softened: κ·d/(|d|² + ε²) with ε = length (the stage passes softening·r_d)."""
    return kappa * d / (wp.dot(d, d) + length * length)


@wp.func
def smooth_law(d: wp.vec3, kappa: float, length: float) -> wp.vec3:
    """κ·√e·d/ℓ²·exp(−|d|²/(2ℓ²)): zero at 0, peak κ/ℓ at |d| = ℓ."""
    return kappa * 1.6487212707 * d / (length * length) * wp.exp(-wp.dot(d, d) / (2.0 * length * length))


@wp.func
def no_law(d: wp.vec3, kappa: float, length: float) -> wp.vec3:
    return wp.vec3(0.0)


_KERNELS: dict = {}


def make_sticking_kernel(law):
    """The sticking kernel with ``law`` fused in (built once per law, at assembly)."""
    key = law  # the function object itself: two plugins' laws of the same name stay apart
    if key in _KERNELS:
        return _KERNELS[key]

    @wp.kernel(module="unique")
    def apply_sticking(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                       mass: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
                       head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3,
                       inv_h: float, kappa_liquid: float, kappa_solid: float, length: float, dt: float,
                       implicit: int, planar: int, force_out: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        if i >= count[0]:
            return
        if not is_liquid(phase[i]):
            return
        xi = x[i]
        c = cell_of(xi, origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
        F = wp.vec3(0.0)
        k = float(0.0)
        at = first_neighbour(c, FACES, head, nxt)
        while at[1] >= 0:
            j = at[1]
            if j != i:
                d = x[j] - xi
                kap = kappa_liquid
                if is_fixed(phase[j]):
                    kap = kappa_solid
                f = law(d, kap, length)
                F += f
                k += wp.length(f) / wp.max(wp.length(d), 1.0e-3 * length)
            at = next_neighbour(c, at, FACES, head, nxt)
        m = wp.max(mass[i], 1.0e-12)
        dv = F * (dt / m)
        if implicit != 0:
            dv = dv / (1.0 + k * dt * dt / m)
        if planar != 0:
            dv = wp.vec3(dv[0], dv[1], 0.0)
        v[i] = v[i] + dv
        force_out[i] = F

    _KERNELS[key] = apply_sticking
    return apply_sticking


@wp.kernel
def hold_wet_particles(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                       count: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32),
                       nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float, wet2: float, hold: float,
                       dt: float, anchor: wp.array(dtype=wp.vec4)):
    """Undo ``hold`` of the displacement since the last substep of a particle wet then and now."""
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]):
        return
    a = anchor[i]
    if a[3] < 0.5:
        return
    xi = x[i]
    wet = int(0)
    if nearest_fixed(xi, x, phase, head, nxt, origin, inv_h)[3] < wet2:
        wet = 1
    if wet != 0:
        prev = wp.vec3(a[0], a[1], a[2])
        x[i] = prev + (1.0 - hold) * (xi - prev)
        v[i] = v[i] * (1.0 - hold)


@wp.kernel
def store_anchor(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                 head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                 wet2: float, anchor: wp.array(dtype=wp.vec4)):
    i = wp.tid()
    if i >= count[0]:
        return
    xi = x[i]
    wet = float(0.0)
    if is_liquid(phase[i]):
        if nearest_fixed(xi, x, phase, head, nxt, origin, inv_h)[3] < wet2:
            wet = 1.0
    anchor[i] = wp.vec4(xi[0], xi[1], xi[2], wet)


@wp.kernel
def resolve_contacts(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                     count: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32),
                     nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float, contact: float, push: float,
                     wet2: float, keep: float, planar: int, liquid_push: float, x_out: wp.array(dtype=wp.vec3),
                     v_out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    if i >= count[0]:
        return
    x_out[i] = x[i]
    v_out[i] = v[i]
    if not is_liquid(phase[i]):
        return
    xi = x[i]
    c = cell_of(xi, origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    corr = wp.vec3(0.0)
    corr_liquid = wp.vec3(0.0)
    wet = int(0)
    nearest2 = float(1.0e30)
    nearest_n = wp.vec3(0.0)
    at = first_neighbour(c, CUBE, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if is_fixed(phase[j]):
            d = xi - x[j]
            dd = wp.dot(d, d)
            if dd < wet2:
                wet = 1
                if dd < nearest2 and dd > 0.0:
                    nearest2 = dd
                    nearest_n = d / wp.sqrt(dd)
            dist = wp.length(d)
            if dist < contact:
                nrm = wp.vec3(0.0, 1.0, 0.0)
                if dist > 1.0e-9 * contact:
                    nrm = d / dist
                if planar != 0:
                    nrm = wp.vec3(nrm[0], nrm[1], 0.0)
                corr += (contact - dist) * nrm
        elif j != i and liquid_push > 0.0:
            d = xi - x[j]
            dist = wp.length(d)
            if dist < contact:
                nrm = wp.vec3(0.0, 1.0, 0.0)
                if dist > 1.0e-9 * contact:
                    nrm = d / dist
                elif j < i:
                    nrm = wp.vec3(0.0, -1.0, 0.0)
                if planar != 0:
                    nrm = wp.vec3(nrm[0], nrm[1], 0.0)
                corr_liquid += 0.5 * (contact - dist) * nrm
        at = next_neighbour(c, at, CUBE, head, nxt)
    vi = v[i]
    if wet != 0:
        vi = vi * keep
        # adhesion holds a wet particle, it never drives it into the surface: no velocity toward
        # the nearest fixed particle survives (the next advect would carry it inside)
        if planar != 0:
            nearest_n = wp.vec3(nearest_n[0], nearest_n[1], 0.0)
        vn0 = wp.dot(vi, nearest_n)
        if vn0 < 0.0:
            vi = vi - vn0 * nearest_n
    lc = wp.length(corr)
    xi = xi + liquid_push * corr_liquid
    if lc > 0.0:
        xi = xi + push * corr
        n = corr / lc
        vn = wp.dot(vi, n)
        if vn < 0.0:
            vi = vi - vn * n
    x_out[i] = xi
    v_out[i] = vi


class StickingStage(Stage):
    """Base of the sticking stages: eq. 8 over N_i with a fused law, regularised; contact push-out."""

    slot = "sticking"
    Params = StickingParams
    law = None
    reads = ("particle_x", "particle_v", "particle_phase", "particle_mass")
    writes = ("particle_x", "particle_v")

    @classmethod
    def refined_params(cls, params: dict, k: int) -> dict:
        """κ ∝ r_d² under a refinement by K (``glaze_core.refine``), as the physical preset's γ·(2r_d)² is: the
        adhesion per contact then scales with r_d, the same force per unit wetted length. A κ given as a
        number, or the paper preset's, is scaled by 1/K² through ``kappa_scale``; the physical preset's follows
        r_d by itself."""
        if params.get("preset", "paper") == "physical" and params.get("kappa_liquid") is None \
                and params.get("kappa_solid") is None:
            return params
        return {**params, "kappa_scale": float(params.get("kappa_scale", 1.0)) / k**2}

    def length(self) -> float:
        """The law's length parameter [m] (ε for the paper law, ℓ for the smooth one)."""
        return self.params.length * self.ctx.particle_radius

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        if params.hold > 0.0:
            self.writes = (*self.writes, "particle_anchor")

    def kappas(self) -> tuple[float, float]:
        """(κ_liquid, κ_solid) [N·m] after the preset and the scale."""
        p, r = self.params, self.ctx.particle_radius
        if p.preset == "paper":
            kl, ks = 0.5, 2.0
        else:
            kl = SURFACE_TENSION * (2.0 * r) ** 2  # F = κ/|d| = γ·2r_d at contact
            ks = 4.0 * kl
        kl = p.kappa_liquid if p.kappa_liquid is not None else kl
        ks = p.kappa_solid if p.kappa_solid is not None else ks
        return kl * p.kappa_scale, ks * p.kappa_scale

    def setup(self, state) -> None:
        ctx = self.ctx
        self.kl, self.ks = self.kappas()
        self.bins = shared_bins(state)
        self.kernel = make_sticking_kernel(type(self).law)
        self.force = wp.zeros(max(1, state.capacity), dtype=wp.vec3, device=ctx.device)
        self.x_tmp = wp.zeros(max(1, state.capacity), dtype=wp.vec3, device=ctx.device)
        self.v_tmp = wp.zeros(max(1, state.capacity), dtype=wp.vec3, device=ctx.device)
        self.origin = wp.vec3(*ctx.grid.origin)
        self.inv_h = 1.0 / ctx.grid.cell_size

    def step(self, state) -> None:
        p, dev = self.params, self.ctx.device
        self.bins.refresh(self.key, state)
        wet2 = (p.wet_distance * 2.0 * self.ctx.particle_radius) ** 2
        if p.hold > 0.0:
            wp.launch(hold_wet_particles, dim=state.capacity,
                      inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_count,
                              self.bins.head, self.bins.next, self.origin, self.inv_h, wet2, p.hold, self.ctx.dt,
                              state.particle_anchor], device=dev)
        wp.launch(self.kernel, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_mass,
                          state.particle_count, self.bins.head, self.bins.next, self.origin, self.inv_h,
                          self.kl, self.ks, self.length(), self.ctx.dt, int(p.implicit),
                          int(self.ctx.grid.shape[2] == 1), self.force],
                  device=dev)
        r2 = 2.0 * self.ctx.particle_radius
        for it in range(p.contact_iterations):
            wp.launch(resolve_contacts, dim=state.capacity,
                      inputs=[state.particle_x, state.particle_v, state.particle_phase, state.particle_count,
                              self.bins.head, self.bins.next, self.origin, self.inv_h, r2, p.contact_push,
                              (p.wet_distance * r2) ** 2, 1.0 - p.wall_friction if it == 0 else 1.0,
                              int(self.ctx.grid.shape[2] == 1), p.liquid_push, self.x_tmp, self.v_tmp], device=dev)
            wp.copy(state.particle_x, self.x_tmp, count=state.capacity)
            wp.copy(state.particle_v, self.v_tmp, count=state.capacity)
        if p.hold > 0.0:
            wp.launch(store_anchor, dim=state.capacity,
                      inputs=[state.particle_x, state.particle_phase, state.particle_count, self.bins.head,
                              self.bins.next, self.origin, self.inv_h, wet2, state.particle_anchor], device=dev)

    def diagnostics(self, state) -> dict[str, float]:
        import numpy as np

        n = int(state.particle_count.numpy()[0])
        f = self.force.numpy()[:n]
        ph = state.live_particles("particle_phase")
        liq = np.isin(ph, (SUPERCOOLED, WATER))
        mag = np.linalg.norm(f[liq], axis=1) if liq.any() else np.zeros(1)
        return {"mean_force_N": float(mag.mean()), "max_force_N": float(mag.max()), "kappa_liquid": self.kl,
                "kappa_solid": self.ks}


class PaperSticking(StickingStage):
    """The paper's law κ·d/|d|² (eq. 8), softened by ε and integrated linearly implicitly."""

    name = "paper"
    law = paper_law

    def length(self) -> float:
        return self.params.softening * self.ctx.particle_radius


class SmoothSticking(StickingStage):
    """A smooth short-range law κ·√e·d/ℓ²·exp(−|d|²/2ℓ²) (zero at contact distance 0)."""

    name = "smooth"
    law = smooth_law


class NoSticking(StickingStage):
    """No adhesion: contact push-out from fixed particles only."""

    name = "none"
    law = no_law
