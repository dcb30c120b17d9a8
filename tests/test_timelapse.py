"""The storm time-lapse (scene ``time_lapse`` k) keeps Makkonen's freezing fraction
n = −(Qs+Qi)/(L_f·w): the rain flux and every heat flux are compressed together."""

from __future__ import annotations

import math

import pytest

from glaze_core import ConfigError, SceneBuilderAPI
from glaze_core.phases import ICE
from glaze_ice.common import L_FUSION
from glaze_ice.rain import MM_PER_H
from glaze_ice.timelapse import freezing_fraction

R_D = 5e-4
PHYSICAL = dict(h_a=5.69, L_e=2.498e6, h_v=4.9e-3, delta_rho_v=1.61e-3, L_f=L_FUSION)


def wet_cylinder(device, k: float, *, T_air=268.15, rain_rate=25 * MM_PER_H, steps=150, dt=0.01, conduction=True):
    """Rain on a cylinder in free air with exchange, conduction and heat-balance freezing (physical)."""
    b = (SceneBuilderAPI(dt=dt, steps=steps, grid=(10, 12, 4), cell_size=0.004, origin=(-0.02, -0.016, 0.0),
                         device=device, seed=0, check_every=steps)
         .particles(20000, R_D)
         .scene("cylinder", T_air=T_air, rain_rate=rain_rate, centre=(0.0, 0.0), radius=0.006, layers=1,
                hold_air=False, time_lapse=k)
         .stage("emit", "marshall_palmer", emitter_min=(-0.018, 0.03, 0.0), emitter_max=(0.018, 0.03, 0.016))
         .stage("advect", "ballistic", on_contact="stop")
         .stage("exchange", "fourier"))
    if conduction:
        b = b.stage("conduction", "crank_nicolson")
    b = b.stage("freeze", "heat_balance", preset="physical", latent_heat_to="surface_flux")
    sim = b.build()
    return sim, sim.run(progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("k,steps,dt", [(1.0, 600, 0.05), (30.0, 150, 0.01), (1000.0, 150, 0.01)])
def test_simulated_freezing_fraction_is_the_storms(device, k, steps, dt):
    """n measured from the run — heat the attached water lost per second and area over L_f × the
    water flux the emitter delivered per second and area — equals the storm's n at every k
    (k = 1 runs 30 s so that ~100 drops fall: the emitted mass is exact to a few drops)."""
    sim, s = wet_cylinder(device, k, steps=steps, dt=dt)
    emit, freeze = sim.stages[0], sim.stages[-1]
    t = s["emit/marshall_palmer.emitted_mass_kg"]
    flux = t / (emit.area * steps * dt)  # kg m^-2 s^-1 delivered, simulated time
    L = freeze.ledger.numpy()
    assert L[6] > 0  # water was attached
    q = L[7] / L[6]  # mean heat loss of attached water -(Qs+Qi) [W/m^2], simulated time
    n_sim = q / (L_FUSION * flux)
    n_storm = freezing_fraction(268.15, 25 * MM_PER_H, 0.0, **PHYSICAL)
    assert n_storm == pytest.approx(0.065, abs=0.002)  # at -5 degC, 25 mm/h, still air: wet growth
    assert n_sim == pytest.approx(n_storm, rel=0.03)  # emitted mass within a few drops of R·A·t
    assert s["freeze/heat_balance.freezing_fraction"] == pytest.approx(n_storm, rel=0.03)


def test_thermal_times_are_compressed_by_k(device):
    """An attached drop freezes after H_f/(k·|Qs+Qi|): 1/k of the storm's attached time."""
    c = 0.008
    steps = {}
    for k in (1000.0, 4000.0):
        b = (SceneBuilderAPI(dt=0.01, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device, seed=0,
                             check_every=1)
             .particles(2, R_D)
             .scene("placed", T_air=268.15, positions=[(c, c, c), (c, c + 2 * R_D, c)],
                    phases=["solid", "supercooled"], time_lapse=k)
             .stage("freeze", "heat_balance", preset="physical"))
        sim = b.build()
        n = 0
        while sim.state.live_particles("particle_phase")[1] != ICE and n < 10000:
            sim.step()
            n += 1
        steps[k] = n
    q = math.pi * 5.69 * 5.0 + math.pi * 2.498e6 * 4.9e-3 * 1.61e-3  # storm -(Qs+Qi) at -5 degC [W/m^2]
    H_f = 999.8 * 4 / 3 * math.pi * R_D**3 * L_FUSION / (4 * math.pi * R_D**2)  # physical H_f
    for k, n in steps.items():  # the first substep at which k·q·n·dt ≥ H_f (37 and 10 substeps)
        assert n == math.ceil(H_f / (k * q * 0.01) - 1e-9)


def test_exchange_and_conduction_run_k_times_faster(device):
    """exchange/fourier conductance and the conduction diffusivity are k times the physical ones."""
    def stages(k):
        sim = (SceneBuilderAPI(dt=0.01, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device)
               .particles(2, R_D)
               .scene("placed", T_air=268.15, positions=[(0.008, 0.008, 0.008)], phases=["water"], hold_air=False,
                      time_lapse=k)
               .stage("exchange", "fourier").stage("conduction", "crank_nicolson").build())
        return sim.stages
    (ex1, co1), (ex2, co2) = stages(1.0), stages(50.0)
    assert ex2.g.numpy() == pytest.approx(50.0 * ex1.g.numpy(), rel=1e-6)
    assert co2.diffusivity == pytest.approx(50.0 * co1.diffusivity, rel=1e-12)


def test_rain_only_compression_is_refused():
    """The emitter no longer densifies the rain on its own (that changed n): the old parameter is named."""
    with pytest.raises(ConfigError, match="time_lapse"):
        (SceneBuilderAPI(dt=0.01, steps=1, grid=(4, 4, 4), cell_size=0.004, device="cpu")
         .particles(100, R_D).scene("rain_box").stage("emit", "marshall_palmer", time_lapse=8.0).build())
    with pytest.raises(ConfigError, match="time_lapse"):
        (SceneBuilderAPI(dt=0.01, steps=1, grid=(4, 4, 4), cell_size=0.004, device="cpu")
         .particles(100, R_D).scene("rain_box", time_lapse=0.5).build())
