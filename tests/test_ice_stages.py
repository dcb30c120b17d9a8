"""glaze_ice stages on hand-placed particles, on every device: emission, freezing, melting, sticking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import ConfigError, SceneBuilderAPI, SimulationError
from glaze_core.phases import ICE, SUPERCOOLED, WATER
from glaze_ice.rain import MM_PER_H, FluxDistribution, atlas_speed, marshall_palmer_slope

R25 = 25 * MM_PER_H
R_D = 5e-4


def box(device, *, dt=0.01, steps=1, shape=(8, 8, 8), h=0.01, capacity=200000, seed=0, origin=(0.0, 0.0, 0.0)):
    return (SceneBuilderAPI(dt=dt, steps=steps, grid=shape, cell_size=h, device=device, seed=seed, origin=origin,
                            check_every=1)
            .particles(capacity, R_D))


def test_emitted_mass_follows_rain_rate(device):
    """Mass put in the store = ρ·R·A·t within a few drop masses; drops are flux-weighted."""
    sim = (box(device, dt=0.01, steps=300).scene("rain_box", rain_rate=4 * R25)
           .stage("emit", "marshall_palmer").build())
    summary = sim.run(progress=False)
    em = sim.stages[0]
    target = 999.8 * 4 * R25 * 0.08 * 0.08 * 3.0  # materials.liquid.density = 999.8
    emitted = float(sim.state.rain_mass_emitted.numpy()[0])
    assert summary["emit/marshall_palmer.target_mass_kg"] == pytest.approx(target, rel=1e-9)
    assert abs(emitted - target) < 10 * em.mean_mass
    m = sim.state.live_particles("particle_mass")
    assert float(m.sum()) == pytest.approx(emitted, rel=1e-5)
    # mean drop mass of the flux distribution N(D)v(D), not of N(D): N(D) alone gives a 3x lighter mean
    drops = summary["emit/marshall_palmer.drops"]
    assert emitted / drops == pytest.approx(em.mean_mass, rel=0.12)
    D = np.linspace(2e-4, 6e-3, 4000)
    n_only = np.trapezoid(np.exp(-em.slope * D) * D**3, D) / np.trapezoid(np.exp(-em.slope * D), D)
    assert em.mean_mass > 2.0 * 1000 * math.pi / 6 * n_only
    # single-particle drops fall at the Atlas speed of their diameter
    v = sim.state.live_particles("particle_v")
    single = m < 0.5 * 999.8 * 4 / 3 * math.pi * R_D**3 * 1.5
    D_single = np.cbrt(6 * m[single] / (999.8 * math.pi))
    assert np.allclose(-v[single, 1], atlas_speed(D_single), rtol=2e-3, atol=2e-3)
    assert np.all(sim.state.live_particles("particle_phase") == SUPERCOOLED)  # supercooled at 268.15 K
    assert np.allclose(sim.state.live_particles("particle_T"), 268.15)  # rain_box: min(T_air, T_m - 2 K)


def test_flux_distribution_and_slope():
    assert marshall_palmer_slope(R25) == pytest.approx(4.1 * 25**-0.21 * 1e3)
    f = FluxDistribution(2.0e3, 2e-4, 6e-3)
    u = f.inverse_table(64)
    assert u[0] == pytest.approx(2e-4) and u[-1] == pytest.approx(6e-3) and np.all(np.diff(u) > 0)


def test_paper_rule_discards_small_drops(device):
    sim = (box(device, dt=0.01, steps=100).scene("rain_box", rain_rate=4 * R25)
           .stage("emit", "marshall_palmer", mass_rule="paper", particle_mass=2e-7).build())
    s = sim.run(progress=False)
    m = sim.state.live_particles("particle_mass")
    assert np.allclose(m, 2e-7)
    assert s["emit/marshall_palmer.discarded_mass_kg"] > 0.0
    # eq. 4 at r_d = 0.5 mm drops every D < 1 mm; the store holds n·particle_mass per drop
    assert s["emit/marshall_palmer.emitted_mass_kg"] == pytest.approx(float(m.sum()), rel=1e-5)


def test_emission_is_deterministic_and_seeded(device):
    def run(seed):
        sim = (box(device, dt=0.01, steps=20, seed=seed).scene("rain_box", rain_rate=4 * R25)
               .stage("emit", "marshall_palmer", sampling="random").build())
        sim.run(progress=False)
        return sim.state.live_particles("particle_x")

    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_overflow_stops_with_clear_error(device):
    sim = (box(device, dt=0.01, steps=50, capacity=20).scene("rain_box", rain_rate=4 * R25)
           .stage("emit", "marshall_palmer").build())
    with pytest.raises(SimulationError, match="capacity"):
        sim.run(progress=False)
    assert int(sim.state.particle_count.numpy()[0]) == 20


def test_bad_emit_parameters_are_named():
    with pytest.raises(ConfigError, match="D_max"):
        (box("cpu").scene("rain_box").stage("emit", "marshall_palmer", D_min=3e-3, D_max=2e-3).build())
    with pytest.raises(ConfigError, match="emitter top"):
        (box("cpu").scene("rain_box").stage("emit", "marshall_palmer", emitter_max=(0.05, 5.0, 0.05)).build())
    with pytest.raises(ConfigError, match=r"pipeline\[0\]\.params\.rain_rate"):
        (box("cpu").scene("rain_box").stage("emit", "marshall_palmer", rain_rate=-1.0).build())


def placed(device, positions, phases, *, T_air=268.15, temps=(), dt=0.1, steps=1, hold_air=True, stages=()):
    b = (box(device, dt=dt, steps=steps, shape=(4, 4, 4), h=0.004, capacity=max(1, len(positions)))
         .scene("placed", T_air=T_air, positions=positions, phases=phases, temperatures=list(temps),
                hold_air=hold_air))
    for slot, impl, params in stages:
        b = b.stage(slot, impl, **params)
    return b.build()


def test_heat_balance_freezes_after_H_f_while_attached(device):
    """A drop resting on a solid freezes when ∫|Qs+Qi|dt reaches H_f (eq. 14), not before; a free drop never."""
    c = 0.008
    pos = [(c, c, c), (c, c + 2 * R_D, c), (c + 0.005, c + 0.005, c + 0.005)]
    params = dict(preset="physical", H_f=100.0)
    sim = placed(device, pos, ["solid", "supercooled", "supercooled"],
                 stages=[("freeze", "heat_balance", params)], dt=0.05)
    fr = sim.stages[0]
    q = math.pi * 5.69 * 5.0 + math.pi * 2.498e6 * 4.9e-3 * 1.61e-3  # -(Qs + Qi) at -5 °C [W/m²]
    n_expected = math.ceil(100.0 / (q * 0.05) - 1e-9)
    for k in range(1, n_expected + 2):
        sim.step()
        ph = sim.state.live_particles("particle_phase")
        cool = sim.state.live_particles("particle_cooling")
        if k < n_expected:
            assert ph[1] == SUPERCOOLED and cool[1] == pytest.approx(q * 0.05 * k, rel=1e-4)
        assert ph[2] == SUPERCOOLED and cool[2] == 0.0
    assert ph[1] == ICE
    d = fr.diagnostics(sim.state)
    m = 999.8 * 4 / 3 * math.pi * R_D**3
    L = 333.4e3 + (4217.0 - 2050.0) * (268.15 - 273.15)  # latent heat at -5 °C
    assert d["latent_released_J"] == pytest.approx(m * L, rel=1e-5)
    assert d["heat_to_held_cells_J"] == pytest.approx(m * L, rel=1e-5)


def test_cooling_restarts_when_detached(device):
    c = 0.008
    sim = placed(device, [(c, c, c), (c, c + 2 * R_D, c)], ["solid", "supercooled"],
                 stages=[("freeze", "heat_balance", dict(H_f=1e6))], dt=0.05)
    for _ in range(3):
        sim.step()
    assert sim.state.live_particles("particle_cooling")[1] > 0
    x = sim.state.particle_x.numpy()
    x[1] = (c, c + 0.004, c)
    sim.state.particle_x.assign(x)
    sim.step()
    assert sim.state.live_particles("particle_cooling")[1] == 0.0
    assert sim.state.live_particles("particle_phase")[1] == SUPERCOOLED


def test_threshold_and_liquid_phases(device):
    c = 0.008
    pos = [(c, c, c), (c, c + 2 * R_D, c), (c + 2 * R_D, c, c), (c + 0.005, c, c), (c + 0.005, c + 0.005, c)]
    sim = placed(device, pos, ["solid", "supercooled", "water", "water", "supercooled"],
                 temps=[268.0, 270.0, 275.0, 272.0, 274.0], stages=[("freeze", "threshold", {})])
    sim.step()
    ph = sim.state.live_particles("particle_phase")
    # attached at or below T_m freezes; attached above does not; free liquid takes the phase of its temperature
    assert ph.tolist() == [3, 2, 1, 0, 1]


def test_melting_conserves_energy(device):
    """Ice in warm air melts after taking up m·L_f; the enthalpy gained is what the held air gave."""
    c = 0.006
    sim = placed(device, [(c, c, c)], ["ice"], T_air=283.15, temps=[273.15], hold_air=True, dt=20.0,
                 stages=[("freeze", "heat_balance", {})])
    fr = sim.stages[0]
    H0 = fr.enthalpy(sim.state)
    for k in range(400):
        sim.step()
        if sim.state.live_particles("particle_phase")[0] != ICE:
            break
    assert sim.state.live_particles("particle_phase")[0] == WATER
    d = fr.diagnostics(sim.state)
    m = 917.0 * 4 / 3 * math.pi * R_D**3
    assert d["latent_absorbed_J"] == pytest.approx(m * 333.4e3, rel=1e-5)
    assert d["melt_events"] == 1
    q = 5.69 * 10.0 * 4 * math.pi * R_D**2  # h_a·ΔT·A [W]
    assert k + 1 == math.ceil(m * 333.4e3 / (q * 20.0) - 1e-9)
    assert fr.enthalpy(sim.state) - H0 == pytest.approx(-d["heat_to_held_cells_J"], rel=1e-5)


def test_latent_heat_warms_a_free_cell(device):
    c = 0.006
    sim = placed(device, [(c, c, c), (c, c + 2 * R_D, c)], ["solid", "supercooled"], hold_air=False,
                 stages=[("freeze", "threshold", {})])
    T0 = sim.state.cell_T.numpy().copy()
    H0 = sim.stages[0].enthalpy(sim.state)
    sim.step()
    assert sim.state.live_particles("particle_phase")[1] == ICE
    assert sim.stages[0].enthalpy(sim.state) == pytest.approx(H0, abs=1e-6 * 999.8 * 4 / 3 * math.pi * R_D**3 * 333.4e3)
    m = 999.8 * 4 / 3 * math.pi * R_D**3
    C = 1.292 * 1005.0 * 0.004**3
    L = 333.4e3 + (4217.0 - 2050.0) * (268.15 - 273.15)
    assert float((sim.state.cell_T.numpy() - T0).sum()) == pytest.approx(m * L / C, rel=1e-4)


def sticking_pair(device, impl, **params):
    c = 0.008
    d = 1.5e-3
    sim = placed(device, [(c, c, c), (c + d, c, c)], ["water", "water"], T_air=275.0,
                 stages=[("sticking", impl, dict(implicit=False, **params))], dt=1e-4)
    sim.step()
    return sim.state.live_particles("particle_v"), d


def test_sticking_laws_on_a_pair(device):
    m = 999.8 * 4 / 3 * math.pi * R_D**3
    v, d = sticking_pair(device, "paper", kappa_liquid=1e-6)
    eps = R_D
    expected = 1e-6 * d / (d * d + eps * eps) * 1e-4 / m
    assert v[0, 0] == pytest.approx(expected, rel=1e-4) and v[1, 0] == pytest.approx(-expected, rel=1e-4)
    v, d = sticking_pair(device, "smooth", kappa_liquid=1e-6)
    ell = 2 * R_D
    expected = 1e-6 * math.sqrt(math.e) * d / ell**2 * math.exp(-d * d / (2 * ell * ell)) * 1e-4 / m
    assert v[0, 0] == pytest.approx(expected, rel=1e-4)
    v, _ = sticking_pair(device, "none")
    assert np.all(v == 0.0)


def test_sticking_is_stable_at_huge_kappa_and_dt(device):
    """κ ×100 at dt = 1 s: the implicit update keeps every particle within its neighbourhood, no NaN,
    and contact leaves no liquid particle inside a solid one."""
    rng = np.random.default_rng(3)
    c = 0.008
    solid = [(c + i * 2 * R_D, c, c) for i in range(-3, 4)]
    liquid = [tuple(np.array((c, c + 1.6 * R_D, c)) + rng.uniform(-1e-3, 1e-3, 3)) for _ in range(12)]
    sim = placed(device, solid + liquid, ["solid"] * len(solid) + ["water"] * len(liquid), T_air=275.0, dt=1.0,
                 stages=[("sticking", "paper", dict(kappa_scale=100.0))])
    for _ in range(20):
        sim.step()
    x = sim.state.live_particles("particle_x")
    assert np.all(np.isfinite(x))
    d = np.linalg.norm(x[len(solid):, None, :] - x[None, :len(solid), :], axis=2)
    # contact removes the whole overlap: no liquid particle overlaps a solid one (measured 2.0000 R_D; with
    # contact_push = 0 the same run ends at 0.42 R_D, so this fails when contact stops working)
    assert d.min() >= 2 * R_D * (1 - 1e-3)
    assert np.all(np.abs(x - c) < 0.02)
