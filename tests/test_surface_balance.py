"""The surface heat balance of ``freeze/heat_balance`` (``balance = "surface"``) on a flat patch with an exact answer.

A flat, square slab of SOLID particles (two layers, spacing 2r_d) is covered by a film of two liquid layers that
slides along the slab (periodic in x) and turns over (the layers swap every few substeps, as particles of a
flowing film come and go at the wall). The surface loses q = h_a·(T_m − T_air) + L_e·h_v·Δρ_v per unit
area (eqs. 10–11 per unit surface, Makkonen 2000: wet growth freezes at the surface's heat loss over L_f),
so the ice after time t is the heat-limited k·q·A·t/L_f with A the wetted patches' area (the top layer's), within
one layer of particles (each particle freezes whole), whatever the slide speed; the paper's particle balance,
which restarts a particle's integral when it leaves the contact distance, freezes nothing of the same film.
The skin's lateral conduction is off here, so every patch's heat is its own (``test_skin_conduction.py`` tests it).
The patches themselves are checked against exact areas: a flat slab's interior patch is (2r_d)², and the
patches of a bare cylinder of fixed particles add up to its surface 2π(R + r_d)·L.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import SceneBuilderAPI
from glaze_core.phases import ICE, WATER

from .test_capture_contract import guarded_substep

R_D = 5e-4
SIDE = 6  # particles along each side of the patch
K = 1000.0  # time-lapse: the surface fluxes run K times faster
T_AIR = 268.15
Q = 5.69 * 5.0 + 2.498e6 * 4.9e-3 * 1.61e-3  # physical preset, heat loss per unit surface at -5 °C [W/m²]
M = 999.8 * 4.0 / 3.0 * math.pi * R_D**3  # a liquid particle's mass [kg]
L_F = 333.4e3
DT = 0.02


def film_scene(device, balance, skin_conduction=False, growth="whole"):
    s = 2 * R_D
    x0, y0 = 0.004, 0.004
    grid = [(x0 + i * s, y0, x0 + j * s) for i in range(SIDE) for j in range(SIDE)]
    below = [(x, y - s, z) for x, y, z in grid]  # a second solid layer: the top layer's patches face up
    pos = grid + [(x, y + s, z) for x, y, z in grid] + [(x, y + 2 * s, z) for x, y, z in grid] + below
    phases = ["solid"] * len(grid) + ["supercooled"] * (2 * len(grid)) + ["solid"] * len(below)
    return (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device, check_every=1)
            .particles(len(pos), R_D)
            .scene("placed", T_air=T_AIR, positions=pos, phases=phases, hold_air=True, time_lapse=K)
            .stage("freeze", "heat_balance", preset="physical", balance=balance, latent_heat_to="surface_flux",
                   skin_conduction=skin_conduction,  # off: each patch's own heat, the exact answers below
                   **({"growth": growth} if balance == "surface" else {}))
            .build())


def run_film(sim, speed, swap_every, steps):
    """Slide the liquid along x at ``speed`` [m/s] (wrapped over the patch) and swap the two liquid layers every
    ``swap_every`` substeps while both are liquid (host-side moves between steps: the test's film). Returns the
    ice mass [kg], the surface heat not yet spent [J] (held by the liquid, its integral × 4πr_d², and by the
    surface) and the surface heat given so far (the stage's ledger) [J] after each step."""
    n = SIDE * SIDE
    s = 2 * R_D
    lo, period = 0.004 - R_D, SIDE * s
    ice, held, given = [], [], []
    area = 4.0 * math.pi * R_D**2
    for k in range(steps):
        sim.step()
        ph = sim.state.particle_phase.numpy()
        x = sim.state.particle_x.numpy()
        film = slice(n, 3 * n)
        liquid = ph[film] <= WATER
        x[film, 0] = np.where(liquid, lo + np.mod(x[film, 0] + speed * DT - lo, period), x[film, 0])
        if (k + 1) % swap_every == 0 and liquid.all():
            x[n:2 * n, 1], x[2 * n:3 * n, 1] = x[2 * n:3 * n, 1].copy(), x[n:2 * n, 1].copy()
        sim.state.particle_x.assign(x)
        ice.append(float(sim.state.particle_mass.numpy()[ph == ICE].sum()))
        h = float(sim.state.particle_cooling.numpy().astype(np.float64)[film][liquid].sum() * area)
        if "particle_surface_heat" in sim.state.fields:
            h += float(sim.state.particle_surface_heat.numpy().astype(np.float64)[ph >= ICE].sum())
        held.append(h)
        ledger = sim.stages[0].ledger.numpy()
        given.append((float(ledger[9]), float(ledger[9] + ledger[11])))  # (to the liquid, + stored by dry patches)
    return np.array(ice), np.array(held), np.array(given)


def top_patches(sim):
    """The patch areas of the slab's top layer, the one the film wets [m²] (after the first substep)."""
    return sim.state.particle_surface_area.numpy()[:SIDE * SIDE].astype(np.float64)


def test_flat_patches_tile_the_plane(device):
    """A flat slab's interior patch is its lattice cell (2r_d)² (the projected caps tile the plane); the patches of
    the layer below, buried but for the slab's underside and rim, are the underside's."""
    sim = film_scene(device, "surface")
    sim.step()
    a = top_patches(sim).reshape(SIDE, SIDE)
    assert np.allclose(a[1:-1, 1:-1], (2 * R_D) ** 2, rtol=0.02)
    assert np.all(a[[0, -1], :] > a[1:-1, 1:-1].mean()) and np.all(a[:, [0, -1]] > a[1:-1, 1:-1].mean())  # rim


def test_cylinder_patches_add_up_to_its_surface(device):
    """The patches of a bare cylinder of fixed particles (R = 6 mm sampled at R − r_d, filled, 20 mm between the
    domain's closed ends) add up to the surface a touching liquid particle's centre lies on, 2π(R + r_d)·L, within
    4 % (measured −3.3 %: the tangent-plane projection of a curved cap), and the buried particles have none."""
    R, L, h = 0.006, 0.02, 4e-3
    nx, nz = int(math.ceil(2 * (R + 3 * h) / h)), int(round(L / h))
    sim = (SceneBuilderAPI(dt=DT, steps=1, grid=(nx, nx, nz), cell_size=h, origin=(-0.5 * nx * h, -0.5 * nx * h, 0.0),
                           device=device)
           .particles(3000, R_D)
           .scene("cylinder", T_air=T_AIR, centre=(0.0, 0.0), radius=R, layers=0)
           .stage("freeze", "heat_balance", preset="physical", balance="surface")
           .build())
    sim.step()
    a = sim.state.live_particles("particle_surface_area").astype(np.float64)
    x = sim.state.live_particles("particle_x").astype(np.float64)
    assert a.sum() == pytest.approx(2 * math.pi * (R + R_D) * L, rel=0.04)
    assert np.all(a[np.hypot(x[:, 0], x[:, 1]) < R - 2 * R_D] == 0.0)


@pytest.mark.parametrize("speed", [0.0, 0.013, 0.075])  # 0, 0.26 and 1.5 mm per substep on a 6 mm wrap
def test_film_freezes_at_the_heat_limited_rate(device, speed):
    sim = film_scene(device, "surface")
    sim.step()
    patches = top_patches(sim)
    area = float(patches.sum())
    sim = film_scene(device, "surface")
    t_last = 2 * M * L_F / (K * Q * patches.min())  # the column over the smallest patch, if its heat stays in it
    steps = int(math.ceil(t_last / DT)) + 6
    ice, held, given = run_film(sim, speed, 3, steps)
    given, lost = given[:, 0], given[:, 1]
    t = DT * np.arange(1, steps + 1)
    # what the surface lost is in the ice or not yet spent, at every substep; until the first freeze the covered
    # patches gave k·q·A·t (the slab's dry underside stores its own loss)
    assert np.allclose(ice * L_F + held, lost, rtol=1e-5)
    covered = ice == 0.0
    assert np.allclose(given[covered], K * Q * area * t[covered], rtol=1e-5)
    heat_limited = np.minimum(K * Q * area * t / L_F, 2 * SIDE * SIDE * M)
    assert np.all(np.abs(ice - heat_limited) <= SIDE * SIDE * M * 1.0001)  # within one layer (whole particles)
    assert ice[-1] == pytest.approx(2 * SIDE * SIDE * M, rel=1e-6)  # all of it, by t_last + a few substeps
    d = sim.stages[0].diagnostics(sim.state)
    # the ledger of the surface's heat: spent by freezing, or still held; none carried off
    assert d["surface_heat_frozen_J"] == pytest.approx(2 * SIDE * SIDE * M * L_F, rel=1e-6)
    assert d["surface_heat_held_by_liquid_J"] == 0.0
    assert abs(d["surface_heat_carried_off_J"]) < 1e-5 * d["surface_heat_given_J"]


def test_particle_balance_restarts_in_a_turning_film(device):
    """The paper's rule on the same film: every particle leaves the contact distance before its integral reaches
    H_f, which then restarts, so nothing freezes (the FLIP film's shortfall: docs/results/2026-12-24-wet-growth-cylinder-cpu/)."""
    sim = film_scene(device, "particle")
    area = SIDE * SIDE * (2 * R_D) ** 2  # the film's top face
    t_all = 2 * SIDE * SIDE * M * L_F / (K * Q * area)
    ice, _, _ = run_film(sim, 0.013, 3, int(math.ceil(t_all / DT)) + 6)
    assert ice[-1] == 0.0


def test_surface_balance_step_is_capturable(monkeypatch):
    """The surface balance's step is launches only (the capture contract's guard; its scenes run the default)."""
    sim = film_scene("cpu", "surface")
    sim.step()
    guarded_substep(sim, monkeypatch)


@pytest.mark.slow
def test_energy_ledger_closes_with_the_surface_balance(device, monkeypatch):
    """The energy tests' rain on a cylinder (free air, conduction, k = 2000) with ``balance = "surface"``: the
    ledger closes as with the particle rule, and water froze (a few particles: at the heat-limited rate a
    patch needs ~2 s of this 1.2 s run to freeze its 1 mm particle)."""
    from . import test_energy

    stage = SceneBuilderAPI.stage

    def with_surface_balance(self, slot, impl, **params):
        if slot == "freeze":
            params["balance"] = "surface"
        return stage(self, slot, impl, **params)

    monkeypatch.setattr(SceneBuilderAPI, "stage", with_surface_balance)
    rows = test_energy.rain_on_cylinder(device, hold_air=False, freeze="heat_balance", latent_heat_to="surface_flux",
                                        time_lapse=2000.0)
    assert rows[-1]["ice_kg"] > 0.0 and rows[-1]["surface_out_J"] > 0.0
    for r in rows:
        assert abs(r["energy_residual_rel"]) < 2e-5, r
        assert abs(r["residual_kg"]) <= 1e-6 * max(r["emitted_kg"], 1e-12)


def run_intermittent(sim, wet_every, steps):
    """The film of ``film_scene`` held still but lifted 6 mm off the slab except one substep in ``wet_every`` (a
    film that comes and goes, as the FLIP film's rivulets do); frozen particles stay. Returns the ice mass [kg]
    after each step."""
    n = SIDE * SIDE
    home = sim.state.particle_x.numpy()[n:3 * n].copy()
    ice = []
    for k in range(steps):
        x = sim.state.particle_x.numpy()
        ph = sim.state.particle_phase.numpy()
        liquid = ph[n:3 * n] <= WATER
        lift = 0.0 if k % wet_every == 0 else 0.006
        x[n:3 * n, 1] = np.where(liquid, home[:, 1] + lift, x[n:3 * n, 1])
        sim.state.particle_x.assign(x)
        sim.step()
        ice.append(float(sim.state.particle_mass.numpy()[ph == ICE].sum()))
    return np.array(ice)


def test_intermittent_film_freezes_at_the_heat_limited_rate(device):
    """A film that covers the slab one substep in four: the patches go on losing heat while dry, into the cold of
    their skin, and give it to the water when it returns, so the ice follows the heat-limited k·q·A·t/L_f (within
    one layer) as under a film that stays, not a quarter of it."""
    sim = film_scene(device, "surface")
    sim.step()
    patches = top_patches(sim)
    sim = film_scene(device, "surface")
    t_last = 2 * M * L_F / (K * Q * patches.min())
    steps = int(math.ceil(t_last / DT)) + 8
    ice = run_intermittent(sim, 4, steps)
    heat_limited = np.minimum(K * Q * patches.sum() * DT * np.arange(1, steps + 1) / L_F, 2 * SIDE * SIDE * M)
    assert np.all(np.abs(ice - heat_limited) <= SIDE * SIDE * M * 1.0001)
    assert ice[-1] == pytest.approx(2 * SIDE * SIDE * M, rel=1e-6)


@pytest.mark.slow
def test_dry_patch_stores_the_cold_its_skin_holds(device):
    """One SOLID particle in held air at −5 °C, never wet: its store grows at k·q·A (A = πρ², an isolated ball's
    cap projected) and stops at k·m·c_solid·(T_m − T_air), what its skin can hold (k: the time-lapse)."""
    m_solid = 700.0 * 4.0 / 3.0 * math.pi * R_D**3
    cap = K * m_solid * 2000.0 * 5.0  # default solid material: 700 kg/m³, 2000 J/(kg K)
    rate = K * Q * math.pi * (2 * R_D) ** 2
    sim = (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device)
           .particles(4, R_D)
           .scene("placed", T_air=T_AIR, positions=[(0.008, 0.008, 0.008)], phases=["solid"], hold_air=True,
                  time_lapse=K)
           .stage("freeze", "heat_balance", preset="physical", balance="surface")
           .build())
    store = []
    for _ in range(int(1.5 * cap / rate / DT)):
        sim.step()
        store.append(float(sim.state.particle_surface_heat.numpy()[0]))
    a = float(sim.state.particle_surface_area.numpy()[0])
    assert a == pytest.approx(math.pi * (2 * R_D) ** 2, rel=0.02)
    early = int(0.5 * cap / rate / DT)
    assert store[early - 1] == pytest.approx(K * Q * a * early * DT, rel=1e-4)
    assert store[-1] == pytest.approx(cap, rel=1e-5)
