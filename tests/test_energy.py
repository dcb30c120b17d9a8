"""The energy ledger of the glaze scenes closes: stocks (sensible heat of particles and free
cells, latent heat of the liquid) change by exactly the flows (rain in, removed particles
out, held cells through exchange, conduction and freezing, the surface flux)."""

from __future__ import annotations

import pytest

from glaze_core import SceneBuilderAPI
from glaze_core.phases import WATER


def rain_on_cylinder(device, *, hold_air: bool, freeze: str, latent_heat_to: str, time_lapse: float,
                     steps: int = 300):
    """A 2-D cylinder in rain with every heat path on: exchange, conduction (held walls), freezing."""
    b = (SceneBuilderAPI(dt=0.004, steps=steps, grid=(12, 16, 1), cell_size=0.004, origin=(-0.024, -0.03, 0.0),
                         device=device, seed=0, check_every=100)
         .particles(6000, 1e-3)
         .scene("cylinder", T_air=263.15, T_solid=265.15, T_rain=268.15, rain_rate=5e-5, centre=(0.0, 0.0),
                radius=0.008, hold_air=hold_air, time_lapse=time_lapse)
         .stage("emit", "marshall_palmer", emitter_min=(-0.02, 0.03, 0.0), emitter_max=(0.02, 0.03, 0.004))
         .stage("advect", "ballistic")
         .stage("exchange", "fourier")
         .stage("conduction", "crank_nicolson", walls="held", wall_temperature=263.15)
         .stage("freeze", freeze, latent_heat_to=latent_heat_to, contact_distance=1.5)
         .observer("ice_ledger", every=50))
    sim = b.build()
    sim.run(progress=False)
    return next(o for o in sim.observers if o.name == "ice_ledger").rows


@pytest.mark.parametrize("hold_air,freeze,latent,k", [
    (True, "threshold", "air", 1.0),                  # latent heat into the held air (reservoir)
    (False, "heat_balance", "surface_flux", 2000.0),  # free air, conduction to held walls, heat carried away
])
@pytest.mark.slow
def test_energy_ledger_closes(device, hold_air, freeze, latent, k):
    rows = rain_on_cylinder(device, hold_air=hold_air, freeze=freeze, latent_heat_to=latent, time_lapse=k)
    last = rows[-1]
    assert last["ice_kg"] > 0.1 * last["emitted_kg"]  # freezing happened
    assert last["removed_out_J"] > 0.0  # and water left the domain with its heat
    if hold_air:
        assert last["held_freeze_out_J"] > 0.0 and last["held_exchange_in_J"] != 0.0
    else:
        assert last["surface_out_J"] > 0.0 and last["held_conduction_in_J"] != 0.0
    for r in rows:
        assert abs(r["energy_residual_rel"]) < 2e-5, r
        assert abs(r["residual_kg"]) <= 1e-6 * max(r["emitted_kg"], 1e-12)


def test_energy_ledger_sees_a_missing_heat_path(device):
    """The residual is not zero by construction: heat put into the cells behind the ledger's back shows."""
    b = (SceneBuilderAPI(dt=0.004, steps=20, grid=(12, 16, 1), cell_size=0.004, origin=(-0.024, -0.03, 0.0),
                         device=device, seed=0, check_every=100)
         .particles(6000, 1e-3)
         .scene("cylinder", T_air=263.15, rain_rate=5e-5, centre=(0.0, 0.0), radius=0.008, hold_air=False)
         .stage("emit", "marshall_palmer", emitter_min=(-0.02, 0.03, 0.0), emitter_max=(0.02, 0.03, 0.004))
         .stage("advect", "ballistic")
         .stage("freeze", "threshold")
         .observer("ice_ledger", every=10))
    sim = b.build()
    sim.run(progress=False)
    led = next(o for o in sim.observers if o.name == "ice_ledger")
    T = sim.state.cell_T.numpy()
    T[0, 0, 0] += 1.0  # 1 K in one free cell
    sim.state.cell_T.assign(T)
    led.on_step(sim, 21)
    C = sim.stages[0].ctx.materials.medium.volumetric_heat_capacity * 0.004**3
    assert led.rows[-1]["energy_residual_J"] == pytest.approx(C, rel=1e-3)


def test_cold_ice_warms_before_it_melts(device):
    """Ice at -5 degC in +2 degC air takes up heat, warms to T_m, then melts: the ledger closes
    (melting that skipped the warming would create m·c_ice·5 K per particle, 3 % of m·L_f)."""
    c, r = 0.008, 5e-4
    b = (SceneBuilderAPI(dt=0.002, steps=3000, grid=(4, 4, 4), cell_size=0.004, device=device, seed=0,
                         check_every=1000)
         .particles(3, r)
         .scene("placed", positions=[(c, c, c), (c, c + 2 * r, c), (c + 2 * r, c, c)],
                phases=["solid", "ice", "ice"], temperatures=[268.15, 268.15, 268.15], T_air=275.15,
                time_lapse=1000.0)
         .stage("freeze", "heat_balance", preset="physical")
         .observer("ice_ledger", every=500))
    sim = b.build()
    sim.run(progress=False)
    rows = next(o for o in sim.observers if o.name == "ice_ledger").rows
    assert (sim.state.live_particles("particle_phase")[1:] == WATER).all()  # both melted
    assert rows[-1]["latent_absorbed_J"] > 0.0
    for row in rows:
        assert abs(row["energy_residual_rel"]) < 1e-4, row
