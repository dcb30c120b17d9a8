"""Jones (1998) with the paper's FLIP pipeline in the all-freeze limit (issue 8).

Today the rain is FLIP liquid from the emitter on: the projection stops it at the
staircase faces of the cylinder's solid cells, up to a cell away from the solid particles,
so most drops never come within the contact distance and are carried off (0.21 of Jones at
h = 5 mm, 0.56 at h = 2.5 mm; docs/ice.md). Ballistic rain that joins the liquid on contact
and a sub-cell solid boundary (issue 8, items 1–2) are what this waits for: the test is a
strict expected failure, so it turns red (XPASS) the day the pipeline meets Jones, and the
marker must then go."""

from __future__ import annotations

import pytest

from glaze_ice.validation import jones_cylinder


@pytest.mark.xfail(strict=True, reason="FLIP rain is deflected at the staircase solid boundary (issue 8 items 1-2)")
def test_jones_accretion_with_the_flip_pipeline_no_wind():
    d = jones_cylinder(radius=0.01, length=0.05, time=4.0, pipeline="flip")
    assert d["emitted_kg"] > 0 and d["captured_particles"] > 20
    assert d["ratio"] == pytest.approx(1.0, abs=0.05)
