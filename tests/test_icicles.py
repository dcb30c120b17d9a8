"""The icicle measurement (``glaze_ice.validation.find_icicles``, ``icicle_growth``) on synthetic snapshots
whose icicles have known lengths and diameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core.phases import ICE, SOLID
from glaze_ice.validation import before_floor, find_icicles, hanging_strands, icicle_growth

R_D = 5e-4  # particle radius [m]


def icicle(x0: float, z0: float, y_top: float, L: float, D: float) -> np.ndarray:
    """Ice particle centres filling a vertical cylinder of diameter D hanging from y_top to y_top − L: rings of
    particles 2r_d apart, the outer one r_d inside the surface, layers 2r_d apart."""
    s = 2 * R_D
    disc = [(0.0, 0.0)]
    for rho in np.arange(D / 2 - R_D, s / 2, -s):
        n = max(3, int(np.ceil(2 * np.pi * rho / s)))
        disc += [(rho * np.cos(a), rho * np.sin(a)) for a in np.linspace(0, 2 * np.pi, n, endpoint=False)]
    ys = np.arange(y_top - R_D, y_top - L + R_D - 1e-9, -s)
    return np.array([(x0 + a, y, z0 + b) for y in ys for a, b in disc])


def snapshot(t: float, rates: list[tuple[float, float, float, float]]) -> dict:
    """A branch of solid particles along x at y = 0 and icicles of L = L0 + dL·t, D = D0 + dD·t below it."""
    branch = np.array([(x, 0.0, z) for x in np.arange(-0.03, 0.03, 2 * R_D) for z in (-R_D, R_D)])
    y_b = -R_D
    ice = [icicle(x0, 0.0, y_b - 2 * R_D, L0 + dL * t, D0 + dD * t) for x0, (L0, dL, D0, dD) in
           zip((-0.012, 0.012), rates)]
    x = np.concatenate([branch, *ice])
    phase = np.concatenate([np.full(len(branch), SOLID), np.full(len(x) - len(branch), ICE)])
    return {"particle_x": x, "particle_phase": phase, "time": t}


def test_find_icicles_measures_length_and_diameter():
    """Two separate cylinders of ice: both found, length from the branch's underside to the tip, and the
    diameter within one particle radius."""
    s = snapshot(0.0, [(0.02, 0.0, 0.006, 0.0), (0.01, 0.0, 0.004, 0.0)])
    found = find_icicles(s, R_D, link=1.5 * 2 * R_D)["icicles"]
    assert len(found) == 2
    a, b = found  # deepest first
    assert a["x"] == pytest.approx(-0.012, abs=0.004) and b["x"] == pytest.approx(0.012, abs=0.004)
    assert a["L"] == pytest.approx(0.02 + 2 * R_D, abs=2 * R_D)  # the icicle starts 2 r_d below the underside
    assert a["D_mid"] == pytest.approx(0.006, abs=R_D) and b["D_mid"] == pytest.approx(0.004, abs=R_D)


def test_icicle_growth_rates_and_ratio():
    """L grows 5 mm/s and D 0.5 mm/s (ratio 10) for one icicle, 2 and 1 mm/s for the other: the fitted
    rates within 10 % and the ratio of each within 15 %."""
    rates = [(0.01, 0.005, 0.004, 0.0005), (0.006, 0.002, 0.003, 0.001)]
    snaps = [snapshot(t, rates) for t in np.linspace(0.0, 4.0, 9)]
    got = sorted(icicle_growth(snaps, R_D, link=1.5 * 2 * R_D), key=lambda c: c["x"])
    assert len(got) == 2
    for g, (_, dL, _, dD) in zip(got, rates):
        assert g["dL_dt"] == pytest.approx(dL, rel=0.1)
        assert g["dD_mid_dt"] == pytest.approx(dD, rel=0.1)
        assert g["ratio"] == pytest.approx(dL / dD, rel=0.15)


def test_growth_fit_stops_before_the_ice_reaches_the_floor():
    """An icicle growing 5 mm/s from 10 mm, under a branch whose underside is at y = −r_d, on a grid whose floor
    is at −24.5 mm: its lowest particle, at −21 mm at t = 2 s and −23 mm at 2.5 s, comes within 4·r_d = 2 mm of the
    floor at 2.5 s, so the snapshots kept are those before (t ≤ 2 s of 0, 0.5, …, 4 s); with none near the floor
    all are kept."""
    snaps = [snapshot(t, [(0.01, 0.005, 0.004, 0.0), (0.006, 0.0, 0.003, 0.0)]) for t in np.linspace(0.0, 4.0, 9)]
    kept = before_floor(snaps, floor=-0.0245, r_d=R_D)
    assert [s["time"] for s in kept] == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    assert len(before_floor(snaps, floor=-0.1, r_d=R_D)) == len(snaps)


def test_hanging_strands_measure_slanted_icicles_by_their_mass():
    """Two icicles of known L and D whose particles carry a solid ice cylinder's mass (ρ_ice·πD²/4 per length),
    one of them slanted by half a particle per layer (1 in 2): both are one strand each, of length L and
    mass-equivalent diameter D to 1e-6, the slant included."""
    rho, L, D = 917.0, 0.012, 0.004
    s = snapshot(0.0, [(L, 0.0, D, 0.0), (L, 0.0, D, 0.0)])
    x, ph = s["particle_x"], s["particle_phase"]
    ice = ph == ICE
    slanted = ice & (x[:, 0] > 0.0)
    x[slanted, 0] += 0.5 * (x[slanted, 1].max() - x[slanted, 1])  # half a particle to the side per layer
    per_layer = np.sum(ice & (x[:, 0] < 0.0) & np.isclose(x[:, 1], x[ice, 1].max()))
    s["particle_mass"] = np.where(ice, rho * np.pi * D * D / 4.0 * 2 * R_D / per_layer, 1e-6)
    got = hanging_strands(s, R_D, link=1.5 * 2 * R_D, depth=0.0, rho_ice=rho)
    assert len(got["length"]) == 2
    assert got["length"] == pytest.approx([L, L], rel=1e-6)
    assert got["diameter"] == pytest.approx([D, D], rel=1e-6)


def test_mass_equivalent_diameter_follows_a_slanted_icicle_that_thickens_below_a_particle():
    """A one-particle chain slanting 0.8 sideways per unit of depth lengthens 5 mm/s while its layer-growth
    deposits thicken it: each particle holds m_0 plus a deposit making the chain's mass-equivalent diameter
    D_eq = √(4M/(πρ_ice ℓ)) grow 0.25 mm/s from 1 mm (one particle radius in all, with no particle added: a
    thickening the particle cross-sections cannot see). D_eq and its rate are recovered within 2 %, so ratio_eq
    is 20 within 3 %, where the cross-section along the final tip's vertical finds no ice at half length."""
    rho, m0, dL, D0, dD, s = 917.0, 5.2e-7, 0.005, 0.001, 0.00025, 2 * R_D
    branch = np.array([(x, 0.0, z) for x in np.arange(-0.03, 0.03, s) for z in (-R_D, R_D)])

    def snap(t: float) -> dict:
        L, D = 0.004 + dL * t, D0 + dD * t
        n = int(round((L - s) / s))  # the chain's particles: its top one 2r_d below the underside (y_b = −r_d)
        y = -R_D - s - R_D - s * np.arange(n)
        chain = np.stack([0.8 * (y[0] - y), y, np.zeros(n)], axis=1)
        x = np.concatenate([branch, chain])
        per = math.pi * rho * s * D * D / 4.0  # each particle's ice: the chain's n·2r_d of a cylinder of D
        phase = np.concatenate([np.full(len(branch), SOLID), np.full(n, ICE)])
        mass = np.concatenate([np.full(len(branch), 1e-6), np.full(n, m0)])
        deposit = np.concatenate([np.zeros(len(branch)), np.full(n, per - m0)])
        return {"particle_x": x, "particle_phase": phase, "particle_mass": mass, "particle_deposit": deposit,
                "time": t}

    snaps = [snap(t) for t in np.linspace(0.0, 2.0, 11)]
    last = find_icicles(snaps[-1], R_D, link=1.5 * s)["icicles"]
    assert len(last) == 1 and last[0]["D_eq"] == pytest.approx(D0 + 2.0 * dD, rel=0.02)
    [got] = icicle_growth(snaps, R_D, link=1.5 * s)
    assert got["dD_eq_dt"] == pytest.approx(dD, rel=0.02)
    assert got["ratio_eq"] == pytest.approx(dL / dD, rel=0.03)
    assert np.any(got["D_mid"] == 0.0)  # the vertical cross-section loses the slanted chain
