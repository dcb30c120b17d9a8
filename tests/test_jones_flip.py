"""Jones (1998) with the paper's FLIP pipeline in the all-freeze limit (issue 8): emit → p2g →
forces → exchange → conduction → projection → g2p → advect/rk (ballistic rain) → freeze/threshold."""

from __future__ import annotations

import pytest

from glaze_ice.validation import jones_cylinder


@pytest.mark.slow
def test_jones_accretion_with_the_flip_pipeline_no_wind():
    """25 mm/h, no wind, R = 10 mm, 0.2 m of cylinder, 8 s: the ice per metre and hour is Jones's
    w·2(R + r_d) within 5 % (1,099 ice particles: ~3 % sampling noise)."""
    d = jones_cylinder(radius=0.01, length=0.2, time=8.0, pipeline="flip")
    assert d["captured_particles"] > 800
    assert d["ratio"] == pytest.approx(1.0, abs=0.05)
    assert abs(d["ice_direction_deg"]) < 6.0  # the ice faces the vertical flux
    assert d["emitted_kg"] == pytest.approx(d["ice_mass_kg"] + d["liquid_kg"] + d["removed_kg"], rel=1e-5)


@pytest.mark.slow
def test_jones_accretion_with_the_flip_pipeline_at_5_m_s():
    """25 mm/h, 5 m/s, R = 10 mm, 0.2 m, 8 s, drops of 1–3 mm (Λ = 4000 /m: many drops, ~2 % sampling
    noise over seeds; all faster than 4 m/s, so the emitter reaches far enough upwind for every one):
    the ice per metre and hour is Jones's model w·2(R + r_d), w = √((ρR)² + (W·V)²), with the liquid
    water content W of the rain the emitter delivered (measured from the emitted drops), within 5 %;
    it is what straight paths from the emitted drops bring to the cylinder within 2 %; the ice faces
    into the flux. Jones's empirical W = 0.067·R^0.846 g/m³ is 30 % below this rain's (docs/ice.md)."""
    d = jones_cylinder(radius=0.01, wind=5.0, length=0.2, time=8.0, pipeline="flip", slope=4000.0, D_min=1e-3,
                       D_max=3e-3, v_min=4.0, max_upwind=0.35)
    assert d["captured_particles"] > 500
    assert d["ratio_own_W"] == pytest.approx(1.0, abs=0.05)
    assert d["ratio_ballistic"] == pytest.approx(1.0, abs=0.02)
    assert d["rain_W_kg_m3"] > 1.2 * d["jones_W_kg_m3"]
    assert d["ice_direction_deg"] == pytest.approx(d["flux_tilt_deg"], abs=6.0)
    assert d["emitted_kg"] == pytest.approx(d["ice_mass_kg"] + d["liquid_kg"] + d["removed_kg"], rel=1e-5)
