"""Rain emission (paper §3.1, eqs. 3–4): Marshall–Palmer drops, flux-weighted, on the device.

Every substep, on the device:

1. ``plan_drops`` (one thread): the target mass ṁ·dt (ṁ = k·ρ_w·R·A, A the emitter's
   horizontal area, k the storm's time-lapse ``ctx.scene.lapse``, ``glaze_ice.timelapse``) is added to a mass account; n = ⌊account / m̄⌋ drops are emitted (m̄
   the mean drop mass of the flux distribution), at most ``max_drops`` per substep. Each
   emitted drop withdraws its own mass from the account, so the emitted mass tracks R·A·t
   within a few drop masses at every time, with no shot noise in the drop count.
2. ``emit_drops`` (one thread per possible drop): draws D from the flux distribution
   N(D)·v(D) by inverse CDF (a table built at assembly), a position on the emitter, the
   velocity (wind + Atlas fall speed downwards) — the drop is placed below the emitter along
   its velocity by a random fraction of the substep's travel, capped at one cell so that no
   drop jumps past the advect stage's collision test into an object —, splits it into particles and
   appends them at ``atomic_add(particle_count, n)``; slots past the capacity are not
   written, their mass is tallied and the overflow flag is raised.
3. ``finish_emission`` (one thread): clamps the count to the capacity, advances the step
   counter that seeds the next substep's random numbers.

Random numbers: ``wp.rand_init(seed, offset)`` with the seed derived from the run seed
and the stage index, the offset from the device step counter and the thread. With
``sampling = "quasi"`` a drop's horizontal position and size come from the R2
low-discrepancy sequence (Roberts 2018) indexed by the drop's serial number and shifted
by a random rotation: the rain is then spread evenly in position and size at every scale
(much lower variance of the mass landing on a small target); ``"random"`` draws both
independently.

Particles per drop (``mass_rule``):

- ``"conserve"`` (default): n = clamp(round(D³/(8 r_d³)), 1, max_particles_per_drop)
  particles, each carrying m_drop/n; no water is lost, small drops become one particle.
- ``"paper"``: eq. 4, the largest natural n ≤ D³/(8 r_d³); drops with n = 0 are skipped
  and each particle carries ``particle_mass`` (default ρ_w·4/3·π·r_d³). At r_d = 1 mm this
  discards every drop under 2 mm (≈ 60 % of the rain mass at 25 mm/h); the discarded
  mass is reported (``discarded_mass_kg``).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field

from glaze_core import Stage, StageParams
from glaze_core.facts import fact_field
from glaze_core.errors import SimulationError
from glaze_core.particles import NewSlots
from glaze_core.phases import SUPERCOOLED, WATER
from glaze_core.physics import PI, T_MELT

from .rain import FluxDistribution, implied_rain_rate, marshall_palmer_slope

from glaze_core.model import Position, Velocity

# R2 sequence constants (plastic number), as 32-bit fixed point
_PHI2 = 1.32471795724474602596
R2_A1 = int(round((1.0 / _PHI2) % 1.0 * 2**32)) & 0xFFFFFFFF
R2_A2 = int(round((1.0 / _PHI2**2) % 1.0 * 2**32)) & 0xFFFFFFFF
R2_A1_W = wp.constant(wp.uint32(R2_A1))
R2_A2_W = wp.constant(wp.uint32(R2_A2))


MAX_PER_DROP = 4096  # the most particles one drop is split into [1]


class EmitParams(StageParams):
    preset: Literal["paper", "physical"] = Field("physical",
                                                 description="'paper': Table 2 as printed (λ = 119.2 /m, eq. 4 "
                                                             "particles per drop); 'physical': Λ(R), mass kept")
    rain_rate: float | None = fact_field("rain_rate", description="rain rate R [m/s of water depth] (25 mm/h = "
                                                                  "6.944e-6), 0..1e-4; default: the scene's 'rain_rate'")
    slope: float | None = Field(None, gt=0.0, le=1.0e5,
                                description="Marshall–Palmer slope Λ [1/m]; default 4.1·R[mm/h]^−0.21 mm⁻¹")
    N0: float = Field(8.0e6, gt=0.0, le=1.0e12,
                      description="Marshall–Palmer intercept N0 [m⁻⁴] (8000 mm⁻¹m⁻³); only reported: the drop "
                                  "count is set by R, see implied_rain_rate")
    D_min: float = Field(2.0e-4, gt=1.1e-4, le=1.0e-2, description="smallest drop diameter [m] (> 0.11 mm)")
    D_max: float = Field(6.0e-3, gt=1.1e-4, le=1.0e-2, description="largest drop diameter [m]")
    temperature: float | None = Field(None, gt=150.0, le=400.0,
                                      description="temperature of the rain [K]; default: scene 'T_rain', else 268.15")
    wind: Velocity | None = Field(None, description="wind velocity the drops carry [m/s]; default: the scene's 'wind'")
    emitter_min: Position | None = Field(None, description="lower corner of the emitter box [m]; default: domain top")
    emitter_max: Position | None = Field(None, description="upper corner of the emitter box [m]; drops enter at its "
                                                       "top (y = emitter_max[1])")
    mass_rule: Literal["conserve", "paper"] | None = Field(None, description="particles per drop, see module docs; "
                                                                            "unset: the preset's")
    particle_mass: float | None = Field(None, gt=0.0, le=1.0,
                                        description="mass of one particle under mass_rule='paper' [kg]; "
                                                    "default ρ_w·4/3·π·r_d³")
    max_particles_per_drop: int = Field(64, ge=1, le=MAX_PER_DROP, description="cap on particles per drop [1]")
    sampling: Literal["quasi", "random"] = Field("quasi", description="drop position/size sampling")
    max_drops: int | None = Field(None, ge=1, le=10_000_000,
                                  description="drops launched per substep at most [1]; default from the mean rate")
    on_overflow: Literal["error", "drop"] = Field("error",
                                                  description="particle store full: stop the run (error) at the "
                                                              "next diagnostics check, or discard and count")


@wp.func
def fixed_unit(a: wp.uint32) -> float:
    return float(a >> wp.uint32(8)) * (1.0 / 16777216.0)


@wp.func
def lookup_diameter(table: wp.array(dtype=wp.float32), u: float) -> float:
    k = table.shape[0]
    q = u * float(k - 1)
    i = wp.clamp(int(wp.floor(q)), 0, k - 2)
    f = q - float(i)
    return table[i] * (1.0 - f) + table[i + 1] * f


@wp.func
def atlas(D: float) -> float:
    return wp.max(9.65 - 10.3 * wp.exp(-600.0 * D), 0.0)


@wp.kernel
def plan_drops(account: wp.array(dtype=wp.float64), mass_per_substep: wp.float64, mean_mass: wp.float64,
               max_drops: int, n_drops: wp.array(dtype=wp.int32), throttled: wp.array(dtype=wp.int32)):
    account[0] = account[0] + mass_per_substep
    n = int(wp.floor(account[0] / mean_mass))
    if n < 0:
        n = 0
    if n > max_drops:
        n = max_drops
        throttled[0] = 1
    n_drops[0] = n


@wp.struct
class EmitConstants:
    """What ``emit_drops`` needs of the stage, fixed at setup (SI units)."""

    seed: int  # random seed of the stage [1]
    max_drops: int  # drops launched per substep at most [1]
    quasi: int  # 1: R2 low-discrepancy position and size; 0: independent random draws
    emin: wp.vec3  # emitter box, lower corner [m]
    emax: wp.vec3  # emitter box, upper corner [m]; drops enter at y = emax[1]
    wind: wp.vec3  # wind the drops carry [m/s]
    dt: float  # substep [s]
    rho: float  # water density [kg/m³]
    r_d: float  # particle radius [m]
    paper_rule: int  # 1: eq. 4 particles per drop, each of paper_mass; 0: mass kept
    paper_mass: float  # particle mass under the paper rule [kg]
    max_per_drop: int  # particles per drop at most [1]
    T_rain: float  # rain temperature [K]
    c_liq: float  # specific heat of the liquid [J/(kg K)]
    capacity: int  # particle store capacity [1]
    max_offset: float  # most a drop is placed below the emitter: one cell [m]


@wp.kernel
def emit_drops(c: EmitConstants, n_drops: wp.array(dtype=wp.int32), counter: wp.array(dtype=wp.int32),
               serial: wp.array(dtype=wp.int32), table: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
               x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
               phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32),
               account: wp.array(dtype=wp.float64), tallies: wp.array(dtype=wp.float64),
               overflow: wp.array(dtype=wp.int32)):
    d = wp.tid()
    if d >= n_drops[0]:
        return
    state = wp.rand_init(c.seed, counter[0] * (c.max_drops + 1) * 64 + d * 64)
    g = wp.uint32(serial[0] + d)
    if c.quasi != 0:
        # the rotation is the same for every drop of the run: derived from the seed only
        st0 = wp.rand_init(c.seed, 7)
        rot1 = wp.uint32(wp.randi(st0))
        rot2 = wp.uint32(wp.randi(st0))
        ux = fixed_unit(g * R2_A1_W + rot1)
        uD = fixed_unit(g * R2_A2_W + rot2)
    else:
        ux = wp.randf(state)
        uD = wp.randf(state)
    D = lookup_diameter(table, uD)
    m_drop = c.rho * PI / 6.0 * D * D * D
    wp.atomic_sub(account, 0, wp.float64(m_drop))
    wp.atomic_add(tallies, 0, wp.float64(m_drop))  # rain mass that crossed the emitter
    vel = c.wind + wp.vec3(0.0, -atlas(D), 0.0)
    frac = wp.randf(state)
    centre = wp.vec3(c.emin[0] + ux * (c.emax[0] - c.emin[0]), c.emax[1],
                     c.emin[2] + wp.randf(state) * (c.emax[2] - c.emin[2]))
    # spread the drops below the emitter as if they had crossed it during the substep, but by at
    # most one cell: a longer jump would skip the collision test of the advect stage (a drop
    # born inside an object just below the emitter)
    travel = wp.length(vel) * c.dt
    if travel > c.max_offset:
        centre = centre + vel * (frac * c.dt * c.max_offset / travel)
    else:
        centre = centre + vel * (frac * c.dt)
    ratio = D * D * D / (8.0 * c.r_d * c.r_d * c.r_d)
    n = int(0)
    m_p = float(0.0)
    if c.paper_rule != 0:
        n = wp.min(int(wp.floor(ratio)), c.max_per_drop)
        m_p = c.paper_mass
        if n == 0:
            wp.atomic_add(tallies, 1, wp.float64(m_drop))  # discarded (eq. 4 gives no particle)
            return
    else:
        n = wp.clamp(int(wp.round(ratio)), 1, c.max_per_drop)
        m_p = m_drop / float(n)
    start = wp.atomic_add(count, 0, n)
    phase_code = SUPERCOOLED
    if c.T_rain >= T_MELT:
        phase_code = WATER
    spread = wp.max(0.5 * D - c.r_d, 0.0)
    wp.atomic_add(tallies, 4, wp.float64(1.0))
    for k in range(n):
        s = start + k
        if s >= c.capacity:
            overflow[0] = 1
            wp.atomic_add(tallies, 3, wp.float64(m_p))
        else:
            offset = wp.vec3(0.0)
            if n > 1:
                offset = wp.sample_unit_sphere(state) * spread
            q = centre + offset
            # the emitter's z-range bounds every particle (a 2-D scene is one cell thick in z)
            q = wp.vec3(q[0], wp.clamp(q[1], -1.0e30, c.emax[1]), wp.clamp(q[2], c.emin[2], c.emax[2]))
            x[s] = q
            v[s] = vel
            T[s] = c.T_rain
            phase[s] = phase_code
            mass[s] = m_p
            wp.atomic_add(tallies, 2, wp.float64(m_p))
            wp.atomic_add(tallies, 5, wp.float64(m_p) * wp.float64(c.c_liq * (c.T_rain - T_MELT)))


@wp.kernel
def finish_emission(count: wp.array(dtype=wp.int32), capacity: int, n_drops: wp.array(dtype=wp.int32),
                    counter: wp.array(dtype=wp.int32), serial: wp.array(dtype=wp.int32),
                    emitted: wp.array(dtype=wp.float64), tallies: wp.array(dtype=wp.float64)):
    if count[0] > capacity:
        count[0] = capacity
    counter[0] = counter[0] + 1
    serial[0] = serial[0] + n_drops[0]
    emitted[0] = tallies[2]


class MarshallPalmerRain(Stage):
    """Marshall–Palmer rain, flux-weighted drop sizes, Atlas fall speed plus wind, mass-exact (module docs)."""

    slot = "emit"
    name = "marshall_palmer"
    Params = EmitParams
    reads = ()
    # particles_removed_mass is declared here so that it is allocated whenever rain falls: the
    # core's ParticleCompactor (used by every advect stage that removes particles) then adds the
    # mass of what leaves the domain to it, which the mass ledger needs (and, in particles_removed_heat,
    # the float64 mass and heat the energy ledger needs).
    writes = ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass", "rain_mass_emitted",
              "particles_removed_mass", "particles_removed_heat")

    @classmethod
    def refined_params(cls, params: dict, k: int) -> dict:
        """Particles K times smaller: K³ as many per drop (the cap too, at most its bound: a drop split into
        fewer particles keeps its mass), a given particle mass K³ times smaller; the rain rate and the drop
        sizes stay (``glaze_core.refine``)."""
        out = dict(params)
        cap = int(params.get("max_particles_per_drop", EmitParams.model_fields["max_particles_per_drop"].default))
        out["max_particles_per_drop"] = min(cap * k**3, MAX_PER_DROP)
        if params.get("particle_mass") is not None:
            out["particle_mass"] = float(params["particle_mass"]) / k**3
        return out

    def __init__(self, params: EmitParams, ctx):
        super().__init__(params, ctx)
        p = params
        if p.D_max <= p.D_min:
            raise ValueError(f"D_max ({p.D_max}) must exceed D_min ({p.D_min})")
        self.rain_rate = float(ctx.scene.resolve("rain_rate", p.rain_rate, param="rain_rate"))
        self.mass_rule = p.mass_rule or ("paper" if p.preset == "paper" else "conserve")
        if p.slope is not None:
            self.slope = p.slope
        elif p.preset == "paper":
            self.slope = 0.1192e3  # Table 2 as printed (Marshall–Palmer gives 2.09e3 /m at 25 mm/h)
        else:
            self.slope = marshall_palmer_slope(max(self.rain_rate, 1e-9))
        self.T_rain = float(ctx.scene.resolve("T_rain", p.temperature, param="temperature", default=268.15))
        self.wind = tuple(ctx.scene.resolve("wind", p.wind, param="wind", default=(0.0, 0.0, 0.0)))
        g = ctx.grid
        lo = np.asarray(g.origin, float)
        hi = lo + np.asarray(g.extent, float)
        emin = np.asarray(p.emitter_min if p.emitter_min is not None else (lo[0], hi[1] - 0.5 * g.cell_size, lo[2]))
        emax = np.asarray(p.emitter_max if p.emitter_max is not None else (hi[0], hi[1] - 0.5 * g.cell_size, hi[2]))
        if np.any(emax[[0, 2]] < emin[[0, 2]]):
            raise ValueError("emitter_max must not be below emitter_min in x and z")
        if emax[1] < lo[1] or emax[1] > hi[1]:
            raise ValueError(f"emitter_max: the emitter top y = {emax[1]} m lies outside the domain "
                             f"[{lo[1]}, {hi[1]}] m")
        self.emin, self.emax = emin, emax
        self.area = float((emax[0] - emin[0]) * (emax[2] - emin[2]))
        if self.area <= 0.0 and self.rain_rate > 0.0:
            raise ValueError("the emitter has zero horizontal area (emitter_min/emitter_max span no x-z rectangle)")
        self.rho = ctx.materials.liquid.density
        self.dist = FluxDistribution(self.slope, p.D_min, p.D_max)
        self.mean_mass = self.dist.mean_drop_mass(self.rho)
        # the storm's time-lapse k (the scene's fact, shared with freeze, exchange, conduction): rain k
        # times denser than R, drop sizes still those of R
        self.time_lapse = ctx.scene.lapse
        self.mass_rate = self.rho * self.rain_rate * self.area * self.time_lapse  # kg/s
        r = ctx.particle_radius
        self.paper_mass = p.particle_mass if p.particle_mass is not None else self.rho * 4.0 / 3.0 * math.pi * r**3
        lam = self.mass_rate * ctx.dt / self.mean_mass
        self.max_drops = p.max_drops or int(math.ceil(lam + 8.0 * math.sqrt(lam) + 16.0 + 0.1 * lam))
        if self.mass_rule == "paper" and p.D_max ** 3 / (8 * r**3) < 1.0:
            raise ValueError(f"mass_rule='paper' with particles.radius {r} m: even D_max = {p.D_max} m gives "
                             f"n = 0 particles per drop (eq. 4); every drop would be discarded")

    def setup(self, state) -> None:
        dev = self.ctx.device
        self.table = wp.array(self.dist.inverse_table().astype(np.float32), dtype=wp.float32, device=dev)
        self.account = wp.zeros(1, dtype=wp.float64, device=dev)
        self.n_drops = wp.zeros(1, dtype=wp.int32, device=dev)
        self.throttled = wp.zeros(1, dtype=wp.int32, device=dev)
        self.counter = wp.zeros(1, dtype=wp.int32, device=dev)
        self.serial = wp.zeros(1, dtype=wp.int32, device=dev)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=dev)
        # tallies: 0 rain mass crossing the emitter, 1 discarded (paper rule), 2 put in the store,
        # 3 lost to overflow, 4 drops represented, 5 sensible heat put in the store, m·c_liq·(T − T_m) [J]
        # (the energy ledger's rain term, with L_f times the mass)
        self.tallies = wp.zeros(8, dtype=wp.float64, device=dev)
        self.seed = (self.ctx.seed * 1000003 + 7919 * (self.ctx.index + 1)) % (2**31 - 1)
        # every other particle field (APIC matrices, cooling integrals, ...) is reset to its fill value in the new
        # slots, and the new slots get ids
        self.slots = NewSlots(state, self.writes)
        c = self.constants = EmitConstants()
        c.seed, c.max_drops, c.quasi = self.seed, self.max_drops, int(self.params.sampling == "quasi")
        c.emin, c.emax, c.wind = wp.vec3(*self.emin), wp.vec3(*self.emax), wp.vec3(*self.wind)
        c.dt, c.rho, c.r_d = self.ctx.dt, self.rho, self.ctx.particle_radius
        c.paper_rule, c.paper_mass = int(self.mass_rule == "paper"), self.paper_mass
        c.max_per_drop, c.T_rain = self.params.max_particles_per_drop, self.T_rain
        c.c_liq, c.capacity = self.ctx.materials.liquid.specific_heat, state.capacity
        c.max_offset = self.ctx.grid.cell_size

    def step(self, state) -> None:
        if self.mass_rate <= 0.0:
            return
        dev, dt = self.ctx.device, self.ctx.dt
        self.slots.begin()
        wp.launch(plan_drops, dim=1, inputs=[self.account, wp.float64(self.mass_rate * dt),
                                             wp.float64(self.mean_mass), self.max_drops, self.n_drops,
                                             self.throttled], device=dev)
        wp.launch(emit_drops, dim=self.max_drops,
                  inputs=[self.constants, self.n_drops, self.counter, self.serial, self.table, state.particle_count,
                          state.particle_x, state.particle_v, state.particle_T, state.particle_phase,
                          state.particle_mass, self.account, self.tallies, self.overflow], device=dev)
        wp.launch(finish_emission, dim=1, inputs=[state.particle_count, state.capacity, self.n_drops, self.counter,
                                                  self.serial, state.rain_mass_emitted, self.tallies], device=dev)
        self.slots.finish()

    def check(self, state=None) -> None:
        """Raise if the particle store overflowed and ``on_overflow = "error"`` (host; between steps)."""
        if self.params.on_overflow == "error" and int(self.overflow.numpy()[0]):
            raise SimulationError(f"emit/{self.name}: the particle store is full (particles.capacity = "
                                  f"{self.ctx.capacity}); raise the capacity, remove particles that leave the "
                                  "domain, or set on_overflow = \"drop\"")

    def diagnostics(self, state) -> dict[str, float]:
        t = self.tallies.numpy()
        steps = int(self.counter.numpy()[0])
        elapsed = steps * self.ctx.dt
        self.check(state)
        return {
            "target_mass_kg": self.mass_rate * elapsed,
            "rain_mass_kg": float(t[0]),
            "emitted_mass_kg": float(t[2]),
            "discarded_mass_kg": float(t[1]),
            "overflow_mass_kg": float(t[3]),
            "drops": float(t[4]),
            "emitted_sensible_heat_J": float(t[5]),
            "time_lapse": self.time_lapse,
            "throttled": float(self.throttled.numpy()[0]),
            "slope_per_m": self.slope,
            "emitter_area_m2": self.area,
            "mean_drop_mass_kg": self.mean_mass,
            "implied_rain_rate_m_per_s": implied_rain_rate(self.params.N0, self.slope, self.params.D_min,
                                                           self.params.D_max),
        }

