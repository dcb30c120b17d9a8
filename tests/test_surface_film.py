"""The surface film (``film/lubrication``, docs/film.md) against exact answers.

- **Nusselt** (1916; Bird, Stewart & Lightfoot, Transport Phenomena §2.2): a steady film fed at a volume flow q
  per unit width down a plane inclined at θ is h = (3νq/(g·sin θ))^(1/3) thick. The plane is a two-layer lattice of
  SOLID particles (spacing 2r_d) rotated by θ; the test feeds the second row of its top face (the first is its rim,
  whose elements face partly upslope) with q·2r_d·dt per element and step, from a dry plate, until the front has
  crossed it 2.5 times, and reads h = m/(ρ_w·A) on the interior elements of the middle column.
- **Mass**: rain particles fall on a cold inclined plate (−8 °C, its substrate behind 2 mm of ice-equivalent
  resistance), join the film, run and freeze into ICE particles; the water in the particles, the film, its ice and
  the deposits is the same to 1e-12 relative at every step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import SceneBuilderAPI
from glaze_core.phases import ICE, WATER
from glaze_core.physics import G, T_MELT

from .test_capture_contract import guarded_substep

R_D = 5e-4  # particle radius [m]: elements of (2r_d)² = 1 mm²
D = 2 * R_D
RHO_W = 999.8  # the default liquid's density [kg/m³]
NU = 1.79e-3 / RHO_W  # water at 0 °C [m²/s]
NS, NT = 16, 5  # plate rows (down the slope) and columns


def plate(theta_deg: float, origin=(0.004, 0.026, 0.002)) -> list[tuple[float, float, float]]:
    """Two layers of NS × NT SOLID particles at spacing 2r_d in a plane inclined at θ (down the slope: +x, −y);
    index (layer, row, column) → layer·NS·NT + row·NT + column."""
    th = math.radians(theta_deg)
    down = np.array([math.cos(th), -math.sin(th), 0.0])
    normal = np.array([math.sin(th), math.cos(th), 0.0])
    o = np.array(origin)
    return [tuple(o + i * D * down + np.array([0.0, 0.0, (j + 1) * D]) - layer * D * normal)
            for layer in range(2) for i in range(NS) for j in range(NT)]


def plate_scene(pos, phases, dt, device="cpu", **film):
    return (SceneBuilderAPI(dt=dt, steps=1, grid=(8, 8, 3), cell_size=0.004, device=device, check_every=1)
            .particles(len(pos) + 200, R_D)
            .scene("placed", T_air=film.pop("T_air", T_MELT), positions=pos, phases=phases, hold_air=True)
            .stage("film", "lubrication", **film)
            .build())


def nusselt_run(theta: float, h: float) -> tuple[float, np.ndarray, np.ndarray]:
    """A plate at ``theta`` [°] fed at the rate q [m²/s] that makes Nusselt's thickness ``h`` [m] on its second top
    row, run until the front crosses it 2.5 times: (q, the film thickness [m] and the speed [m/s] of the middle
    column's rows 6..11)."""
    s = math.sin(math.radians(theta))
    q = G * s * h**3 / (3.0 * NU)  # the feed [m²/s] that makes Nusselt's h
    steps = 100
    dt = 2.5 * NS * D / (q / h) / steps  # the front (speed ū = q/h) crosses the plate 2.5 times
    pos = plate(theta)
    sim = plate_scene(pos, ["solid"] * len(pos), dt, h_c=0.0, impingement="flux", rain_rate=0.0,
                      max_thickness=1.5 * h)
    st = sim.state
    fed = NT + np.arange(NT)  # the second row of the top layer
    for _ in range(steps):
        m = st.particle_film_mass.numpy()
        m[fed] += RHO_W * q * D * dt
        st.particle_film_mass.assign(m)
        sim.step()
    n = NS * NT
    m = st.particle_film_mass.numpy()[:n].reshape(NS, NT)
    a = st.particle_surface_area.numpy()[:n].reshape(NS, NT).astype(np.float64)
    u = np.linalg.norm(st.particle_film_velocity.numpy()[:n].reshape(NS, NT, 3), axis=2)
    rows = slice(6, 12)
    return q, m[rows, NT // 2] / (RHO_W * a[rows, NT // 2]), u[rows, NT // 2]


@pytest.mark.parametrize("theta, h", [(30, 2e-5), (30, 3e-4), (60, 1e-4), (90, 2e-5), (90, 3e-4)])
def test_film_on_an_incline_has_nusselts_thickness(theta, h):
    q, got, u = nusselt_run(theta, h)
    assert np.allclose(got, h, rtol=0.05), got / h
    assert np.allclose(u, q / h, rtol=0.10), u / (q / h)  # ū = q/h, ∝ h²


def water(sim) -> float:
    """All the water of a run [kg]: particles (liquid and ICE; SOLID is not water), film, its ice, deposits, and the
    particles that left the domain."""
    st = sim.state
    w = sim.stages[-1].water(st)
    removed = float(st.particles_removed_mass.numpy()[0]) if st.has("particles_removed_mass") else 0.0
    return sum(w.values()) + removed


def rain_on_a_cold_plate(device, steps):
    pos = plate(30)
    n = len(pos)
    rng = np.random.default_rng(3)
    drops = [(0.006 + 0.010 * rng.random(), 0.030 + 0.004 * rng.random(), 0.0025 + 0.004 * rng.random())
             for _ in range(60)]
    sim = (SceneBuilderAPI(dt=0.005, steps=1, grid=(8, 10, 3), cell_size=0.004, device=device, check_every=1)
           .particles(n + 400, R_D)
           .scene("placed", T_air=265.15, positions=pos + drops, phases=["solid"] * n + ["supercooled"] * 60,
                  velocities=[(0.0, 0.0, 0.0)] * n + [(0.0, -2.0, 0.0)] * 60, hold_air=True, time_lapse=50.0)
           .stage("advect", "ballistic", drag_time=0.0)
           .stage("film", "lubrication", h_c=30.0, impingement="particles", max_thickness=5e-4, base_resistance=2e-3)
           .build())
    return sim


def test_film_mass_is_exact_through_landing_flow_and_freezing(device):
    sim = rain_on_a_cold_plate(device, 0)
    total = water(sim)
    seen, film = [], []
    for _ in range(120):
        sim.step()
        seen.append(water(sim))
        film.append(sim.stages[-1].water(sim.state)["film"])
    assert np.allclose(seen, total, rtol=1e-12, atol=0.0), (np.array(seen) - total) / total  # measured: 9e-16
    assert max(film) > 0.3 * total and film[-1] < 0.05 * total  # the water ran as a film, and froze
    d = sim.stages[-1].diagnostics(sim.state)
    ph = sim.state.live_particles("particle_phase")
    assert d["film_joined_kg"] > 0.5 * total  # the rain landed and joined the film
    assert d["film_particles_made"] >= 10 and (ph == ICE).sum() == d["film_particles_made"]  # and froze into ICE


def enthalpy(sim) -> float:
    """The water's enthalpy relative to ice at T_m [J]: liquid particles m·(L_f + c_w·(T − T_m)), the film
    m·L_f + H; the ICE particles, the film's ice and the deposits are ice at T_m."""
    st = sim.state
    ph = st.live_particles("particle_phase")
    m = st.live_particles("particle_mass").astype(np.float64)
    T = st.live_particles("particle_T").astype(np.float64)
    liquid = ph <= int(WATER)
    film = (L_F * st.live_particles("particle_film_mass") + st.live_particles("particle_film_heat")).sum()
    return float((m[liquid] * (L_F + C_W * (T[liquid] - T_M))).sum() + film)


def test_film_energy_goes_to_the_cells(device):
    """The heat the water gives up landing, running and freezing is the heat the cells took (held ones: the
    reservoir), to float32 round-off: the per-element balance loses and makes no energy."""
    sim = rain_on_a_cold_plate(device, 0)
    start = enthalpy(sim)
    for _ in range(120):
        sim.step()
    d = sim.stages[-1].diagnostics(sim.state)
    to_cells = d["film_heat_to_free_cells_J"] + d["film_heat_to_held_cells_J"]
    left = float(sim.state.particles_removed_mass.numpy()[0]) * (L_F + C_W * (265.15 - T_M))  # drops that missed
    assert start - enthalpy(sim) - left == pytest.approx(to_cells, rel=1e-6)
    assert d["film_heat_released_J"] == pytest.approx(to_cells, rel=1e-6)
    assert to_cells > 0.9 * start  # most of it froze


def test_film_step_is_capturable(monkeypatch):
    """The film stage's step (geometry, landing, flow, balance, new particles) is Warp launches only."""
    sim = rain_on_a_cold_plate("cpu", 0)
    sim.step()
    guarded_substep(sim, monkeypatch)


# --- the heat balance: stagnation-line growth on a cylinder against the 1-D Messinger/Myers model -------------------

T_M = T_MELT
RHO_I = 917.0  # the default ice's density [kg/m³]
K_I = 2.22  # its conductivity [W/(m·K)]
C_W = 4217.0  # the default liquid's specific heat [J/(kg·K)]
L_F = 333.4e3
H_C = 20.0  # the convective coefficient given to the stage [W/(m²·K)]
LAPSE = 1000.0  # the time-lapse k


def vapour_density(T):
    """Saturation vapour density over water [kg/m³] (Buck 1981), written here again for the 1-D model."""
    t = T - T_M
    return 611.21 * math.exp((18.678 - t / 234.5) * t / (257.14 + t)) / (461.5 * T)


def myers_1d(T_air, rain_mm_h, t_end):
    """The 1-D model of the stagnation line (Messinger 1953, Myers 2001), solved here with scipy: ice of thickness
    B on a substrate at T_s = T_air, the rain's flux w at T_d = T_air; the ice grows at the rime rate w/ρ_i while the
    loss at T_m, k_i·(T_m − T_s)/B + q_air, takes up the latent heat of all of it, and at the heat-limited
    (k_i·(T_m − T_s)/B + q_air)/(ρ_i·L_f) after (glaze), q_air = h_c·(T_m − T_a) + q_e + w·c_w·(T_m − T_d); time-lapsed
    by k. Returns (the solution B(t) [m] of the run's time t [s], B_g [m])."""
    from scipy.integrate import solve_ivp

    w = 1e-3 * rain_mm_h / 3.6
    h_m = H_C / (1.292 * 1005.0 * 0.85 ** (2.0 / 3.0))  # Chilton–Colburn, the default air
    q_e = 2.501e6 * h_m * (vapour_density(T_M) - vapour_density(T_air))
    q_air = H_C * (T_M - T_air) + q_e + w * C_W * (T_M - T_air)

    def rate(t, B):
        heat_limited = (K_I * (T_M - T_air) / max(B[0], 1e-12) + q_air) / L_F
        return [LAPSE * min(w, heat_limited) / RHO_I]

    sol = solve_ivp(rate, (0.0, t_end), [0.0], dense_output=True, rtol=1e-8, atol=1e-12, max_step=t_end / 400)
    B_g = K_I * (T_M - T_air) / (L_F * w - q_air) if L_F * w > q_air else math.inf
    return sol.sol, B_g


def cylinder(radius, rings=5, centre=(0.016, 0.016), layers=2):
    """A cylinder of SOLID particles along z: ``layers`` layers (the outer at ``radius`` [m]) of rings at spacing
    ≈ 2r_d, a particle at the top of each ring, ``rings`` rings 2r_d apart (a shell with an inner surface of its
    own, unless the layers fill it)."""
    pos = []
    for layer in range(layers):
        r = radius - layer * D
        n = int(round(2 * math.pi * r / D))
        for k in range(n):
            a = math.pi / 2 + 2 * math.pi * k / n
            pos += [(centre[0] + r * math.cos(a), centre[1] + r * math.sin(a), 0.002 + z * D) for z in range(rings)]
    return pos


@pytest.mark.parametrize("T_air, regime", [(263.15, "rime"), (271.15, "glaze")])
def test_stagnation_line_growth_matches_messinger_myers(T_air, regime):
    """25 mm/h of rain at T_air on a 12 mm cylinder in still air (h_c = 20 W/(m²·K), the substrate and the air
    held at T_air), k = 1000: the ice thickness B (``particle_film_base.w``, weighted by the area the rain sees) on
    the elements within 15° of the top of the middle rings follows the 1-D model within 10 % (rime at −10 °C: all
    freezes, B_g = 12.9 mm lies beyond the run; glaze at −2 °C: the top turns wet at Myers' B_g = 2.03 mm, within
    10 %, and grows at the heat-limited rate after). Measured (CPU, 2026-12-25, the lattice site): rime 0.951,
    0.955, 0.951, 0.961 of the model at steps 50–200; glaze 0.951, 0.984, 0.992, 0.995, the onset at B = 2.047 mm
    against B_g = 2.028 mm (+0.9 %)."""
    dt, steps = 0.005, 200
    pos = cylinder(0.006)
    sim = (SceneBuilderAPI(dt=dt, steps=1, grid=(8, 8, 2), cell_size=0.004, device="cpu", check_every=1)
           .particles(len(pos) + 3000, R_D)
           .scene("placed", T_air=T_air, positions=pos, phases=["solid"] * len(pos), hold_air=True,
                  time_lapse=LAPSE)
           .stage("film", "lubrication", h_c=H_C, impingement="flux", rain_rate=25.0 / 3.6e6, T_rain=T_air,
                  max_thickness=5e-4)
           .build())
    model, B_g = myers_1d(T_air, 25.0, dt * steps)
    st = sim.state
    onset = None
    for s in range(1, steps + 1):
        sim.step()
        x = st.live_particles("particle_x")
        top = ((st.live_particles("particle_surface_area") > 0) & (np.abs(x[:, 2] - 0.004) < 1.6 * D)
               & (x[:, 1] > 0.016)
               & (st.live_particles("particle_film_normal")[:, 1] > math.cos(math.radians(15.0))))
        weight = (st.live_particles("particle_surface_area") * st.live_particles("particle_film_normal")[:, 1])[top]
        B = float(np.average(st.live_particles("particle_film_base")[top, 3], weights=weight))
        wet = float((st.live_particles("particle_film_mass")[top] > 0).mean())
        if onset is None and wet >= 0.5:
            onset = B
        if s % 50 == 0:
            assert B == pytest.approx(model(s * dt)[0], rel=0.10), (s, B, model(s * dt)[0])
    assert sim.stages[0].diagnostics(st)["film_particles_made"] > 100  # the ice grew as particles
    if regime == "rime":
        assert B_g > 1.2 * model(dt * steps)[0] and onset is None
    else:
        assert B_g < 0.5 * model(dt * steps)[0]
        assert onset == pytest.approx(B_g, rel=0.10), (onset, B_g)


def test_film_drips_from_the_bottom_of_a_warm_cylinder():
    """Rain at T_m on a cylinder in air at T_m (nothing freezes): the film runs round it to its lowest line and leaves
    as pendant drops (5 mm, as the liquid particles that fill that ball), every one within 15° of the bottom; the
    mass stays exact across the hand-over to particles. The cylinder is filled (a shell's inner surface would
    collect water of its own)."""
    pos = cylinder(0.006, layers=6)
    sim = (SceneBuilderAPI(dt=0.01, steps=1, grid=(8, 8, 2), cell_size=0.004, device="cpu", check_every=1)
           .particles(len(pos) + 3000, R_D)
           .scene("placed", T_air=T_M, positions=pos, phases=["solid"] * len(pos), hold_air=True,
                  time_lapse=LAPSE)
           .stage("film", "lubrication", h_c=0.0, impingement="flux", rain_rate=25.0 / 3.6e6, T_rain=T_M,
                  max_thickness=5e-4)
           .build())
    stage, st = sim.stages[0], sim.state
    n_solid = len(pos)
    for _ in range(150):
        sim.step()
        w = stage.water(st)
        assert w["film"] + w["liquid_particles"] == pytest.approx(stage.diagnostics(st)["film_impinged_kg"],
                                                                   rel=1e-12)
    d = stage.diagnostics(st)
    assert d["film_drops_shed"] >= 2 and d["film_frozen_kg"] == 0.0
    x = st.live_particles("particle_x")[n_solid:].astype(np.float64)
    assert len(x) == d["film_drops_shed"] * d["film_drop_particles"]
    below = np.degrees(np.arctan2(np.abs(x[:, 0] - 0.016), 0.016 - x[:, 1]))  # 0: straight below the axis
    drops = x.reshape(-1, int(d["film_drop_particles"]), 3).mean(axis=1)
    centre_angle = np.degrees(np.arctan2(np.abs(drops[:, 0] - 0.016), 0.016 - drops[:, 1]))
    assert np.all(centre_angle <= 15.0), centre_angle
    assert np.all(x[:, 1] < 0.016 - 0.006) and below.max() < 45.0



def test_a_thick_film_becomes_flip_water_again():
    """Rain at T_m on a level plate in air at T_m: the film cannot run off, thickens to a particle's diameter
    (``shed_thickness``, 2r_d = 1 mm) and then sheds liquid particles of a particle's mass above it, one per element
    and step, so that no element holds more than 2r_d plus one step's rain and one particle; the mass is exact."""
    pos = plate(0)
    rate = 25.0 / 3.6e6
    sim = plate_scene(pos, ["solid"] * len(pos), 0.02, h_c=0.0, impingement="flux", rain_rate=rate, T_rain=T_MELT)
    st, stage = sim.state, sim.stages[0]
    n = NS * NT
    for _ in range(60):
        sim.step()
    k = 2000.0  # no time-lapse here: feed the film faster by hand, to reach 1 mm in a few steps
    for _ in range(40):
        m = st.particle_film_mass.numpy()
        m[:n] += 1e-3 * rate / 1e-3 * RHO_W * k * 1e-6 * 0.02  # ~0.05 mm of water per element and step
        st.particle_film_mass.assign(m)
        sim.step()
    w = stage.water(st)
    d = stage.diagnostics(st)
    fed = 40 * n * 1e-3 * rate / 1e-3 * RHO_W * k * 1e-6 * 0.02
    assert w["film"] + w["liquid_particles"] == pytest.approx(d["film_impinged_kg"] + fed, rel=1e-12)
    assert d["film_particles_shed"] > n  # every top element shed
    a = st.particle_surface_area.numpy()[:n].astype(np.float64)
    h = st.particle_film_mass.numpy()[:n] / (RHO_W * a)
    m_w = RHO_W * 4.0 / 3.0 * math.pi * R_D**3
    assert np.all(h < 2 * R_D + 0.06e-3 + m_w / (RHO_W * a))
    x = st.live_particles("particle_x").astype(np.float64)
    gap = np.linalg.norm(x[len(pos):, None, :] - x[None, :len(pos), :], axis=2).min(axis=1)
    assert np.all(gap > 1.25 * 2 * R_D)  # beyond the contact distance: they do not join the film where they are made


# --- the heat transfer coefficient and the parameters ---------------------------------------------------------------

@pytest.mark.parametrize("Re, tol", [(4e3, 0.15), (1e4, 0.10), (4e4, 0.05)])
def test_churchill_bernstein_agrees_with_hilpert(Re, tol):
    """Churchill & Bernstein (1977) against Hilpert's correlation for a cylinder in cross-flow, Nu = 0.193·Re^0.618
    ·Pr^⅓ for 4e3 < Re < 4e4 (Incropera & DeWitt, Fundamentals of Heat and Mass Transfer, Table 7.2), in air
    (Pr = 0.71); the two correlations differ by up to 13 % at the low end (Hilpert's own scatter is ±20 %)."""
    from glaze_ice.film.physics import churchill_bernstein

    assert churchill_bernstein(Re, 0.71) == pytest.approx(0.193 * Re**0.618 * 0.71 ** (1 / 3), rel=tol)


@pytest.mark.parametrize("Ra", [1e5, 1e6, 1e7])
def test_churchill_chu_agrees_with_morgan(Ra):
    """Churchill & Chu (1975) against Morgan's correlation for natural convection from a horizontal cylinder,
    Nu = 0.48·Ra^¼ for 1e4 < Ra < 1e7 (Incropera & DeWitt, Table 9.1), within 10 %, in air."""
    from glaze_ice.film.physics import churchill_chu

    assert churchill_chu(Ra, 0.71) == pytest.approx(0.48 * Ra**0.25, rel=0.10)


def test_heat_transfer_coefficient_of_a_twig():
    """A 12 mm cylinder at −5 °C, its surface at T_m: in still air h_c is natural convection's, about the paper's
    5.69 W/(m²·K); at 5 m/s forced convection's, in the 30–130 W/(m²·K) of wind."""
    from glaze_core.materials import Materials
    from glaze_ice.film.physics import heat_transfer_coefficient

    air = Materials().medium
    assert heat_transfer_coefficient(0.012, 0.0, T_MELT - 5.0, air) == pytest.approx(5.69, rel=0.10)
    assert 30.0 < heat_transfer_coefficient(0.012, 5.0, T_MELT - 5.0, air) < 130.0


def test_film_needs_a_diameter_or_h_c():
    with pytest.raises(Exception, match="diameter"):
        plate_scene(plate(30), ["solid"] * 2 * NS * NT, 0.01, impingement="flux", rain_rate=0.0)


@pytest.mark.parametrize("wind", [0.0, 5.0])
def test_dry_growth_on_a_cylinder_matches_jones(wind):
    """Jones (1998): with all impinging water frozen, a horizontal cylinder of radius R gains w·2R of ice per unit
    length and time (w his flux, tilted by the wind). A 12 mm filled cylinder (the ``cylinder`` builder) across the
    whole domain at −10 °C, 25 mm/h, k = 100, rain as a flux: all of it freezes dry, and the ice is Jones' within
    10 % without wind and at 5 m/s (measured +6.2 % and +5.6 % after 100 steps, +4.2 % and +4.4 % after 150: the
    film's surface is the union of the particles' balls of 2r_d, a little wider than R)."""
    from glaze_ice.common import ice_mass
    from glaze_ice.rain import jones_flux

    R, rate, k, dt, steps, length = 0.006, 25.0 / 3.6e6, 100.0, 0.01, 100, 0.008
    sim = (SceneBuilderAPI(dt=dt, steps=1, grid=(8, 8, 2), cell_size=0.004, device="cpu", check_every=1)
           .particles(6000, R_D)
           .scene("cylinder", T_air=T_MELT - 10.0, rain_rate=rate, wind=(wind, 0.0, 0.0), centre=(0.016, 0.016),
                  radius=R, layers=0, time_lapse=k, hold_air=True)
           .stage("film", "lubrication", impingement="flux", diameter=2 * R, T_rain=T_MELT - 10.0)
           .build())
    for _ in range(steps):
        sim.step()
    d = sim.stages[0].diagnostics(sim.state)
    assert d["film_frozen_kg"] == pytest.approx(d["film_impinged_kg"], rel=1e-9)  # dry: all of it froze
    jones = jones_flux(rate, wind) * 2 * R * length * k * dt * steps
    assert ice_mass(sim.state) == pytest.approx(jones, rel=0.10)


@pytest.mark.parametrize("wind", [0.0, 5.0])
def test_wet_growth_on_a_cylinder_is_heat_limited(wind):
    """Freezing rain whose latent heat the air cannot take away (the loss at T_m, q·πD, below L_f·w·D): the film
    wets the whole cylinder and it grows at the heat-limited rate (Jones 1998's wet growth; Makkonen 1984, Cold
    Reg. Sci. Technol. 9:111), the ice mass rate ∫ q dA / L_f + w·2R·c_w·(T_m − T_d)/L_f per unit length over the
    bare cylinder's surface 2πR, q = h_c·(T_m − T_a) + q_e + k_i·(T_m − T_s)/b_0 with h_c from the stage's own
    correlation (``heat_transfer_coefficient``: Churchill–Bernstein and Churchill–Chu) and q_e its Chilton–Colburn
    evaporation; b_0 = 1 m of ice-equivalent substrate resistance (5 cm of wood) keeps the conduction a few per cent.
    12 mm cylinder at −2 °C, 25 mm/h at −2 °C, k = 100: from the step every element is wet, the ice's rate over 50
    steps is within 10 % (measured: +5.4 % in still air, +1.0 % at 5 m/s; the elements' surface is 1.047 × 2πR, the
    union of the particles' balls)."""
    from glaze_core.materials import Materials
    from glaze_ice.common import ice_mass
    from glaze_ice.film.physics import evaporative_loss, heat_transfer_coefficient
    from glaze_ice.rain import jones_flux

    R, rate, k, dt, length, b0 = 0.006, 25.0 / 3.6e6, 100.0, 0.01, 0.008, 1.0
    T_air = T_MELT - 2.0
    sim = (SceneBuilderAPI(dt=dt, steps=1, grid=(8, 8, 2), cell_size=0.004, device="cpu", check_every=1)
           .particles(6000, R_D)
           .scene("cylinder", T_air=T_air, rain_rate=rate, wind=(wind, 0.0, 0.0), centre=(0.016, 0.016),
                  radius=R, layers=0, time_lapse=k, hold_air=True)
           .stage("film", "lubrication", impingement="flux", diameter=2 * R, T_rain=T_air, base_resistance=b0)
           .build())
    st = sim.state
    air = Materials().medium
    h_c = heat_transfer_coefficient(2 * R, wind, T_air, air)
    w = jones_flux(rate, wind)
    q = h_c * (T_MELT - T_air) + evaporative_loss(h_c, T_air, 1.0, air) + K_I / b0 * (T_MELT - T_air)
    assert q * math.pi < L_F * w  # wet: the loss is below the latent heat of what lands
    heat_limited = k * (q * 2 * math.pi * R + w * 2 * R * C_W * (T_MELT - T_air)) * length / L_F  # [kg/s]
    for _ in range(200):
        sim.step()
        if (st.live_particles("particle_film_mass")[st.live_particles("particle_surface_area") > 0] > 0).all():
            break
    else:
        pytest.fail("the film never wetted the whole cylinder")
    start, steps = ice_mass(st), 50
    for _ in range(steps):
        sim.step()
    assert (ice_mass(st) - start) / (steps * dt) == pytest.approx(heat_limited, rel=0.10)
    d = sim.stages[0].diagnostics(st)
    assert d["film_frozen_kg"] < 0.5 * d["film_impinged_kg"]  # most of the water ran off: glaze, not rime


def test_film_ice_fills_the_close_packed_lattice():
    """examples/film/cylinder_glaze.toml for 450 steps (−2 °C, 25 mm/h, 12 mm cylinder, k = 100; a 3 mm deposit):
    the deposit's apparent density over the top (examples/film/deposit.py: ice over the volume between the cylinder
    and the outermost ICE particle, column by column) is ≥ 0.8 g/cm³ counting the ice held below a particle's
    mass on the surface elements, and ≥ 0.65 for the ICE particles alone (the hollow site: 0.58 after 700 steps).
    Measured (CPU, 2026-12-25): 0.834 and 0.680; after 700 steps 0.880 and 0.743
    (docs/results/2026-12-25-film/density.md)."""
    import importlib.util
    from pathlib import Path

    from glaze_core.runner import plan_file, simulation_from_plan

    here = Path(__file__).resolve().parents[1] / "examples" / "film"
    spec = importlib.util.spec_from_file_location("film_deposit", here / "deposit.py")
    deposit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(deposit)
    p = plan_file(here / "cylinder_glaze.toml")
    sim = simulation_from_plan(p)
    sim.run(450, progress=False)
    sp = p.config.scene.params
    mid = 0.5 * sum(sp["z_range"])
    args = (sim.state, sp["centre"], sp["radius"], p.config.particles.radius, (mid - 1e-3, mid + 1e-3))
    assert deposit.apparent_density(*args)["density"] >= 800.0
    assert deposit.apparent_density(*args, stores=False)["density"] >= 650.0
    ph = sim.state.live_particles("particle_phase")
    x = sim.state.live_particles("particle_x")[ph == ICE].astype(np.float64)
    gap = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(x))
    assert gap.min() > 2 * R_D * (1 - 1e-4)  # no two ICE particles overlap


def test_film_with_flip_rain_on_the_branch_keeps_its_mass():
    """examples/film/branch_glaze.toml (the default scene's branch, FLIP rain, a −5 °C storm ×300, the film stage
    and no sticking or freeze stage) for 150 steps: the rain joins the film and freezes, and the water in the
    particles, the film, its ice, the deposits and what left the domain is the rain emitted to 1e-6 (float32
    particle masses; measured after 2000 steps: 1e-7)."""
    import importlib.util
    from pathlib import Path

    from glaze_core.runner import plan_file, simulation_from_plan

    here = Path(__file__).resolve().parents[1] / "examples" / "film"
    spec = importlib.util.spec_from_file_location("film_branch_deposit", here / "branch_deposit.py")
    branch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(branch)
    sim = simulation_from_plan(plan_file(here / "branch_glaze.toml"))
    film = next(s for s in sim.stages if s.key == "film/lubrication")
    sim.run(150, progress=False)  # its ice_ledger observer checks the mass every 50 steps too
    water, rain = branch.water_ledger(sim, film)
    assert water == pytest.approx(rain, rel=1e-6)
    d = film.diagnostics(sim.state)
    assert d["film_joined_kg"] > 0.5 * rain and d["film_frozen_kg"] > 0.5 * d["film_joined_kg"]


@pytest.mark.slow
def test_a_hemmed_in_element_does_not_stall_the_placement():
    """examples/film/cylinder_glaze.toml for 1400 steps (a 6 mm deposit): an element whose particle has no site
    hands its ice on (``mark_siteless``) instead of holding back the elements around it, so no full deposit waits
    without a site and under a fifth of the ice waits below a particle's mass (measured 0; 0.12 of 0.71 g; before:
    998 waits and 0.28 of 0.66 g, up to ten particles' worth on one element). About 35–60 s on the CPU."""
    from pathlib import Path

    from glaze_core.runner import plan_file, simulation_from_plan

    sim = simulation_from_plan(plan_file(Path(__file__).resolve().parents[1] / "examples" / "film"
                                         / "cylinder_glaze.toml"))
    film = sim.stages[0]
    total = water(sim)
    sim.run(1400, progress=False)
    d = film.diagnostics(sim.state)
    assert d["film_deposits_without_site"] == 0.0
    assert d["film_ice_kg"] < 0.2 * d["film_frozen_kg"]
    assert water(sim) == pytest.approx(total + d["film_impinged_kg"], rel=1e-12)
