"""The skin's lateral conduction of ``freeze/heat_balance`` (``balance = "surface"``, ``skin_conduction``) against
exact answers: on a row of touching ice particles the store diffuses as the heat equation with the time-lapsed
diffusivity k·α_ice (the variance of a point release grows as 2·k·α·t, exactly for the explicit lattice scheme
until it reaches the row's ends), the heat is conserved, and two touching particles of different materials come
to one skin temperature θ = S/(k·m·c). The air is held at T_m with no vapour flux, so the dry patches lose no
heat of their own and only the conduction moves the store.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import SceneBuilderAPI

R_D = 5e-4
K = 300.0  # time-lapse
DT = 0.004
N = 41  # particles in the row


def row_scene(device, phases, skin_conduction=True):
    s = 2 * R_D
    pos = [(0.004 + i * s, 0.012, 0.012) for i in range(len(phases))]
    return (SceneBuilderAPI(dt=DT, steps=1, grid=(16, 6, 6), cell_size=0.004, device=device)
            .particles(len(pos), R_D)
            .scene("placed", T_air=273.15, positions=pos, phases=phases, hold_air=True, time_lapse=K)
            .stage("freeze", "heat_balance", preset="physical", balance="surface", delta_rho_v=0.0,
                   skin_conduction=skin_conduction)
            .build())


def test_store_diffuses_as_the_heat_equation(device):
    sim = row_scene(device, ["ice"] * N)
    sim.step()  # the patches
    st = sim.state
    m = st.particle_mass.numpy()[:N].astype(np.float64)
    assert np.allclose(m, 917.0 * 4.0 / 3.0 * math.pi * R_D**3, rtol=1e-6)  # ρV_0: the lattice's exact diffusivity
    s0 = np.zeros(st.capacity, dtype=np.float32)
    s0[N // 2] = 1.0  # 1 J of cold at the middle
    st.particle_surface_heat.assign(s0)
    steps = 6  # σ = √(2·k·α·t) ≈ 4 mm: the row's ends (20 mm) stay ~5σ away
    for _ in range(steps):
        sim.step()
    s = st.particle_surface_heat.numpy()[:N].astype(np.float64)
    x = st.particle_x.numpy()[:N, 0].astype(np.float64)
    x = x - x[N // 2]
    D = K * 2.22 / (917.0 * 2050.0)  # k·α_ice [m²/s]
    assert s.sum() == pytest.approx(1.0, rel=1e-5)  # conserved
    assert s[[0, -1]].max() < 1e-5  # the ends not reached: an infinite row
    assert np.sum(s * x**2) == pytest.approx(2.0 * D * steps * DT, rel=1e-3)
    assert np.all(s >= 0.0) and s[N // 2] == s.max()  # monotone: no oscillation


def test_store_stays_put_without_conduction(device):
    sim = row_scene(device, ["ice"] * 5, skin_conduction=False)
    sim.step()
    s0 = np.zeros(sim.state.capacity, dtype=np.float32)
    s0[2] = 1.0
    sim.state.particle_surface_heat.assign(s0)
    for _ in range(5):
        sim.step()
    assert np.array_equal(sim.state.particle_surface_heat.numpy(), s0)


def test_touching_ice_and_branch_reach_one_skin_temperature(device):
    sim = row_scene(device, ["ice", "solid"])
    sim.step()
    st = sim.state
    s0 = np.zeros(st.capacity, dtype=np.float32)
    s0[0] = 2.0
    st.particle_surface_heat.assign(s0)
    for _ in range(400):
        sim.step()
    s = st.particle_surface_heat.numpy()[:2].astype(np.float64)
    m = st.particle_mass.numpy()[:2].astype(np.float64)
    theta = s / (K * m * np.array([2050.0, 2000.0]))  # ice, solid (default materials) [K]
    assert s.sum() == pytest.approx(2.0, rel=1e-5)
    assert theta[0] == pytest.approx(theta[1], rel=1e-3)


def test_covered_top_freezes_the_whole_slabs_heat_loss(device):
    """``test_surface_balance``'s two-layer slab under a still two-layer film on its top, with the skin conducting:
    the dry underside's and rim's cold reaches the film within a few substeps (k·α_ice at k = 1000 crosses the 6 mm
    slab in ~0.03 s), so the ice follows the heat-limited k·q·A·t/L_f of the *whole* slab's surface (A: every
    patch; twice the top's), within one layer of particles; without conduction only the top's loss freezes."""
    from .test_surface_balance import K as K_SLAB, L_F, M, Q, SIDE, film_scene, run_film

    sim = film_scene(device, "surface", skin_conduction=True)
    sim.step()
    a_all = float(sim.state.particle_surface_area.numpy()[:].astype(np.float64).sum())
    a_top = float(sim.state.particle_surface_area.numpy()[:SIDE * SIDE].astype(np.float64).sum())
    assert a_all > 1.5 * a_top  # underside and rim: 1.98 times the top
    film = 2 * SIDE * SIDE * M
    dt = sim.config.simulation.dt
    steps = int(math.ceil(film * L_F / (K_SLAB * Q * a_all) / dt)) + 4
    t = dt * np.arange(1, steps + 1)
    expected = np.minimum(K_SLAB * Q * a_all * t / L_F, film)
    for conduct in (True, False):
        sim = film_scene(device, "surface", skin_conduction=conduct)
        ice, held, given = run_film(sim, 0.0, 10**9, steps)
        assert np.allclose(ice * L_F + held, given[:, 1], rtol=1e-5)  # the surface's heat: frozen or held
        within = np.abs(ice - expected) <= SIDE * SIDE * M * 1.0001
        assert within.all() == conduct, (conduct, ice / film, expected / film)
    assert ice[-1] < 0.75 * film  # without conduction: the top's loss alone, not all of the film yet


def test_a_particle_with_too_many_neighbours_conducts_to_none(device):
    """18 ice particles on a sphere of radius r_d (overlapping: every pair closer than 1.2·2r_d, each with more than
    MAX_LINKS skin neighbours): none conducts, the overflow is counted, the heat stays where it is (conserved)."""
    from glaze_ice.freeze.surface import MAX_LINKS

    k = np.arange(18) + 0.5
    z = 1.0 - 2.0 * k / 18
    r = np.sqrt(1.0 - z * z)
    th = k * math.pi * (3.0 - math.sqrt(5.0))
    c = np.array([0.012, 0.012, 0.012])
    pos = [tuple(c + R_D * np.array(p)) for p in np.stack([r * np.cos(th), r * np.sin(th), z], axis=1)]
    sim = (SceneBuilderAPI(dt=DT, steps=1, grid=(6, 6, 6), cell_size=0.004, device=device)
           .particles(len(pos), R_D)
           .scene("placed", T_air=273.15, positions=pos, phases=["ice"] * len(pos), hold_air=True, time_lapse=K)
           .stage("freeze", "heat_balance", preset="physical", balance="surface", delta_rho_v=0.0)
           .build())
    sim.step()
    assert np.all(sim.state.particle_surface_area.numpy()[:18] > 0.0)  # all of them skin
    assert 17 > MAX_LINKS
    s0 = np.zeros(sim.state.capacity, dtype=np.float32)
    s0[0] = 1.0
    sim.state.particle_surface_heat.assign(s0)
    sim.step()
    assert np.array_equal(sim.state.particle_surface_heat.numpy(), s0)
    assert sim.stages[0].diagnostics(sim.state)["skin_link_overflows"] >= 18
