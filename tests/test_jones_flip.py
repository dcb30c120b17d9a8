"""Jones (1998) with the paper's FLIP pipeline in the all-freeze limit (issue 8): emit → p2g →
forces → exchange → conduction → projection → g2p → advect/rk (ballistic rain) → freeze/threshold."""

from __future__ import annotations

import pytest

from glaze_ice.validation import jones_cylinder


def test_jones_accretion_with_the_flip_pipeline_no_wind():
    """25 mm/h, no wind, R = 10 mm, 0.2 m of cylinder, 8 s: the ice per metre and hour is Jones's
    w·2(R + r_d) within 5 % (1,099 ice particles: ~3 % sampling noise)."""
    d = jones_cylinder(radius=0.01, length=0.2, time=8.0, pipeline="flip")
    assert d["captured_particles"] > 800
    assert d["ratio"] == pytest.approx(1.0, abs=0.05)
    assert abs(d["ice_direction_deg"]) < 6.0  # the ice faces the vertical flux
    assert d["emitted_kg"] == pytest.approx(d["ice_mass_kg"] + d["liquid_kg"] + d["removed_kg"], rel=1e-5)
