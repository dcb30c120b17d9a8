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
from glaze_core.phases import ICE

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
            .scene("placed", T_air=film.pop("T_air", 273.15), positions=pos, phases=phases, hold_air=True)
            .stage("film", "lubrication", **film)
            .build())


@pytest.mark.parametrize("theta, h", [(30, 2e-5), (30, 3e-4), (60, 1e-4), (90, 2e-5), (90, 3e-4)])
def test_film_on_an_incline_has_nusselts_thickness(theta, h):
    s = math.sin(math.radians(theta))
    q = 9.81 * s * h**3 / (3.0 * NU)  # the feed [m²/s] that makes Nusselt's h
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
    got = m[rows, NT // 2] / (RHO_W * a[rows, NT // 2])
    assert np.allclose(got, h, rtol=0.05), got / h
    assert np.allclose(u[rows, NT // 2], q / h, rtol=0.10), u[rows, NT // 2] / (q / h)  # ū = q/h, ∝ h²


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


def test_film_step_is_capturable(monkeypatch):
    """The film stage's step (geometry, landing, flow, balance, new particles) is Warp launches only."""
    sim = rain_on_a_cold_plate("cpu", 0)
    sim.step()
    guarded_substep(sim, monkeypatch)
