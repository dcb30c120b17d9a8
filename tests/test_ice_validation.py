"""Validation of the glaze scenes (CPU, small): Jones (1998), mass accounting, wind, icicles, extremes,
swappable laws."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from glaze_core import SimulationError, simulate
from glaze_core.config import read_document
from glaze_core.errors import ConfigError
from glaze_core.output import read_snapshots
from glaze_core.phases import ICE, SOLID, WATER
from glaze_ice.validation import jones_cylinder

from .conftest import EXAMPLES


@pytest.fixture(scope="module")
def jones_runs():
    return {r: jones_cylinder(radius=r) for r in (0.01, 0.02)}


@pytest.mark.slow
def test_jones_accretion_without_wind(jones_runs):
    """All impinging drops frozen: ice per metre and hour = Jones's w·D within 5 %, for two diameters,
    and the radial growth rate does not depend on the diameter."""
    for r, d in jones_runs.items():
        assert d["liquid_kg"] < 0.01 * d["ice_mass_kg"]  # only the drops still in flight are liquid
        assert d["ratio"] == pytest.approx(1.0, abs=0.05), (r, d)
        assert d["thickness_mm_per_h"] == pytest.approx(d["jones_thickness_mm_per_h"], rel=0.05)
        assert d["captured_particles"] > 4000
        assert abs(d["ice_direction_deg"]) < 3.0  # the maximum is on top
    a, b = jones_runs[0.01]["thickness_mm_per_h"], jones_runs[0.02]["thickness_mm_per_h"]
    assert a == pytest.approx(b, rel=0.05)


@pytest.mark.slow
def test_jones_wind_tilts_the_ice_maximum():
    """With 5 m/s wind the ice faces into the flux: its direction follows the flux tilt atan(V/v̄)."""
    d = jones_cylinder(radius=0.01, wind=5.0, slope=None, D_max=6e-3, length=0.2, time=20.0)
    assert d["flux_tilt_deg"] == pytest.approx(-40.3, abs=1.0)  # Marshall–Palmer at 25 mm/h, v̄ = 5.9 m/s
    assert d["ice_direction_deg"] == pytest.approx(d["flux_tilt_deg"], abs=6.0)
    assert d["ratio"] == pytest.approx(1.0, abs=0.1)  # Jones's W = 0.067 R^0.846 vs ours ρR/v̄: 15 % apart


def scene(name: str, **simulation) -> dict:
    doc = copy.deepcopy(read_document(EXAMPLES / name))
    doc["simulation"].update(device="cpu", **simulation)
    doc["observers"] = []
    doc.pop("output", None)
    return doc


def small_branch(steps=400, **changes) -> dict:
    doc = scene("branch/branch.toml", steps=steps, check_every=50)
    doc["scene"]["params"]["time_lapse"] = 60.0
    for key, value in changes.items():
        target = doc
        *path, last = key.split(".")
        for p in path:
            target = target[int(p)] if p.isdigit() else target[p]
        target[last] = value
    return doc


def test_mass_accounting_at_every_snapshot(tmp_path):
    """emitted = liquid + ice + left the domain, at every HDF5 snapshot (to float rounding)."""
    doc = small_branch(steps=300, **{"pipeline.3.impl": "threshold", "pipeline.3.params": {"contact_distance": 1.5}})
    doc["output"] = {"path": str(tmp_path / "b.h5"), "every": 30,
                     "fields": ["particle_phase", "particle_mass", "rain_mass_emitted", "particles_removed_mass"]}
    sim = simulate(doc)
    sim.run(progress=False)
    _, snaps = read_snapshots(tmp_path / "b.h5")
    assert len(snaps) == 11
    solid_mass = None
    for s in snaps:
        ph, m = s["particle_phase"], s["particle_mass"].astype(np.float64)
        emitted = float(s["rain_mass_emitted"][0])
        removed = float(s["particles_removed_mass"][0])
        liquid, ice = m[ph <= WATER].sum(), m[ph == ICE].sum()
        solid = m[ph == SOLID].sum()
        solid_mass = solid if solid_mass is None else solid_mass
        assert solid == pytest.approx(solid_mass, rel=1e-6)
        assert emitted - liquid - ice - removed == pytest.approx(0.0, abs=1e-5 * max(emitted, 1e-9) + 1e-12)
    assert float(snaps[-1]["rain_mass_emitted"][0]) > 0 and snaps[-1]["particle_phase"].tolist().count(ICE) > 0


def ice_positions(sim):
    st = sim.state
    ph = st.live_particles("particle_phase")
    return st.live_particles("particle_x")[ph == ICE], st.live_particles("particle_mass")[ph == ICE]


@pytest.mark.slow
def test_wind_scene_puts_more_ice_windward():
    doc = scene("wind/wind.toml", steps=1500, check_every=100)
    sim = simulate(doc)
    sim.run(progress=False)
    x, m = ice_positions(sim)
    windward, leeward = m[x[:, 0] < 0].sum(), m[x[:, 0] >= 0].sum()
    print(f"wind scene: windward/leeward ice mass = {windward / leeward:.2f}")
    assert windward > 1.5 * leeward


@pytest.mark.slow
def test_icicles_hang_below_the_twig_in_warm_air():
    """Air at +2 °C (paper Fig. 9), 3-D twig: water runs round the twig, hangs from its underside and
    freezes there (evaporative cooling, Qs + Qi < 0), so ice grows below the twig (reported length)."""
    doc = scene("icicles/icicles.toml", steps=2000, check_every=500)
    sim = simulate(doc)
    sim.run(progress=False)
    x, m = ice_positions(sim)
    st = sim.state
    solid = st.live_particles("particle_x")[st.live_particles("particle_phase") == SOLID]
    length = float(solid[:, 1].min() - x[:, 1].min())
    below = m[x[:, 1] < solid[:, 1].min()].sum()
    print(f"icicle scene: ice reaches {1e3 * length:.1f} mm below the twig's lowest particle, "
          f"{1e3 * below:.3f} g of {1e3 * m.sum():.3f} g of ice below it")
    assert length > 0.005 and below > 0.2 * m.sum()


@pytest.mark.slow
def test_warm_air_water_freezes_downslope():
    """Air at +2 °C, 2-D sloping branch: the rain does not freeze where it lands on the upper part of
    the branch, it runs down and freezes on the lower part (paper Fig. 9's description)."""
    doc = scene("icicles/icicles_slope.toml", steps=5000, check_every=500)
    sim = simulate(doc)
    sim.run(progress=False)
    x, m = ice_positions(sim)
    st = sim.state
    solid = st.live_particles("particle_x")[st.live_particles("particle_phase") == SOLID]
    emitter = next(s for s in sim.stages if s.slot == "emit")
    rain_centre = 0.5 * (emitter.emin[0] + emitter.emax[0])
    assert m.sum() > 0
    ice_centre = float(np.sum(x[:, 0] * m) / m.sum())
    below = float(solid[:, 1].min() - x[:, 1].min())
    print(f"icicle scene: ice centroid {1e3 * (ice_centre - rain_centre):.1f} mm downslope of the rain centre, "
          f"lowest ice {1e3 * below:.1f} mm below the branch's lowest point")
    assert ice_centre > rain_centre + 0.01  # froze while flowing down, not where it landed


EXTREMES = {
    "air -40 C": {"scene.params.T_air": 233.15, "scene.params.T_solid": 233.15},
    "air +10 C": {"scene.params.T_air": 283.15, "scene.params.T_solid": 283.15},
    "rain 0": {"scene.params.rain_rate": 0.0},
    "rain 200 mm/h": {"scene.params.rain_rate": 200 / 3.6e6},
    "wind 0": {"scene.params.wind": [0.0, 0.0, 0.0]},
    "wind 40 m/s": {"scene.params.wind": [40.0, 0.0, 0.0]},
    "kappa x100": {"pipeline.2.params.kappa_scale": 100.0},
    "dt 1 s": {"simulation.dt": 1.0},
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(EXTREMES))
def test_extremes_stay_finite_and_outside_solids(case):
    doc = small_branch(steps=60 if case != "dt 1 s" else 12, **EXTREMES[case])
    sim = simulate(doc)
    try:
        sim.run(progress=False)
    except SimulationError as exc:  # allowed: a clear stop naming what happened
        assert "capacity" in str(exc) or "non-finite" in str(exc), exc
        return
    st = sim.state
    x = st.live_particles("particle_x")
    ph = st.live_particles("particle_phase")
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(st.live_particles("particle_v")))
    solid = x[ph == SOLID]
    liquid = x[ph <= WATER]
    if len(liquid):
        r = doc["particles"]["radius"]
        d = np.min(np.linalg.norm(liquid[:, None, :2] - solid[None, :, :2], axis=2), axis=1)
        assert d.min() > 0.5 * r, f"{case}: a liquid particle sits inside a solid one"


def run_variant(**changes):
    changes = {"pipeline.3.params.H_f": 1200.0, **changes}  # freezes after ~0.1 s attached (heat x60)
    sim = simulate(small_branch(steps=300, **changes))
    sim.run(progress=False)
    x, m = ice_positions(sim)
    return float(m.sum()), sim


def _liquid_centre(sim) -> np.ndarray:
    st = sim.state
    return st.live_particles("particle_x")[st.live_particles("particle_phase") <= WATER].mean(axis=0)


@pytest.mark.slow
def test_each_swappable_law_changes_the_result():
    def law(impl):
        return run_variant(**{"pipeline.2.impl": impl, "pipeline.2.params": {"wall_friction": 1.0}})

    base_ice, base = law("paper")
    assert base_ice > 0
    r = base.plan.context.particle_radius
    for impl in ("none", "smooth"):
        _, sim = law(impl)
        # only the sticking law differs, and it moves the liquid: its centre of mass shifts (measured 2.8 mm for
        # none, 2.5 mm for smooth, r_d = 1 mm; the same law reproduces the run exactly: 0 shift; wall_friction
        # 1.0 instead of the default moves it 0.67 mm)
        shift = np.linalg.norm(_liquid_centre(sim) - _liquid_centre(base))
        assert shift > r, (impl, shift)
    ice_thr, _ = run_variant(**{"pipeline.3.impl": "threshold", "pipeline.3.params": {"contact_distance": 3.0}})
    assert ice_thr > 1.1 * base_ice  # freezing on contact: more ice than the heat balance
    ice_phys, _ = run_variant(**{"pipeline.3.params": {"preset": "physical", "contact_distance": 3.0, "H_f": None}})
    assert ice_phys < 0.5 * base_ice  # physical H_f takes minutes: almost nothing freezes in 0.6 s


def test_unknown_sticking_law_is_named():
    doc = small_branch(steps=1, **{"pipeline.2.impl": "papr"})
    with pytest.raises(ConfigError, match="paper"):
        simulate(doc)
