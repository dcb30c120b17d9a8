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
  that the patches add up to the true surface; ``freeze.surface``); each substep, while wet, it gives
  q·A_i·dt [J], q = max(0, h_a·(T_m − T_air) + L_e·h_v·Δρ_v)
  [W/m² of surface: eqs. 10–11 over their π], plus its store ``particle_surface_heat`` [J], to
  the nearest liquid particle within the contact distance (``surface_heat_to_liquid``, atomic
  adds). The liquid adds it to ``particle_cooling`` [J/m² of 4πr_d²] while it stays on the
  surface, freezes at H_f·m/m_0 (its own m·L_f with the physical H_f = m_0·L_f/(4πr_d²), m_0 a full
  particle's mass) and gives what exceeds it, or all of it
  when it leaves the contact distance, back to the nearest fixed particle's store: the run-off
  carries no heat off. A dry patch goes on losing q·A_i·dt into its store, the cold its skin keeps
  for the next water (at most k·m·c·(T_m − T_air), k the time-lapse; ``freeze.surface``), so a film
  that comes and goes still freezes the heat the whole surface it visits loses; with ``skin_conduction``
  (default) the stores diffuse between touching skin particles at the time-lapsed k·α, so the cold of a
  patch the film does not visit reaches the water on its neighbours (``freeze.surface.SkinConduction``).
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

import numpy as np
import warp as wp

from glaze_core import Stage
from glaze_core.errors import SimulationError
from glaze_core.neighbours import shared_bins
from glaze_core.phases import ICE, WATER

from ..common import ice_mass, liquid_mass
from ..rain import jones_flux
from . import laws
from .kernels import FreezeConstants, commit_phase, make_freeze_kernel
from .laws import heat_balance_criterion, threshold_criterion
from .layer import LayerGrowth
from .params import PRESETS, FreezeParams, HeatBalanceParams, ThresholdParams
from .physics import T_MELT, particle_area, particle_mass
from .surface import SkinConduction, SurfacePatches, surface_heat_to_liquid


class FreezeStage(Stage):
    """Base of the freezing stages: contact, heat balance, melting, latent heat (module docs).

    Subclasses set ``criterion`` (a ``@wp.func``: ``(cooling, T_particle, T_air, c: vec4) -> int``)
    and ``criterion_constants()``; a third-party criterion subclasses this the same way. ``Params`` is the
    parameters every freezing law reads (:class:`FreezeParams`), so a subclass that only sets a criterion takes a
    shipped scene's freeze parameters as they are."""

    slot = "freeze"
    Params = FreezeParams
    criterion = None
    reads = ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass", "cell_T", "cell_T_fixed")
    writes = ("particle_v", "particle_T", "particle_phase", "particle_cooling", "cell_T")

    def criterion_constants(self) -> tuple[float, float, float, float]:
        return (0.0, 0.0, 0.0, 0.0)

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        p = params
        self.rain_rate = float(ctx.scene.resolve("rain_rate", p.rain_rate, param="rain_rate", default=0.0))
        wind = ctx.scene.resolve("wind", param="wind_speed", default=(0.0, 0.0, 0.0))
        self.wind_speed = float(p.wind_speed if p.wind_speed is not None else math.hypot(wind[0], wind[2]))
        # the storm's time-lapse k: every surface heat flux and the impinging water flux run k times
        # faster (docs/ice.md, Time-lapse), so the freezing fraction n = -(Qs+Qi)/Qf is the storm's
        self.time_lapse = k = ctx.scene.lapse
        self.h_a = k * p.coefficient("h_a")
        self.L_f = p.coefficient("L_f")
        self.Qi = -k * math.pi * p.coefficient("L_e") * p.coefficient("h_v") * p.coefficient("delta_rho_v")  # W/m^2
        self.Qf = k * self.L_f * jones_flux(self.rain_rate, self.wind_speed)  # W/m^2
        self.r = ctx.particle_radius
        self.area = particle_area(self.r)
        # the laws (glaze_ice.freeze.laws); a stage without these parameters (threshold) has the paper's balance
        self.balance = laws.lookup("balance", getattr(p, "balance", "particle"))
        self.growth = laws.lookup("growth", getattr(p, "growth", "whole"))
        self.tip = laws.lookup("tip", getattr(p, "tip", "dense"))
        self.surface = self.balance.surface
        self.layer = self.surface and self.growth.layer
        if self.surface:
            self.writes = (*self.writes, "particle_surface_heat", "particle_surface_area")
        if self.layer:  # layer growth moves mass, appends ICE particles and removes spent liquid (freeze.layer)
            self.writes = (*self.writes, "particle_mass", "particle_deposit", "particles_removed")
            if self.tip.pendant:  # a tip's pendant drop below a particle's mass
                self.writes = (*self.writes, "particle_pendant_mass", "particle_pendant_heat")

    def constants(self) -> FreezeConstants:
        """The kernels' constants of this run (:class:`~glaze_ice.freeze.kernels.FreezeConstants`)."""
        ctx, p, mats = self.ctx, self.params, self.ctx.materials
        c = FreezeConstants()
        c.origin = wp.vec3(*ctx.grid.origin)
        c.inv_h = 1.0 / ctx.grid.cell_size
        c.contact2 = (p.contact_distance * 2.0 * self.r) ** 2
        c.dt = ctx.dt
        c.Qi = self.Qi
        c.q_vapour = -self.Qi / math.pi
        c.h_a = self.h_a
        c.area = self.area
        c.L_f = self.L_f
        c.c_ice = mats.ice.specific_heat
        c.c_liq = mats.liquid.specific_heat
        c.C_cell = self.C_cell
        c.convective = int(p.convective_melting)
        c.latent_to_air = int(p.latent_heat_to == "air")
        c.crit = wp.vec4(*self.criterion_constants())
        c.skin = self.skin
        c.lapse = self.time_lapse
        return c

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
        mats = ctx.materials  # the cold a dry patch's skin holds, k times (freeze.surface) [J/(kg K)]
        self.skin = wp.vec2(self.time_lapse * mats.ice.specific_heat, self.time_lapse * mats.solid.specific_heat)
        self.conduct = None
        if self.surface and getattr(self.params, "skin_conduction", False):
            self.conduct = SkinConduction(ctx, self.time_lapse, self.skin, ctx.dt)
            self.conduct.borrow(state, self)
        # layer growth's deposits [kg] (float32 (capacity,)); without it a zero array stands in the freeze kernel
        self.deposit = state.particle_deposit if self.layer else wp.zeros(max(1, state.capacity), dtype=wp.float32,
                                                                          device=dev)
        self.kernel = make_freeze_kernel(type(self).criterion, self.balance)
        self.C_cell = ctx.materials.medium.volumetric_heat_capacity * ctx.grid.cell_volume
        self.k = self.constants()
        self.grower = (LayerGrowth(ctx, state, self.k, self.growth, self.tip, self.tip.constants(self.params, ctx),
                                   self.ledger, holder=self) if self.layer else None)

    def step(self, state) -> None:
        dev = self.ctx.device
        self.bins.refresh(self.key, state)
        if self.surface:
            self.patches.update(state, self.bins)  # the first substep: every patch; later: none (done below)
            if self.conduct is not None:
                self.conduct.step(state, self.bins)
        if self.layer:
            self.grower.grow(state, self.bins)
        elif self.surface:
            wp.launch(surface_heat_to_liquid, dim=state.capacity,
                      inputs=[state.particle_x, state.particle_phase, state.particle_count, self.bins.head,
                              self.bins.next, state.cell_T, self.k, state.particle_surface_area,
                              state.particle_cooling, state.particle_surface_heat, self.gain, state.particle_mass,
                              self.ledger], device=dev)
        wp.launch(self.kernel, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_v, state.particle_T, state.particle_phase,
                          state.particle_mass, state.particle_cooling, state.particle_count, self.bins.head,
                          self.bins.next, state.cell_T, state.cell_T_fixed, self.k, self.gain,
                          state.particle_surface_heat if self.surface else self.gain, self.deposit, self.new_phase,
                          self.ledger], device=dev)
        if self.surface:
            self.patches.mark(state, self.bins, self.new_phase)
        wp.launch(commit_phase, dim=state.capacity, inputs=[self.new_phase, state.particle_phase,
                                                            state.particle_count], device=dev)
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
                   if state.has("particle_pendant_heat") else 0.0)  # a spongy or tube tip's pendant drops (freeze.layer)
        return float(np.sum(m * c * (T - T_MELT))), float(self.L_f * m[ph <= int(WATER)].sum() + stored.sum() + pendant)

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
            "Qs_W_m2_at_T_air": -math.pi * self.h_a * (T_MELT - (self.ctx.scene.T_air or T_MELT)),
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
        liquid = float(state.live_particles("particle_cooling").astype(np.float64)[ph <= int(WATER)].sum() * self.area)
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
        m = particle_mass(self.ctx.materials.liquid.density, self.r)  # a full liquid particle [kg]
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
