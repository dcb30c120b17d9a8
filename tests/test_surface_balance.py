"""The surface heat balance of ``freeze/heat_balance`` (``balance = "surface"``) on a flat patch with an exact answer.

A flat, square patch of N SOLID particles (spacing 2r_d) is covered by a film of two liquid layers that
slides along the patch (periodic in x) and turns over (the layers swap every few substeps, as particles of a
flowing film come and go at the wall). The surface loses q = h_a·(T_m − T_air) + L_e·h_v·Δρ_v per unit
area (eqs. 10–11 per unit surface, Makkonen 2000: wet growth freezes at the surface's heat loss over L_f),
so the ice after time t is the heat-limited k·q·A·t/L_f with A = N·(2r_d)², within one layer of particles
(each particle freezes whole), whatever the slide speed; the paper's particle balance, which restarts a
particle's integral when it leaves the contact distance, freezes nothing of the same film.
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


def film_scene(device, balance):
    s = 2 * R_D
    x0, y0 = 0.004, 0.004
    grid = [(x0 + i * s, y0, x0 + j * s) for i in range(SIDE) for j in range(SIDE)]
    pos = grid + [(x, y + s, z) for x, y, z in grid] + [(x, y + 2 * s, z) for x, y, z in grid]
    phases = ["solid"] * len(grid) + ["supercooled"] * (2 * len(grid))
    return (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device, check_every=1)
            .particles(len(pos), R_D)
            .scene("placed", T_air=T_AIR, positions=pos, phases=phases, hold_air=True, time_lapse=K)
            .stage("freeze", "heat_balance", preset="physical", balance=balance, latent_heat_to="surface_flux")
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
        liquid = ph[n:] <= 1
        x[n:, 0] = np.where(liquid, lo + np.mod(x[n:, 0] + speed * DT - lo, period), x[n:, 0])
        if (k + 1) % swap_every == 0 and liquid.all():
            x[n:2 * n, 1], x[2 * n:, 1] = x[2 * n:, 1].copy(), x[n:2 * n, 1].copy()
        sim.state.particle_x.assign(x)
        ice.append(float(sim.state.particle_mass.numpy()[ph == ICE].sum()))
        h = float(sim.state.particle_cooling.numpy().astype(np.float64)[n:][ph[n:] <= WATER].sum() * area)
        if "particle_surface_heat" in sim.state.fields:
            h += float(sim.state.particle_surface_heat.numpy().astype(np.float64)[ph >= ICE].sum())
        held.append(h)
        given.append(float(sim.stages[0].ledger.numpy()[9]))
    return np.array(ice), np.array(held), np.array(given)


@pytest.mark.parametrize("speed", [0.0, 0.013, 0.29])
def test_film_freezes_at_the_heat_limited_rate(device, speed):
    sim = film_scene(device, "surface")
    area = SIDE * SIDE * (2 * R_D) ** 2
    t_all = 2 * SIDE * SIDE * M * L_F / (K * Q * area)  # both layers frozen by the heat-limited rate [s]
    steps = int(math.ceil(t_all / DT)) + 6
    ice, held, given = run_film(sim, speed, 3, steps)
    t = DT * np.arange(1, steps + 1)
    # what the surface lost is in the ice or not yet spent, at every substep; until the first freeze it is k·q·A·t
    assert np.allclose(ice * L_F + held, given, rtol=1e-5)
    covered = ice == 0.0
    assert np.allclose(given[covered], K * Q * area * t[covered], rtol=1e-5)
    heat_limited = np.minimum(K * Q * area * t / L_F, 2 * SIDE * SIDE * M)
    assert np.all(np.abs(ice - heat_limited) <= SIDE * SIDE * M * 1.0001)  # within one layer (whole particles)
    assert ice[-1] == pytest.approx(2 * SIDE * SIDE * M, rel=1e-6)  # all of it, by t_all + a few substeps
    d = sim.stages[0].diagnostics(sim.state)
    # the ledger of the surface's heat: spent by freezing, or still held; none carried off
    assert d["surface_heat_frozen_J"] == pytest.approx(2 * SIDE * SIDE * M * L_F, rel=1e-6)
    assert d["surface_heat_held_by_liquid_J"] == 0.0
    assert abs(d["surface_heat_carried_off_J"]) < 1e-5 * d["surface_heat_given_J"]


def test_particle_balance_restarts_in_a_turning_film(device):
    """The paper's rule on the same film: every particle leaves the contact distance before its integral reaches
    H_f, which then restarts, so nothing freezes (the FLIP film's shortfall in docs/ice.md, Wet growth)."""
    sim = film_scene(device, "particle")
    area = SIDE * SIDE * (2 * R_D) ** 2
    t_all = 2 * SIDE * SIDE * M * L_F / (K * Q * area)
    ice, _, _ = run_film(sim, 0.013, 3, int(math.ceil(t_all / DT)) + 6)
    assert ice[-1] == 0.0


def test_surface_balance_step_is_capturable(monkeypatch):
    """The surface balance's step is launches only (the capture contract's guard; its scenes run the default)."""
    sim = film_scene("cpu", "surface")
    sim.step()
    guarded_substep(sim, monkeypatch)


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
