"""Freezing, melting and the liquid phases (paper §3.2.3, eqs. 9–14, Fig. 2).

Every substep, for every live particle that is not SOLID (one kernel, built at assembly
with the stage's *criterion* — a ``@wp.func`` — fused in):

- **contact**: a liquid particle is *attached* when an ICE or SOLID particle lies closer
  than ``contact_distance``·2·r_d (searched in the 3×3×3 cells around the particle's
  cell: the paper's N_i of 7 cells misses contacts across a cell edge or corner).
- **heat balance** (eqs. 9–13) at an attached particle, per unit area:
  Qs = −π·h_a·(T_m − T_air), Qi = −π·L_e·h_v·Δρ_v, Qf = L_f·w,
  w = 1e-3·√((R/3.6)² + (0.067·R^0.846·V)²) with R in mm/h and V in m/s (eq. 13, Jones
  1998); T_air is the temperature of the particle's cell (``cell_T``), T_m = 273.15 K the
  temperature of a freezing water film. The cooling integral (``particle_cooling``)
  grows by max(0, −(Qs+Qi))·dt while attached and restarts at 0 when the particle
  detaches (eq. 14's integral "limited to the attached time"). Only cooling counts: the
  paper writes |Qs + Qi|, which would also freeze drops in air that heats them.
- **surface balance** (``heat_balance`` with ``balance = "surface"``; default ``"particle"``, the
  paper's rule above): in wet growth the ice grows at the rate the wetted surface loses heat,
  −(Qs+Qi)/L_f per unit area, whichever water covers it (Makkonen 2000, Phil. Trans. R. Soc. A
  358:2913). Every fixed particle (ICE, SOLID) owns a patch A_i of the surface the water touches
  (``particle_surface_area`` [m²]: its exposed cap of radius 2r_d projected on the cap's normal, so
  that the patches add up to the true surface; ``freeze_surface``); each substep, while wet, it gives
  q·A_i·dt [J], q = max(0, h_a·(T_m − T_air) + L_e·h_v·Δρ_v)
  [W/m² of surface: eqs. 10–11 over their π], plus its store ``particle_surface_heat`` [J], to
  the nearest liquid particle within the contact distance (``surface_heat_to_liquid``, atomic
  adds). The liquid adds it to ``particle_cooling`` [J/m² of 4πr_d²] while it stays on the
  surface, freezes at H_f·m/m_0 (its own m·L_f with the physical H_f = m_0·L_f/(4πr_d²), m_0 a full
  particle's mass) and gives what exceeds it, or all of it
  when it leaves the contact distance, back to the nearest fixed particle's store: the run-off
  carries no heat off. A dry patch goes on losing q·A_i·dt into its store, the cold its skin keeps
  for the next water (at most k·m·c·(T_m − T_air), k the time-lapse; ``freeze_surface``), so a film
  that comes and goes still freezes the heat the whole surface it visits loses; with ``skin_conduction``
  (default) the stores diffuse between touching skin particles at the time-lapsed k·α, so the cold of a
  patch the film does not visit reaches the water on its neighbours (``freeze_surface.SkinConduction``).
  The integral and the store are counters towards the freeze, not energy stocks, so the energy ledger is unchanged;
  ``diagnostics`` says where the surface's heat went.
- **criterion** (the swappable law): ``heat_balance`` freezes when the integral reaches
  H_f (eq. 14); ``threshold`` freezes an attached liquid particle whose temperature is
  below ``T_freeze`` (with the default T_freeze = T_m every impinging supercooled drop
  freezes at once: the all-freezes limit of Jones 1998; melt water at T_m does not refreeze
  at once, so ice in warm air does not flip between phases every substep).
- a frozen particle becomes ICE with zero velocity: a fixed boundary for the fluid.
- liquid that does not freeze is SUPERCOOLED below T_m and WATER at or above it.
- **melting**: an ICE particle takes up heat from (a) its own temperature above T_m
  (raised by a particle–air exchange stage such as ``exchange/fourier``; the particle
  is then held at T_m) and (b), with ``convective_melting``, the flux h_a·(T_air − T_m)
  through its surface 4π r_d² from a cell warmer than T_m (taken from the cell). The heat
  taken up first warms ice below T_m to T_m, the rest is stored in ``particle_cooling``
  [J/m²]; when it reaches m·L_f the particle
  becomes WATER at T_m. In air below T_m the stored heat flows back to the air at the
  same rate (partly melted ice refreezes).
- **latent heat** (``latent_heat_to``): freezing at temperature T releases
  m·(L_f + (c_liq − c_ice)·(T − T_m)) (Kirchhoff's law: the enthalpy m·(c·(T − T_m) +
  L_f·[liquid]) is conserved exactly; at −5 °C that is 3 % less than m·L_f). With ``"air"`` (default)
  it heats the particle's cell (ΔT = m·L_f / (ρc_air·h³)); held cells (``cell_T_fixed``)
  are a reservoir: the heat is counted, the temperature stays. With ``"surface_flux"``
  it is counted as carried away by Qs + Qi and not put anywhere in the grid.
  Melting draws m·L_f from the particle's sensible heat and the cell.

``diagnostics()`` reports the energy ledger: latent heat released by freezing and taken
up by melting, heat put into free cells and into held cells, the enthalpy of particles
and free cells, and the mean freezing fraction −(Qs+Qi)/Qf (Makkonen) over the run.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field, model_validator

from glaze_core import Stage, StageParams
from glaze_core.errors import SimulationError
from glaze_core.gridfuncs import cell_in
from glaze_core.model import Length
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER, is_liquid

from .common import L_FUSION, T_MELT, from_scene, ice_mass, liquid_mass
from .freeze_layer import LayerGrowth
from .freeze_surface import SkinConduction, SurfacePatches, surface_heat_to_liquid
from glaze_core.neighbours import nearest_fixed, nearest_fixed_index, shared_bins
from .rain import jones_flux
from .timelapse import storm_time_lapse


PRESETS = {
    # the paper's Table 2 as printed (L_e = 2.498 J/kg, h_v = 0.05 m/s, H_f = 333.4 "J/m³" read as J/m²)
    "paper": {"h_a": 5.69, "h_v": 0.05, "L_e": 2.498, "delta_rho_v": 1.61e-3, "L_f": L_FUSION, "H_f": 333.4},
    # corrected units: L_e = 2.498e6 J/kg (latent heat of vaporisation at 0 °C; the table's 2.498 is a typo),
    # h_v = h_a/(ρ_a·c_a·Le^(2/3)) ≈ 4.9e-3 m/s (Chilton & Colburn 1934, Ind. Eng. Chem. 26, 1183, Le ≈ 0.86 for
    # water vapour in air), and H_f the particle's own latent heat over its surface, m·L_f/(4π r_d²) [J/m²]
    "physical": {"h_a": 5.69, "h_v": 4.9e-3, "L_e": 2.498e6, "delta_rho_v": 1.61e-3, "L_f": L_FUSION, "H_f": None},
}


class FreezeParams(StageParams):
    preset: Literal["paper", "physical"] = Field("physical", description="source of every coefficient left "
                                                                         "unset (docs/ice.md, Presets)")
    h_a: float | None = Field(None, ge=0.0, le=1.0e4, description="air heat-exchange coefficient h_a [W/(m²·K)]")
    h_v: float | None = Field(None, ge=0.0, le=10.0, description="vapour exchange coefficient h_v [m/s] "
                                                                "(paper: 0.05; Chilton–Colburn ≈ 4.9e-3)")
    L_e: float | None = Field(None, ge=0.0, le=1.0e7, description="latent heat of evaporation L_e [J/kg] "
                                                                 "(paper prints 2.498; water: 2.498e6)")
    delta_rho_v: float | None = Field(None, ge=-1.0, le=1.0, description="vapour density difference Δρ_v [kg/m³]")
    L_f: float | None = Field(None, gt=0.0, le=1.0e7, description="latent heat of fusion L_f [J/kg]")
    rain_rate: float | None = Field(None, ge=0.0, le=1.0e-4, description="R for eq. 13 [m/s]; default: scene")
    wind_speed: float | None = Field(None, ge=0.0, le=200.0, description="V for eq. 13 [m/s]; default: scene "
                                                                          "wind magnitude")
    contact_distance: float = Field(1.25, gt=0.5, le=4.0,
                                    description="attached when a fixed particle is closer than this × 2·r_d [1]")
    convective_melting: bool = Field(True, description="ice takes up h_a·(T_air − T_m) from a warm cell")
    latent_heat_to: Literal["air", "surface_flux"] = Field("air", description="where freezing's latent heat goes")

    def coefficient(self, name: str):
        """The parameter if given, else the preset's value."""
        v = getattr(self, name)
        return PRESETS[self.preset][name] if v is None else v


class HeatBalanceParams(FreezeParams):
    H_f: float | None = Field(None, gt=0.0, le=1.0e9,
                              description="heat per unit area to freeze, eq. 14 [J/m²] (paper prints 333.4 J/m³); "
                                          "unset: the preset's (physical: m·L_f/(4π r_d²))")
    balance: Literal["particle", "surface"] = Field(
        "particle", description="whose heat loss fills the integral of eq. 14: \"particle\" (the paper: each attached "
                                "liquid particle's own, reset when it detaches) or \"surface\" (the wetted surface's, "
                                "each fixed particle's patch of it, given to the liquid covering it and kept while it is "
                                "liquid; docs/ice.md, Freezing)")
    skin_conduction: bool = Field(
        True, description="balance = \"surface\": the cold a dry patch stores spreads to its neighbours by the "
                          "deposit's and the branch's conduction at the storm's time-lapse (freeze_surface."
                          "SkinConduction); false: each patch keeps its own")
    growth: Literal["whole", "layer"] = Field(
        "whole", description="balance = \"surface\": how the surface's heat loss makes ice: \"whole\" (the covering "
                             "liquid collects it and freezes whole at its own m·L_f) or \"layer\" (each wet patch "
                             "freezes its loss out of the water on it, below a particle's mass, and the deposit becomes "
                             "an ICE particle on the patch at a full particle's mass; freeze_layer, docs/ice.md)")

    tip: Literal["dense", "spongy", "tube"] = Field(
        "dense", description="growth = \"layer\": how an icicle's tip lengthens: \"dense\" (by a full particle of "
                             "ice each m_0 its patch freezes), \"spongy\" (Maeno et al. 1994: dendrites grow into "
                             "the supercooled pendant drop and hold its water: a new tip particle once the patch has "
                             "frozen φ·m_0, φ = c_liq·(T_m − T_w)/L_f, holding m_0 − φ·m_0 of the drop's water, which "
                             "its later losses freeze, 2r_d straight below the tip; a tip gathers the drops lighter "
                             "than a particle that reach it) or \"tube\" (Makkonen 1988: the tip grows as a hollow "
                             "tube of ice, tube_wall thick and tube_width wide, round the pendant drop, out of the "
                             "drop's heat loss: as \"spongy\", but a new tip particle once the patch has frozen "
                             "4·ρ_i·tube_wall·r_d·A/tube_width (A its patch), so the tip lengthens at "
                             "q·tube_width/(2·ρ_i·L_f·tube_wall); freeze_layer, docs/ice.md)")
    tube_wall: Length(1.0e-2) = Field(1.0e-4,
                             description="tip = \"tube\": the wall thickness δ of the ice tube an icicle's tip grows "
                                         "as [m] (Makkonen 1988: about 0.1 mm)")
    tube_width: Length(0.1) = Field(5.0e-3,
                              description="tip = \"tube\": the width W of that tube, the pendant drop's [m] "
                                          "(Makkonen 1988: about 5 mm)")

    @model_validator(mode="after")
    def _layer_needs_surface(self):
        if self.growth == "layer" and self.balance != "surface":
            raise ValueError(f"growth = \"layer\" freezes the wetted surface's heat loss and needs balance = "
                             f"\"surface\" (got balance = {self.balance!r})")
        if self.tip != "dense" and self.growth != "layer":
            raise ValueError(f"tip = {self.tip!r} is how layer growth lengthens an icicle and needs growth = \"layer\" "
                             f"(got growth = {self.growth!r})")
        if self.tip != "dense" and not self.convective_melting:
            raise ValueError(f"tip = {self.tip!r} needs convective_melting = true: the water a tip particle holds "
                             "freezes by that rule, as partly melted ice refreezes, and would stay water without it")
        if 2.0 * self.tube_wall >= self.tube_width:
            raise ValueError(f"tube_wall = {self.tube_wall:g} m is at least half of tube_width = {self.tube_width:g} m: "
                             f"the tip's tube would be solid; give a wall thinner than half the width")
        if self.growth == "layer" and self.H_f is not None:
            raise ValueError(f"H_f = {self.H_f:g} has no effect with growth = \"layer\": each wet patch freezes "
                             f"its loss at L_f + c_liq·(T − T_m) per kilogram, not at H_f; leave H_f unset")
        return self


class ThresholdParams(FreezeParams):
    T_freeze: float = Field(T_MELT, gt=150.0, le=300.0,
                            description="an attached liquid particle below this temperature freezes [K]")


@wp.func
def heat_balance_criterion(cooling: float, T_particle: float, T_air: float, c: wp.vec4) -> int:
    """Eq. 14: freeze when the attached cooling ∫|Qs+Qi|dt [J/m²] reaches H_f = c[0]."""
    if cooling >= c[0]:
        return 1
    return 0


@wp.func
def threshold_criterion(cooling: float, T_particle: float, T_air: float, c: wp.vec4) -> int:
    """Freeze an attached particle whose temperature is below T_freeze = c[0]."""
    if T_particle < c[0]:
        return 1
    return 0


_FREEZE_KERNELS: dict = {}


def make_freeze_kernel(criterion):
    """The freeze kernel with ``criterion(cooling, T_particle, T_air, c: vec4) -> int`` fused in.

    Built once per criterion (cached), at pipeline assembly; a third-party criterion is any
    ``@wp.func`` with that signature."""
    key = criterion  # the function object itself: two plugins' laws of the same name stay apart
    if key in _FREEZE_KERNELS:
        return _FREEZE_KERNELS[key]

    @wp.kernel(module="unique")
    def freeze_particles(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
                         phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32),
                         cooling: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
                         head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                         cell_T: wp.array3d(dtype=wp.float32), fixed_cell: wp.array3d(dtype=wp.uint8),
                         origin: wp.vec3, inv_h: float, contact2: float, dt: float,
                         q_surface: float, area: float, h_a: float, L_f: float, c_ice: float, C_cell: float,
                         c_liq: float, convective: int, latent_to_air: int, crit: wp.vec4, surface: int,
                         gain: wp.array(dtype=wp.float32), surface_store: wp.array(dtype=wp.float32),
                         deposit: wp.array(dtype=wp.float32), new_phase: wp.array(dtype=wp.int32),
                         ledger: wp.array(dtype=wp.float64)):
        i = wp.tid()
        if i >= count[0]:
            return
        ph = phase[i]
        g = float(0.0)
        if surface != 0:
            g = gain[i]  # this substep's share of the wetted surface's heat loss [J/m²] (surface_heat_to_liquid)
            gain[i] = 0.0
            if is_liquid(ph):
                surface_store[i] = 0.0  # only fixed particles hold a store (a melted one's is dropped)
        new_phase[i] = ph
        if ph == SOLID:
            return
        xi = x[i]
        c = cell_in(head, xi, origin, inv_h)
        T_air = cell_T[c[0], c[1], c[2]]
        held = fixed_cell[c[0], c[1], c[2]] != wp.uint8(0)
        m = mass[i]
        if is_liquid(ph):
            attached = int(0)
            if nearest_fixed(xi, x, phase, head, nxt, origin, inv_h)[3] < contact2:
                attached = 1
            if attached != 0:
                # eq. 9-11 with the surface at T_m: Qs + Qi [W/m^2], q_surface = Qi precomputed
                q = -3.14159265358979 * h_a * (273.15 - T_air) + q_surface
                cool = cooling[i] + wp.max(0.0, -q) * dt
                if surface != 0:
                    cool = cooling[i] + g
                cooling[i] = cool
                wp.atomic_add(ledger, 6, wp.float64(m) * wp.float64(dt))  # attached mass-time [kg s]
                wp.atomic_add(ledger, 7, wp.float64(m) * wp.float64(-q) * wp.float64(dt))
                seen = cool
                if surface != 0:
                    seen = cool * crit[1] / m  # the surface balance freezes m·L_f: H_f scaled to this particle's mass
                if criterion(seen, T[i], T_air, crit) != 0:
                    new_phase[i] = ICE
                    v[i] = wp.vec3(0.0)
                    cooling[i] = 0.0
                    if surface != 0:
                        spent = crit[0] * m / crit[1]  # H_f·m/m_0 [J/m²]: m·L_f with the physical H_f
                        wp.atomic_add(ledger, 10, wp.float64(spent) * wp.float64(area))  # surface heat spent [J]
                        k = nearest_fixed_index(xi, x, phase, head, nxt, origin, inv_h)
                        if k >= 0:  # what exceeds it goes back to the surface
                            wp.atomic_add(surface_store, k, (cool - spent) * area)
                    # latent heat at the particle's temperature (Kirchhoff): L_f + (c_liq - c_ice)(T - T_m),
                    # so that the enthalpy m(c (T - T_m) + L_f [liquid]) is conserved exactly
                    e = wp.float64(m) * wp.float64(L_f + (c_liq - c_ice) * (T[i] - 273.15))
                    wp.atomic_add(ledger, 0, e)  # latent heat released by freezing [J]
                    wp.atomic_add(ledger, 4, wp.float64(1.0))
                    if latent_to_air != 0:
                        if held:
                            wp.atomic_add(ledger, 3, e)  # into the held (reservoir) cells
                        else:
                            wp.atomic_add(ledger, 2, e)  # into free cells
                            wp.atomic_add(cell_T, c[0], c[1], c[2], float(e) / C_cell)
                    else:
                        wp.atomic_add(ledger, 8, e)  # carried away by the surface flux Qs + Qi
                    return
            elif surface != 0:
                # left the surface: the heat goes back to the nearest fixed particle, which gives it to the next
                # liquid covering it (none within the 3x3x3 cells: the particle keeps it)
                cool = cooling[i] + g
                k = nearest_fixed_index(xi, x, phase, head, nxt, origin, inv_h)
                if k >= 0 and cool > 0.0:
                    wp.atomic_add(surface_store, k, cool * area)
                    cool = 0.0
                cooling[i] = cool
            else:
                cooling[i] = 0.0
            if T[i] < 273.15:
                new_phase[i] = SUPERCOOLED
            else:
                new_phase[i] = WATER
            return
        # ICE: melting / refreezing of the partly melted ice
        store = cooling[i] * area  # heat taken up towards melting [J]
        if T[i] > 273.15:
            store += m * c_ice * (T[i] - 273.15)
            T[i] = 273.15
        flux = float(0.0)
        if convective != 0:
            flux = h_a * (T_air - 273.15) * area * dt  # > 0: from the cell into the ice
            if flux < 0.0:
                flux = -wp.min(-flux, store)  # refreezing gives back at most what was stored
            store += flux
            if flux != 0.0:
                if held:
                    wp.atomic_add(ledger, 3, wp.float64(-flux))
                else:
                    wp.atomic_add(ledger, 2, wp.float64(-flux))
                    wp.atomic_sub(cell_T, c[0], c[1], c[2], flux / C_cell)
        if T[i] < 273.15 and store > 0.0:
            # ice below T_m first warms to T_m with the heat it takes up, then melts
            warm = wp.min(store, m * c_ice * (273.15 - T[i]))
            T[i] = T[i] + warm / (m * c_ice)
            store -= warm
        dep = deposit[i]  # layer growth: the ice the particle holds below a particle's mass, at T_m, melts with it
        if store >= (m + dep) * L_f:
            new_phase[i] = WATER
            store = store - (m + dep) * L_f
            if dep > 0.0:
                mass[i] = m + dep
                deposit[i] = 0.0
            T[i] = 273.15 + store / ((m + dep) * c_liq)
            store = 0.0
            wp.atomic_add(ledger, 1, wp.float64(m + dep) * wp.float64(L_f))  # latent heat taken up by melting
            wp.atomic_add(ledger, 5, wp.float64(1.0))
        cooling[i] = store / area

    @wp.kernel(module="unique")
    def commit_phase(new_phase: wp.array(dtype=wp.int32), phase: wp.array(dtype=wp.int32),
                     count: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if i < count[0]:
            phase[i] = new_phase[i]

    _FREEZE_KERNELS[key] = (freeze_particles, commit_phase)
    return _FREEZE_KERNELS[key]


class FreezeStage(Stage):
    """Base of the freezing stages: contact, heat balance, melting, latent heat (module docs).

    Subclasses set ``criterion`` (a ``@wp.func``: ``(cooling, T_particle, T_air, c: vec4) -> int``)
    and ``criterion_constants()``; a third-party criterion subclasses this the same way."""

    slot = "freeze"
    criterion = None
    reads = ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass", "cell_T", "cell_T_fixed")
    writes = ("particle_v", "particle_T", "particle_phase", "particle_cooling", "cell_T")

    def criterion_constants(self) -> tuple[float, float, float, float]:
        return (0.0, 0.0, 0.0, 0.0)

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        p = params
        self.rain_rate = float(from_scene(p.rain_rate, ctx, "rain_rate", "rain_rate", 0.0))
        wind = from_scene(None, ctx, "wind", "wind_speed", (0.0, 0.0, 0.0))
        self.wind_speed = float(p.wind_speed if p.wind_speed is not None else math.hypot(wind[0], wind[2]))
        # the storm's time-lapse k: every surface heat flux and the impinging water flux run k times
        # faster (docs/ice.md, Time-lapse), so the freezing fraction n = -(Qs+Qi)/Qf is the storm's
        self.time_lapse = k = storm_time_lapse(ctx)
        self.h_a = k * p.coefficient("h_a")
        self.L_f = p.coefficient("L_f")
        self.Qi = -k * math.pi * p.coefficient("L_e") * p.coefficient("h_v") * p.coefficient("delta_rho_v")  # W/m^2
        self.Qf = k * self.L_f * jones_flux(self.rain_rate, self.wind_speed)  # W/m^2
        self.r = ctx.particle_radius
        self.area = 4.0 * math.pi * self.r**2
        self.surface = int(getattr(p, "balance", "particle") == "surface")
        self.layer = self.surface and getattr(p, "growth", "whole") == "layer"
        if self.surface:
            self.writes = (*self.writes, "particle_surface_heat", "particle_surface_area")
        if self.layer:  # layer growth moves mass, appends ICE particles and removes spent liquid (freeze_layer)
            self.writes = (*self.writes, "particle_mass", "particle_deposit", "particles_removed")
            if getattr(p, "tip", "dense") != "dense":  # a tip's pendant drop below a particle's mass
                self.writes = (*self.writes, "particle_pendant_mass", "particle_pendant_heat")

    def setup(self, state) -> None:
        ctx, dev = self.ctx, self.ctx.device
        self.bins = shared_bins(state)
        self.new_phase = wp.zeros(max(1, state.capacity), dtype=wp.int32, device=dev)
        # ledger: 0 latent released [J], 1 latent taken up by melting [J], 2 heat into free cells [J],
        # 3 heat into held cells [J], 4 freeze events, 5 melt events, 6 attached kg*s, 7 attached cooling kg*J/m^2,
        # 8 latent heat carried away by the surface flux (latent_heat_to = "surface_flux") [J],
        # 9 surface heat loss given to liquid, 10 surface heat spent by freezing, 11 surface heat loss dry patches
        # stored (balance = "surface") [J]
        self.ledger = wp.zeros(12, dtype=wp.float64, device=dev)
        # the liquid's share of the wetted surface's heat loss in the current substep [J/m² of 4πr_d²],
        # float32 (capacity,); filled by surface_heat_to_liquid, emptied by the freeze kernel
        self.gain = wp.zeros(max(1, state.capacity), dtype=wp.float32, device=dev)
        self.patches = SurfacePatches(state, ctx) if self.surface else None
        mats = ctx.materials  # the cold a dry patch's skin holds, k times (freeze_surface) [J/(kg K)]
        self.skin = wp.vec2(self.time_lapse * mats.ice.specific_heat, self.time_lapse * mats.solid.specific_heat)
        self.conduct = None
        if self.surface and getattr(self.params, "skin_conduction", False):
            self.conduct = SkinConduction(ctx, self.time_lapse, self.skin, ctx.dt)
            self.conduct.borrow(state, self)
        # layer growth's deposits [kg] (float32 (capacity,)); without it a zero array stands in the freeze kernel
        self.deposit = state.particle_deposit if self.layer else wp.zeros(max(1, state.capacity), dtype=wp.float32,
                                                                          device=dev)
        self.kernels = make_freeze_kernel(type(self).criterion)
        self.C_cell = ctx.materials.medium.volumetric_heat_capacity * ctx.grid.cell_volume
        self.origin = wp.vec3(*ctx.grid.origin)
        self.inv_h = 1.0 / ctx.grid.cell_size
        self.contact2 = (self.params.contact_distance * 2.0 * self.r) ** 2
        self.crit = wp.vec4(*self.criterion_constants())
        self.grower = LayerGrowth(self, state) if self.layer else None

    def step(self, state) -> None:
        dev, p = self.ctx.device, self.params
        self.bins.refresh(self.key, state)
        k_freeze, k_commit = self.kernels
        if self.surface:
            self.patches.update(state, self.bins)  # the first substep: every patch; later: none (done below)
            if self.conduct is not None:
                self.conduct.step(state, self.bins)
        if self.layer:
            self.grower.grow(state, self.bins)
        elif self.surface:
            wp.launch(surface_heat_to_liquid, dim=state.capacity,
                      inputs=[state.particle_x, state.particle_phase, state.particle_count, self.bins.head,
                              self.bins.next, state.cell_T, self.origin, self.inv_h, self.contact2, self.ctx.dt,
                              self.h_a, -self.Qi / math.pi, state.particle_surface_area, self.area, state.particle_cooling,
                              state.particle_surface_heat, self.gain, state.particle_mass, self.skin,
                              self.ledger], device=dev)
        wp.launch(k_freeze, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_T, state.particle_phase,
                          state.particle_mass, state.particle_cooling, state.particle_count, self.bins.head,
                          self.bins.next, state.cell_T, state.cell_T_fixed, self.origin, self.inv_h, self.contact2,
                          self.ctx.dt, self.Qi, self.area, self.h_a, self.L_f, self.ctx.materials.ice.specific_heat,
                          self.C_cell, self.ctx.materials.liquid.specific_heat, int(p.convective_melting),
                          int(p.latent_heat_to == "air"), self.crit, self.surface, self.gain,
                          state.particle_surface_heat if self.surface else self.gain, self.deposit, self.new_phase,
                          self.ledger], device=dev)
        if self.surface:
            self.patches.mark(state, self.bins, self.new_phase)
        wp.launch(k_commit, dim=state.capacity, inputs=[self.new_phase, state.particle_phase, state.particle_count],
                  device=dev)
        if self.surface:
            self.patches.update(state, self.bins)
        if self.layer:
            self.grower.settle(state, self.bins, self.patches)

    def check(self, state) -> None:
        """Layer growth: raise if a full deposit found the particle store full (host; between steps). Its ice stays
        counted as the deposit, but the run would go on growing ice that cannot take its place."""
        if self.layer and self.grower.tallies.numpy()[3] > 0:
            raise SimulationError(f"freeze/{self.name}: layer growth found the particle store full "
                                  f"(particles.capacity = {self.ctx.capacity}) when a deposit became a "
                                  f"particle (ICE when full, WATER when melted); raise the capacity")

    def particle_enthalpy(self, state) -> tuple[float, float]:
        """(sensible, latent) heat of the particles [J], relative to ice at T_m: Σ m·c·(T − T_m) and
        Σ L_f·m over liquid particles + the heat partly melted ice, or a SOLID particle's melting deposit
        (layer growth), has stored + the heat of a spongy or tube tip's pendant drops, ``particle_pendant_heat`` (the water's
        sensible heat is in it too) (host, between steps)."""
        mats = self.ctx.materials.by_phase()
        ph = state.live_particles("particle_phase")
        T = state.live_particles("particle_T").astype(np.float64)
        m = state.live_particles("particle_mass").astype(np.float64)
        c = np.array([mt.specific_heat for mt in mats])[ph]
        stored = state.live_particles("particle_cooling").astype(np.float64)[ph >= int(ICE)] * self.area
        pendant = (float(state.live_particles("particle_pendant_heat").astype(np.float64).sum())
                   if state.has("particle_pendant_heat") else 0.0)  # a spongy or tube tip's pendant drops (freeze_layer)
        return float(np.sum(m * c * (T - T_MELT))), float(self.L_f * m[ph <= 1].sum() + stored.sum() + pendant)

    def cell_enthalpy(self, state) -> float:
        """Σ free cells ρc·h³·(T − T_m) [J] (held cells are a reservoir, outside the ledger)."""
        cells = state.cell_T.numpy().astype(np.float64)
        free = state.cell_T_fixed.numpy() == 0
        return float(np.sum(cells[free] - T_MELT) * self.C_cell)

    def enthalpy(self, state) -> float:
        """Particles + free cells [J], relative to ice and air at T_m (host, between steps)."""
        return sum(self.particle_enthalpy(state)) + self.cell_enthalpy(state)

    def diagnostics(self, state) -> dict[str, float]:
        L = self.ledger.numpy()
        cool = L[7] / L[6] if L[6] > 0 else 0.0  # mass-weighted mean -(Qs+Qi) [W/m^2]
        sensible, latent = self.particle_enthalpy(state)
        cells = self.cell_enthalpy(state)
        return {
            "latent_released_J": float(L[0]),
            "latent_absorbed_J": float(L[1]),
            "heat_to_free_cells_J": float(L[2]),
            "heat_to_held_cells_J": float(L[3]),
            "surface_out_J": float(L[8]),
            "freeze_events": float(L[4]),
            "melt_events": float(L[5]),
            "ice_mass_kg": ice_mass(state),
            "liquid_mass_kg": liquid_mass(state),
            "Qi_W_m2": self.Qi,
            "Qs_W_m2_at_T_air": -math.pi * self.h_a * (273.15 - (self.ctx.scene.T_air or 273.15)),
            "Qf_W_m2": self.Qf,
            "time_lapse": self.time_lapse,
            "mean_attached_cooling_W_m2": float(cool),
            "freezing_fraction": float(cool / self.Qf) if self.Qf > 0 else 0.0,
            "sensible_particles_J": sensible,
            "latent_J": latent,
            "sensible_cells_J": cells,
            "enthalpy_J": sensible + latent + cells,
            "L_f_J_per_kg": self.L_f,
            **self.surface_diagnostics(state, L),
            **(self.grower.diagnostics(state) if self.layer else {}),
        }

    def surface_diagnostics(self, state, L) -> dict[str, float]:
        """balance = "surface": where the surface's heat loss went [J]: lost (given to the covering liquid + stored
        by dry patches) = spent by freezing (m·L_f a freeze) + held by the liquid + held by the surface (given back
        by liquid that left it, or stored while dry) + carried off (by liquid that left the domain, or dropped when
        ice holding a store melted)."""
        if not self.surface:
            return {}
        ph = state.live_particles("particle_phase")
        liquid = float(state.live_particles("particle_cooling").astype(np.float64)[ph <= 1].sum() * self.area)
        surface = float(state.live_particles("particle_surface_heat").astype(np.float64)[ph >= int(ICE)].sum())
        lost = float(L[9] + L[11])
        return {"surface_heat_lost_J": lost, "surface_heat_given_J": float(L[9]),
                "surface_heat_stored_dry_J": float(L[11]), "surface_heat_frozen_J": float(L[10]),
                "surface_heat_held_by_liquid_J": liquid, "surface_heat_held_by_surface_J": surface,
                "surface_heat_carried_off_J": lost - float(L[10]) - liquid - surface,
                **({"skin_conduction_substeps": self.conduct.steps, "skin_diffusivity_m2_s": self.conduct.diffusivity,
                    "skin_link_overflows": int(self.conduct.overflows.numpy()[0])} if self.conduct is not None else {})}


class HeatBalanceFreeze(FreezeStage):
    """Heat-balance freezing (eqs. 9–14): attached liquid freezes when ∫|Qs+Qi|dt reaches H_f."""

    name = "heat_balance"
    Params = HeatBalanceParams
    criterion = heat_balance_criterion

    def criterion_constants(self):
        p = self.params
        H_f = p.H_f if p.H_f is not None else PRESETS[p.preset]["H_f"]
        m = self.ctx.materials.liquid.density * 4.0 / 3.0 * math.pi * self.r**3  # a full liquid particle [kg]
        if H_f is None:
            H_f = m * self.L_f / self.area
        self.H_f = H_f
        return (H_f, m, 0.0, 0.0)  # m: the surface balance scales H_f to a lighter particle's mass


class ThresholdFreeze(FreezeStage):
    """Temperature threshold: an attached liquid particle below T_freeze freezes at once."""

    name = "threshold"
    Params = ThresholdParams
    criterion = threshold_criterion

    def criterion_constants(self):
        return (self.params.T_freeze, 0.0, 0.0, 0.0)
