"""Wet growth on a cylinder with the FLIP pipeline and the surface heat balance
(docs/results/2026-12-24-wet-growth-cylinder-cpu/): in the wet regime the water that does not freeze runs off and
drips, the surface's heat goes into the
ice (or waits at the surface) and does not leave with the run-off, and the ice grows at a rate bounded by the
heat-limited k·q·2π(R + r_d)/L_f (Makkonen 2000). The 4 s runs are the suite's; the 8 s and 24 s measurements
(FLIP: 0.93 and 2.00 of the bare cylinder's heat-limited rate, 0.62 and 0.54 of its deposit's own surface's; the
film wets 2–3 % of the surface at a time) are documented commands. Where the film covers the surface (the
particle pipeline's), the ice grows at the heat-limited rate of the surface its deposit has, within 10 %; with the
FLIP film it does so with layer growth (``growth = "layer"``: each wet patch freezes its own loss), over 8 s.
"""

from __future__ import annotations

import pytest

from glaze_ice.rain import MM_PER_H
from glaze_ice.validation import wet_growth_cylinder


@pytest.mark.slow
def test_wet_growth_flip_runs_off_what_it_does_not_freeze(device):
    r = wet_growth_cylinder(rain_rate=5 * MM_PER_H, time_lapse=300.0, time=4.0, dt=0.004, pipeline="flip",
                            cell_size=1.25e-3, device=device)
    assert r["n"] < 1.0  # wet growth
    assert r["emitted_kg"] == pytest.approx(r["ice_kg"] + r["liquid_kg"] + r["removed_kg"], rel=1e-6)
    # the rest runs off: over the second half, what left the domain is most of the impinging water less the ice
    assert r["runoff_rate_kg_m_s"] >= 0.6 * (r["impinging_kg_m_s"] - r["ice_rate_kg_m_s"])
    # the surface's heat is frozen or held (by the liquid on it, by the patches' stores): what is neither, the heat
    # that left with liquid leaving the domain, is under a tenth of it
    assert r["surface_heat_frozen_J"] > 0.0
    assert abs(r["surface_heat_carried_off_J"]) < 0.1 * r["surface_heat_lost_J"]
    # measured 0.555 at 4 s on the CPU (0.45 without the skin's conduction; 0.04 over 24 s when only the wetted
    # patches gave heat, before the dry store; the bound is loose for other devices' atomics order)
    assert 0.2 <= r["ratio"] <= 1.1


@pytest.mark.slow
def test_wet_growth_flip_layer_is_heat_limited(device):
    """With layer growth (``growth = "layer"``: each wet patch freezes its own loss out of the water on it, below a
    particle's mass) the FLIP film's ice grows at the heat-limited rate of the deposit's own surface within 10 %
    over 8 s (measured on the CPU, seeds 0, 1, 2: 1.043, 1.035, 1.036; 0.94 over 24 s), freezing nearly all the
    heat its surface loses (0.97 at 8 s), where whole-particle growth freezes 0.54–0.63 of it."""
    r = wet_growth_cylinder(rain_rate=5 * MM_PER_H, time_lapse=300.0, time=8.0, dt=0.004, pipeline="flip",
                            cell_size=1.25e-3, device=device, growth="layer")
    assert r["n"] < 1.0
    assert r["emitted_kg"] == pytest.approx(r["ice_kg"] + r["liquid_kg"] + r["removed_kg"], rel=1e-6)
    assert r["ratio_own_surface"] == pytest.approx(1.0, abs=0.1)
    assert r["surface_heat_frozen_J"] > 0.9 * r["surface_heat_lost_J"]
    assert r["layer_particles_made"] > 0 and r["layer_spent_particles"] > 0
    assert r["runoff_rate_kg_m_s"] >= 0.4 * (r["impinging_kg_m_s"] - r["ice_rate_kg_m_s"])  # the rest runs off


@pytest.mark.slow
def test_wet_growth_under_a_covering_film_is_heat_limited(device):
    """The particle pipeline's packed film covers the cylinder (wetted patches ~0.7 of its surface over the second
    half): with the skin conducting the dry patches' cold to it, the ice grows at the heat-limited rate of the
    deposit's own surface, k·q·ΣA/L_f (all patches), within 10 % (measured 0.985 at 4 s, 0.944 at 8 s, 0.92 at
    24 s; 0.86, 0.76 and 0.64 at 4, 8 and 24 s without the conduction, so the test fails without it). Against the bare cylinder it is 1.25: the
    deposit's surface is 1.27 times the cylinder's
    (docs/results/2026-12-24-wet-growth-cylinder-cpu/)."""
    r = wet_growth_cylinder(rain_rate=5 * MM_PER_H, time_lapse=300.0, time=4.0, dt=0.004, pipeline="particles",
                            device=device)
    assert r["n"] < 1.0
    assert r["wet_area_over_nominal"] > 0.5
    assert r["emitted_kg"] == pytest.approx(r["ice_kg"] + r["liquid_kg"] + r["removed_kg"], rel=1e-6)
    assert r["ratio_own_surface"] == pytest.approx(1.0, abs=0.1)
