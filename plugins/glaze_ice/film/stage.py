"""``film/lubrication``: the water a particle cannot resolve, carried as a film on the surface elements, its heat
balance per element, and the dense ice it grows (docs/film.md).

Per step (Warp launches only): the elements' geometry (areas, normals) and links; the water that lands (liquid
particles that touch an element, or the scene's rain as Jones' flux); ``substeps`` upwind flow substeps of the
lubrication velocity, after the heat balance of every wet element, which freezes ice into its float64 store and
leaves the rest to run off (Messinger's runback); and a store
that reached a whole particle's mass becomes an ICE particle through layer growth's placement.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.errors import SimulationError
from glaze_core.model import Acceleration, Length
from glaze_core.neighbours import shared_bins
from glaze_core.particles import NewSlots, ParticleCompactor
from glaze_core.physics import ICE, WATER, G, T_MELT

from ..common import L_FUSION
from ..freeze.kernels import FreezeConstants
from ..freeze.layer import LATTICE_REACH, TOUCH, LayerConstants, finish_growth, grow_particles, mark_made
from ..freeze.surface import sample_directions
from ..rain import MM_PER_H
from . import kernels as K
from .physics import MU_WATER, evaporative_loss, film_speed, heat_transfer_coefficient

Stress = Annotated[float, Field(ge=-100.0, le=100.0)]


def drop_offsets(diameter: float, r: float, device) -> wp.array:
    """The positions [m] of the liquid particles a pendant drop of ``diameter`` [m] leaves as, about its centre: the
    sites of a cubic lattice of spacing 2r inside the ball (at least one), vec3 (n,)."""
    n = max(1, int(math.ceil(diameter / (2.0 * r))))
    g = (np.arange(n) - 0.5 * (n - 1)) * 2.0 * r
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = pts[np.linalg.norm(pts, axis=1) <= 0.5 * diameter]
    if not len(inside):
        inside = np.zeros((1, 3))
    return wp.array(inside.astype(np.float32), dtype=wp.vec3, device=device)


class FilmParams(StageParams):
    impingement: Literal["particles", "flux"] = Field(
        "particles", description="how rain reaches the film: \"particles\" (liquid particles that touch an element "
                                 "join its film) or \"flux\" (the scene's rain lands on every element facing it at "
                                 "Jones' 1998 flux, collection efficiency 1, LEWICE's source term; no particles)")
    diameter: float | None = Field(None, gt=1.0e-4, le=10.0,
                                   description="the object's diameter D for the heat transfer coefficient "
                                               "(Churchill–Bernstein and Churchill–Chu over a cylinder) [m]")
    h_c: float | None = Field(None, ge=0.0, le=1.0e4,
                              description="the convective heat transfer coefficient [W/(m²·K)]; unset: from "
                                          "diameter, the scene's wind and air temperature")
    humidity: float = Field(1.0, ge=0.0, le=1.0, description="the air's relative humidity (evaporation) [1]")
    gravity: Acceleration = Field((0.0, -G, 0.0), description="gravitational acceleration [m/s²]")
    shear: tuple[Stress, Stress, Stress] = Field((0.0, 0.0, 0.0),
                                                 description="the air's shear stress on the film's surface [Pa]")
    base_resistance: Length(1.0) | None = Field(None,
                                                description="the substrate's thermal resistance below the film's "
                                                            "ice, as a thickness of ice b_0 [m] (wood, k ≈ 0.1 "
                                                            "W/(m·K): 1 cm of it is 0.2 m of ice); unset: none")
    max_thickness: float = Field(1.0e-3, gt=1.0e-6, le=0.01,
                                 description="the thickest film the flow substeps are stable for [m] "
                                             "(substeps: 3·ū(h)·dt_sub ≤ r_d)")
    contact_distance: float = Field(1.25, gt=0.5, le=4.0,
                                    description="a liquid particle joins the film closer than this × 2·r_d [1]")
    rain_rate: float | None = Field(None, ge=0.0, le=1.0e-4, description="impingement = \"flux\": R [m/s]; "
                                                                          "default: the scene's")
    T_rain: float | None = Field(None, gt=150.0, le=400.0, description="impingement = \"flux\": the rain's "
                                                                       "temperature [K]; default: the scene's")
    shed_thickness: Length(0.01) | None = Field(None,
                                         description="a film thicker than this sheds a liquid particle (FLIP water "
                                                     "again) off its element, along the normal, beyond the contact "
                                                     "distance [m]; default: a particle's diameter 2r_d")
    drip_diameter: Length(0.02) = Field(5.0e-3,
                                 description="the diameter of the pendant drop a downward-facing element sheds "
                                             "once its film holds that drop's water [m] (Makkonen 1988: about 5 mm; "
                                             "a Bond number ρ_w·g·D²/σ of 3.2); the drop leaves as liquid particles")
    ice_particle: Literal["packed", "drop"] = Field(
        "packed", description="the mass of an ICE particle the film's ice makes: \"packed\" (the ice of its site in "
                              "a close packing of touching particles, ρ_i·(2r_d)³/√2: the placement fills the "
                              "surface with touching particles, so the deposit is dense ice) or \"drop\" (the "
                              "liquid particle's ρ_w·4/3·π·r_d³, a frozen drop)")
    ice_site: Literal["lattice", "hollow"] = Field(
        "lattice", description="where a new ICE particle goes: \"lattice\" (a site of the close-packed lattice "
                               "of spacing 2r_d next to its element, each site standing for ρ_i·(2r_d)³/√2 of "
                               "ice: the deposit fills at ice's density) or \"hollow\" (the freezing stage's "
                               "hollow of the surface, which packs loosely)")


class FilmStage(Stage):
    """A thin water film on the surface elements: lubrication flow, Messinger–Myers heat balance, dense ice."""

    slot = "film"
    name = "lubrication"
    Params = FilmParams
    reads = ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass", "cell_T", "cell_T_fixed")
    writes = ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass", "particle_cooling",
              "particle_deposit", "particle_surface_area", "particle_film_mass", "particle_film_heat",
              "particle_film_ice", "particle_film_velocity", "particle_film_normal", "particle_film_base",
              "particle_film_T", "particles_removed", "cell_T")

    def __init__(self, params, ctx):
        super().__init__(params, ctx)
        p = params
        scene = ctx.scene
        self.time_lapse = k = scene.lapse
        T_air = float(scene.resolve("T_air", None, param="T_air", default=T_MELT))
        wind = scene.resolve("wind", None, param="wind", default=(0.0, 0.0, 0.0))
        speed = math.hypot(wind[0], wind[2])
        mats = ctx.materials
        if p.h_c is None and p.diameter is None:
            raise ValueError("needs the object's diameter (parameter diameter) or h_c for its heat transfer "
                             "coefficient")
        self.h_c = float(p.h_c if p.h_c is not None else heat_transfer_coefficient(p.diameter, speed, T_air,
                                                                                   mats.medium))
        self.q_e = evaporative_loss(self.h_c, T_air, p.humidity, mats.medium)
        self.flux = (0.0, 0.0, 0.0)
        self.T_rain = T_MELT
        if p.impingement == "flux":
            rate = float(scene.resolve("rain_rate", p.rain_rate, param="rain_rate"))
            self.T_rain = float(scene.resolve("T_rain", p.T_rain, param="T_rain", default=T_air))
            R = rate / MM_PER_H  # mm/h
            down = 1.0e-3 * R / 3.6  # Jones (1998): the vertical flux [kg/(m²·s)] ...
            across = 1.0e-3 * 0.067 * R**0.846 * speed  # ... and the wind-driven one, along the wind
            ux, uz = (wind[0] / speed, wind[2] / speed) if speed > 0.0 else (0.0, 0.0)
            self.flux = (k * across * ux, -k * down, k * across * uz)
        r = ctx.particle_radius
        u_max = film_speed(p.max_thickness, 1.0, mats.liquid.density, MU_WATER) \
            + math.sqrt(sum(s * s for s in p.shear)) * p.max_thickness / (2.0 * MU_WATER)
        self.substeps = max(1, int(math.ceil(3.0 * u_max * ctx.dt / r)))
        # an ICE particle's mass [kg]: the ice of a site of close-packed touching particles, or a frozen drop
        self.m_w = mats.liquid.density * 4.0 / 3.0 * math.pi * r**3  # a liquid particle [kg]
        self.m0 = (mats.ice.density * (2.0 * r) ** 3 / math.sqrt(2.0) if p.ice_particle == "packed"
                   else mats.liquid.density * 4.0 / 3.0 * math.pi * r**3)
        if p.impingement == "particles":
            self.writes = (*self.writes, "particles_removed_mass")

    def setup(self, state) -> None:
        ctx, dev, p = self.ctx, self.ctx.device, self.params
        g, r, mats = ctx.grid, ctx.particle_radius, ctx.materials
        n = max(1, state.capacity)
        self.bins = shared_bins(state)
        self.dirs = sample_directions(dev)
        c = K.FilmConstants()
        c.origin = wp.vec3(*g.origin)
        c.box_hi = wp.vec3(*(o + s * g.cell_size for o, s in zip(g.origin, g.shape)))
        c.inv_h = 1.0 / g.cell_size
        c.cell_size = g.cell_size
        c.rho = 2.0 * r
        c.reach = max(1, int(math.ceil(2.0 * c.rho / g.cell_size)))
        link = max(K.LINK * 2.0 * r, p.contact_distance * 2.0 * r)
        c.link_reach = max(1, int(math.ceil(link / g.cell_size)))
        c.link2 = (K.LINK * 2.0 * r) ** 2
        c.contact2 = (p.contact_distance * 2.0 * r) ** 2
        c.rho_w = mats.liquid.density
        c.mu = MU_WATER
        c.rho_i = mats.ice.density
        c.L_f = L_FUSION
        c.c_w = mats.liquid.specific_heat
        c.gravity = wp.vec3(*p.gravity)
        c.shear = wp.vec3(*p.shear)
        c.dt = ctx.dt
        c.dt_flow = ctx.dt / self.substeps
        k = self.time_lapse
        c.h_c = k * self.h_c
        c.q_e = k * self.q_e
        c.k_ice = k * mats.ice.conductivity
        c.b0 = p.base_resistance if p.base_resistance is not None else 0.0
        c.flux = wp.vec3(*self.flux)
        c.T_rain = self.T_rain
        c.C_cell = mats.medium.volumetric_heat_capacity * g.cell_volume
        c.m0 = self.m0
        c.m_w = self.m_w
        self.offsets = drop_offsets(p.drip_diameter, r, dev)
        c.drip_mass = self.offsets.shape[0] * self.m_w
        c.drip_diameter = p.drip_diameter
        c.shed_h = p.shed_thickness if p.shed_thickness is not None else 2.0 * r
        c.shed_offset = 1.05 * p.contact_distance * 2.0 * r
        self.c = c
        self.ledger = wp.zeros(K.LEDGER, dtype=wp.float64, device=dev)
        self.links = state.scratch.borrow(self, (n, K.MAX_LINKS), wp.int32, name="film.links")
        self.tmp_m = state.scratch.borrow(self, (n,), wp.float64, name="film.mass")
        self.tmp_H = state.scratch.borrow(self, (n,), wp.float64, name="film.heat")
        self.ready = wp.zeros(n, dtype=wp.int32, device=dev)
        self.dirty = wp.ones(n, dtype=wp.int32, device=dev)  # elements whose geometry is recomputed
        self.made = wp.zeros(1, dtype=wp.int32, device=dev)
        self.none = wp.zeros(1, dtype=wp.float32, device=dev)  # no pendant drops: layer growth's tip arrays
        # layer growth's tallies (freeze.layer.LayerGrowth): 1 ICE particles made, 2 full deposits with no site,
        # 3 particles the store had no room for
        self.tallies = wp.zeros(7, dtype=wp.float64, device=dev)
        # 0 drops shed, 1 drops or particles the store had no room for, 2 particles shed by thick films
        self.drips = wp.zeros(3, dtype=wp.float64, device=dev)
        self.compactor = ParticleCompactor(state, holder=self) if p.impingement == "particles" else None
        self.slots = NewSlots(state, ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass",
                                      "particle_cooling"))
        self.grow_fc, self.grow_lc = self.growth_constants(state, g)

    def growth_constants(self, state, g) -> tuple:
        """Layer growth's constants structs (``freeze.kernels.FreezeConstants``, ``freeze.layer.LayerConstants``)
        with what ``grow_particles`` reads of them: the film's ice is placed as the freezing stage places it."""
        c, r = self.c, self.ctx.particle_radius
        fc = FreezeConstants()
        fc.origin, fc.inv_h, fc.contact2 = c.origin, c.inv_h, c.contact2
        fc.area, fc.L_f, fc.c_liq = 4.0 * math.pi * r**2, c.L_f, c.c_w
        lc = LayerConstants()
        lc.m0, lc.capacity, lc.reach, lc.rho, lc.box_hi, lc.margin = c.m0, state.capacity, c.reach, c.rho, c.box_hi, r
        lc.reach_touch = max(1, int(math.ceil(TOUCH * c.rho / g.cell_size)))
        lc.lattice = int(self.params.ice_site == "lattice")
        turn = 2.0 * LATTICE_REACH + 1.0 if lc.lattice else 3.0  # the new particles that could overlap [ρ]
        lc.reach_turn = max(1, int(math.ceil(turn * c.rho / g.cell_size)))
        return fc, lc

    def step(self, state) -> None:
        st, dev, c = state, self.ctx.device, self.c
        cap = st.capacity
        self.bins.refresh(self.key, st)
        self.dirty.fill_(1)  # every element: another stage may have frozen or melted particles
        self.geometry(st)
        if self.compactor is not None:
            wp.launch(K.join_film, dim=cap,
                      inputs=[st.particle_x, st.particle_phase, st.particle_count, self.bins.head, self.bins.next,
                              st.particle_T, st.particle_mass, st.particle_surface_area, c, st.particle_film_mass,
                              st.particle_film_heat, self.compactor.keep, self.ledger], device=dev)
            self.compactor.compact()
            self.bins.build(st)
        else:
            wp.launch(K.impinge, dim=cap,
                      inputs=[st.particle_x, st.particle_phase, st.particle_count, self.bins.head, self.bins.next,
                              st.particle_surface_area, st.particle_film_normal, c,
                              st.particle_film_mass, st.particle_film_heat, self.ledger], device=dev)
        wp.launch(K.element_links, dim=cap,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, self.bins.head, self.bins.next, c,
                          st.particle_film_normal, self.links, self.ledger], device=dev)
        # the balance first: what the element cannot freeze runs off (Messinger's runback), as LEWICE orders it
        wp.launch(K.freeze_elements, dim=cap,
                  inputs=[st.particle_count, st.particle_x, st.particle_surface_area, st.particle_film_normal,
                          st.cell_T, st.cell_T_fixed, c, st.particle_film_base, st.particle_film_mass,
                          st.particle_film_heat, st.particle_film_ice, st.particle_film_T, self.ledger], device=dev)
        for _ in range(self.substeps):
            self.flow(st)
        self.shed(st)
        self.grow(st)

    def geometry(self, st) -> None:
        """The areas and normals of the marked elements (``dirty``)."""
        wp.launch(K.element_geometry, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, self.bins.head, self.bins.next,
                          self.dirs, self.c, self.dirty, st.particle_surface_area, st.particle_film_normal,
                          st.particle_film_base], device=self.ctx.device)

    def flow(self, st) -> None:
        """One upwind flow substep: velocities, then the fluxes into a copy of the film, copied back."""
        dev, c = self.ctx.device, self.c
        wp.launch(K.film_flow_velocity, dim=st.capacity,
                  inputs=[st.particle_count, st.particle_surface_area, st.particle_film_normal,
                          st.particle_film_mass, c, st.particle_film_velocity], device=dev)
        wp.copy(self.tmp_m, st.particle_film_mass)
        wp.copy(self.tmp_H, st.particle_film_heat)
        wp.launch(K.film_outflow, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_count, st.particle_surface_area, st.particle_film_velocity,
                          self.links, c, st.particle_film_mass, st.particle_film_heat, self.tmp_m, self.tmp_H],
                  device=dev)
        wp.copy(st.particle_film_mass, self.tmp_m)
        wp.copy(st.particle_film_heat, self.tmp_H)

    def shed(self, st) -> None:
        """Downward-facing elements that hold a pendant drop's water shed it as liquid particles; a film thicker than
        ``shed_thickness`` elsewhere sheds one liquid particle a step."""
        self.slots.begin()
        wp.launch(K.shed_thick, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_v, st.particle_T, st.particle_phase, st.particle_mass,
                          st.particle_count, st.capacity, st.particle_surface_area, st.particle_film_normal,
                          st.particle_film_velocity, self.c, st.particle_film_mass, st.particle_film_heat,
                          self.drips], device=self.ctx.device)
        wp.launch(K.drip, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_v, st.particle_T, st.particle_phase, st.particle_mass,
                          st.particle_count, st.capacity, st.particle_surface_area, st.particle_film_normal,
                          st.particle_film_velocity, self.offsets, self.c, st.particle_film_mass,
                          st.particle_film_heat, self.drips], device=self.ctx.device)
        self.slots.finish()
        self.bins.build(st)

    def grow(self, st) -> None:
        """A film's ice of a whole particle's mass becomes an ICE particle (layer growth's placement); the new
        particles inherit their parents' bases."""
        dev, c = self.ctx.device, self.c
        wp.launch(K.unbury_ice, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_count, st.particle_phase, st.particle_surface_area, self.links,
                          st.particle_film_ice], device=dev)
        wp.launch(K.hand_ice, dim=st.capacity,
                  inputs=[st.particle_count, st.particle_surface_area, c, st.particle_film_ice, st.particle_deposit,
                          self.ready, self.ledger], device=dev)
        wp.launch(K.mark_siteless, dim=st.capacity,  # a ready element with no site would hold back its neighbours
                  inputs=[st.particle_x, st.particle_count, st.particle_phase, self.bins.head, self.bins.next,
                          self.dirs, c, self.grow_lc, st.particle_film_ice, st.particle_deposit, self.ready,
                          self.ledger], device=dev)
        wp.launch(K.pass_siteless_ice, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_count, st.particle_surface_area, self.links, self.ready,
                          st.particle_film_ice], device=dev)
        wp.launch(K.clear_siteless, dim=st.capacity, inputs=[st.particle_count, self.ready], device=dev)
        self.slots.begin()
        wp.launch(grow_particles, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_v, st.particle_T, st.particle_phase, st.particle_mass,
                          st.particle_deposit, self.ready, st.particle_count, self.slots.old, self.bins.head,
                          self.bins.next, self.dirs, self.grow_fc, self.grow_lc, st.particle_cooling, self.none,
                          self.none, self.tallies, self.ledger], device=dev)
        wp.launch(finish_growth, dim=1, inputs=[st.particle_count, self.slots.old, st.capacity, self.made],
                  device=dev)
        self.slots.finish()
        self.bins.build(st)
        wp.launch(K.inherit_base, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, self.made, self.bins.head,
                          self.bins.next, self.ready, st.particle_surface_area, c, st.particle_film_base],
                  device=dev)
        wp.launch(mark_made, dim=st.capacity,  # the new elements and those they cover: the next step sees them
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, self.made, self.bins.head,
                          self.bins.next, c.origin, c.inv_h, c.reach, (2.0 * c.rho) ** 2, self.dirty], device=dev)
        self.geometry(st)

    def check(self, state) -> None:
        """Raise if the film's ice or a drop found the particle store full (host; between steps)."""
        if self.tallies.numpy()[3] > 0 or self.drips.numpy()[1] > 0:
            raise SimulationError(f"film/{self.name}: the film's ice or a drop found the particle store full "
                                  f"(particles.capacity = {self.ctx.capacity}); raise the capacity")

    def water(self, state) -> dict[str, float]:
        """Where the water is [kg] (host, between steps): film, film's ice not yet a particle, deposits, and the
        liquid and ICE particles."""
        ph = state.live_particles("particle_phase")
        m = state.live_particles("particle_mass").astype(np.float64)
        return {"film": float(state.live_particles("particle_film_mass").sum()),
                "film_ice": float(state.live_particles("particle_film_ice").sum()),
                "deposit": float(state.live_particles("particle_deposit").astype(np.float64).sum()),
                "liquid_particles": float(m[ph <= int(WATER)].sum()),
                "ice_particles": float(m[ph == int(ICE)].sum())}

    def diagnostics(self, state) -> dict[str, float]:
        L = self.ledger.numpy()
        t = self.tallies.numpy()
        area = state.live_particles("particle_surface_area").astype(np.float64)
        fm = state.live_particles("particle_film_mass")
        fi = state.live_particles("particle_film_ice")
        w = self.water(state)
        return {"film_mass_kg": w["film"], "film_ice_kg": w["film_ice"], "film_impinged_kg": float(L[0]),
                "film_joined_kg": float(L[4]), "film_frozen_kg": float(L[6]), "film_heat_released_J": float(L[7]),
                "film_heat_to_air_J": float(L[8]), "film_heat_to_substrate_J": float(L[9]),
                "film_heat_to_free_cells_J": float(L[2]), "film_heat_to_held_cells_J": float(L[3]),
                "film_wet_area_m2": float(area[fm > 0.0].sum()), "film_area_m2": float(area.sum()),
                "film_particles_made": float(t[1]),
                # ice waiting beyond a whole particle on an element whose deposit is not placed yet: the placement
                # (one new particle within 3ρ a step) lags the freezing; lower dt·k when it grows [kg]
                "film_ice_waiting_kg": float(np.maximum(fi - self.m0, 0.0).sum()),
                "film_deposits_without_site": float(t[2]),
                "film_drops_shed": float(self.drips.numpy()[0]), "film_particles_shed": float(self.drips.numpy()[2]),
                "film_drop_particles": float(self.offsets.shape[0]),
                "film_link_overflows": float(L[10]), "film_substeps": float(self.substeps),
                "film_h_c_W_m2K": self.h_c, "film_q_e_W_m2": self.q_e}
