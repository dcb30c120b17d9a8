"""The FLIP water film on a solid made of particles: Nusselt's falling film on an inclined plate.

A film of thickness δ on a plate inclined at θ, with no slip at the plate and no stress at its
free surface, reaches Nusselt's steady profile u(y) = (g sinθ/ν)(δy − y²/2), whose mean is
ū = ρ g sinθ δ² / (3 μ) (Nusselt 1916; e.g. Bird, Stewart & Lightfoot, Transport Phenomena, §2.2).
The plate lies along the grid's x-axis and gravity is tilted by θ instead (the same problem,
rotated); the plate is a layer of SOLID particles, so the test exercises the level set from the
particles (the wall's sub-cell position), the face weights in the pressure solve, the ghost-fluid
no-slip of the viscosity and the free surface. μ is large (1 Pa·s) so that the film reaches
steady state (time constant 4δ²/(π²ν) = 6.5 ms) long before its ends, 12 δ away, disturb the
middle where the speed is measured.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import SceneBuilderAPI
from glaze_core.phases import WATER
from glaze_ice.sticking import WATER_NU, nusselt_film_thickness, nusselt_wall_friction

H = 1.0e-3  # cell [m]
R_D = 0.25e-3  # particle radius [m]: 2 x 2 film particles per cell
NX, NY = 48, 8
PLATE_CELLS = 2  # the plate fills the 2 lowest cell rows; its surface is y = 0
FILM_CELLS = 4  # δ = 4 cells
MU = 1.0  # Pa s
RHO = 999.8  # materials.liquid.density


def plate_and_film() -> tuple[list, list]:
    """SOLID particles at spacing r_d (overlapping, so the surface is flat within 0.134·r_d) with their tops at
    y = 0, and a film of liquid particles, 2 per cell and axis, on y ∈ (0, δ)."""
    pos, phases = [], []
    z = 0.5 * H
    for row in range(int(PLATE_CELLS * H / R_D)):
        y = -R_D - row * R_D
        for i in range(int(NX * H / R_D)):
            pos.append((i * R_D + 0.5 * R_D, y, z))
            phases.append("solid")
    for j in range(2 * FILM_CELLS):
        for i in range(2 * NX):
            pos.append(((i + 0.5) * 0.5 * H, (j + 0.5) * 0.5 * H, z))
            phases.append("water")
    return pos, phases


def film_speed(theta_deg: float, device: str) -> tuple[float, float, float]:
    """(measured mean speed, Nusselt's ū, thickness in cells) of the film in the middle third after 40 ms."""
    theta = math.radians(theta_deg)
    g = 9.81
    pos, phases = plate_and_film()
    sim = (SceneBuilderAPI(dt=5.0e-4, steps=80, grid=(NX, NY, 1), cell_size=H, origin=(0.0, -PLATE_CELLS * H, 0.0),
                           device=device, check_every=20)
           .particles(len(pos) + 10, R_D)
           .scene("placed", positions=pos, phases=phases, T_air=283.15, hold_air=True)
           .stage("p2g", "flip", solid="levelset")
           .stage("forces", "gravity_wind", gravity=(g * math.sin(theta), -g * math.cos(theta), 0.0), viscosity=MU)
           .stage("projection", "pcg", tolerance=1e-6)
           .stage("g2p", "flip")
           .stage("advect", "rk", max_speed=1.0)
           .build())
    sim.run(progress=False)
    x = sim.state.live_particles("particle_x")
    v = sim.state.live_particles("particle_v")
    ph = sim.state.live_particles("particle_phase")
    liquid = ph <= 1
    middle = liquid & (x[:, 0] > NX * H / 3) & (x[:, 0] < 2 * NX * H / 3)
    delta = FILM_CELLS * H  # the film's volume over its length (4 particles per cell, 2-D)
    nusselt = RHO * g * math.sin(theta) * delta**2 / (3.0 * MU)
    return float(v[middle, 0].mean()), nusselt, float(x[middle, 1].max() / H)


@pytest.mark.slow
@pytest.mark.parametrize("theta", [30.0, 60.0])
def test_nusselt_film_on_inclined_plate(theta):
    measured, nusselt, top = film_speed(theta, "cpu")
    assert top > FILM_CELLS - 1  # the film stays ≥ 4 cells thick (top particle row in the 4th cell)
    assert measured == pytest.approx(nusselt, rel=0.10), (measured, nusselt)


CEILING_H = 0.5e-3  # cell of the ceiling scenes [m]
CEILING_R = 0.125e-3  # particle radius: 2 x 2 per cell


def film_under_a_ceiling(film_cells: int, adhesion: dict | None, steps: int = 200) -> float:
    """Fraction of the liquid of a layer ``film_cells`` cells thick (half the box wide), hung under a horizontal
    SOLID plate, that is still within that thickness of the plate after ``steps`` substeps of 0.5 ms (the box is
    open below; its side walls are closed, so liquid that spreads along the plate stays in the count); ``adhesion``: the parameters of ``adhesion/wetting`` (None: no such stage)."""
    n = 24
    top = n * CEILING_H
    surface = top - 2 * CEILING_H
    pos, phases = [], []
    z = 0.5 * CEILING_H
    for row in range(int(2 * CEILING_H / CEILING_R)):  # the plate fills the top 2 cell rows
        for i in range(int(n * CEILING_H / CEILING_R)):
            pos.append(((i + 0.5) * CEILING_R, surface + (row + 0.5) * CEILING_R, z))
            phases.append("solid")
    for j in range(2 * film_cells):
        for i in range(n // 2, 3 * n // 2):
            pos.append(((i + 0.5) * 0.5 * CEILING_H, surface - (j + 0.5) * 0.5 * CEILING_H, z))
            phases.append("water")
    b = (SceneBuilderAPI(dt=5.0e-4, steps=steps, grid=(n, n, 1), cell_size=CEILING_H, device="cpu", check_every=50)
         .particles(len(pos) + 10, CEILING_R)
         .scene("placed", positions=pos, phases=phases, T_air=283.15, hold_air=True)
         .stage("p2g", "flip", solid="levelset", open_walls=["y-"])
         .stage("forces", "gravity_wind"))
    if adhesion is not None:
        b = b.stage("adhesion", "wetting", **adhesion)
    sim = b.stage("projection", "pcg").stage("g2p", "flip").stage("advect", "rk", max_speed=5.0).build()
    sim.run(progress=False)
    x = sim.state.live_particles("particle_x")
    depth = surface - x[sim.state.live_particles("particle_phase") <= WATER, 1]
    return float((depth < film_cells * CEILING_H).sum()) / (4 * film_cells * n // 2)


@pytest.mark.slow
def test_adhesion_holds_a_wetting_film_under_a_ceiling():
    """A 1 mm water layer under a plate: with adhesion (θ_c = 0, a = 2g within the capillary length) it hangs
    (spreading along the plate: a wetting liquid spreads); without, or on a solid it does not
    wet (θ_c = 120°, a = g/2 < g), it falls (0.1 s of free fall: 49 mm)."""
    assert film_under_a_ceiling(2, {"contact_angle": 0.0}) > 0.8
    assert film_under_a_ceiling(2, None) < 0.2
    assert film_under_a_ceiling(2, {"contact_angle": 120.0}) < 0.2


def test_adhesion_acceleration_is_the_wetting_law():
    """a = γ(1 + cos θ_c)/(ρ δ²), δ = √(γ/(ρ g₀)) by default: (1 + cos θ_c)·g₀; an explicit band scales as 1/δ²."""
    from glaze_core.materials import Materials
    from glaze_core.stage import StageContext
    from glaze_core import Grid
    from glaze_flip.adhesion import WettingAdhesion, WettingParams

    ctx = StageContext(grid=Grid((8, 8, 1), 1.0e-3), device="cpu", dt=1e-3, capacity=1, particle_radius=2.5e-4,
                       materials=Materials(), seed=0)
    for theta in (0.0, 60.0, 90.0):
        st = WettingAdhesion(WettingParams(contact_angle=theta), ctx)
        assert st.acceleration == pytest.approx((1.0 + math.cos(math.radians(theta))) * 9.81, rel=1e-9)
        assert st.band == pytest.approx(math.sqrt(0.0756 / (999.8 * 9.81)), rel=1e-9)  # 2.78 mm
    thin = WettingAdhesion(WettingParams(band=1.0e-3), ctx)
    assert thin.acceleration == pytest.approx(2 * 0.0756 / (999.8 * 1.0e-6), rel=1e-9)


R_CYL = 5.0e-3  # drainage cylinder radius [m]


def drainage(device: str, steps: int = 500):
    """Warm rain (10 °C, no freezing) on a horizontal cylinder in a 2-D x-y scene, the FLIP pipeline with the
    adhesion of the film to the solid (adhesion/wetting) and the wall shear of a film thinner than a cell
    (sticking/none: contact only, ``wall_friction`` from Nusselt's profile); substeps of 2 ms."""
    h, r_d, dt = 1.25e-3, 0.5e-3, 2.0e-3
    return (SceneBuilderAPI(dt=dt, steps=steps, grid=(24, 32, 1), cell_size=h, origin=(-0.015, -0.025, 0.0),
                            device=device, check_every=50)
            .particles(8000, r_d)
            .scene("cylinder", centre=(0.0, 0.0), radius=R_CYL, T_air=283.15, rain_rate=1.0e-4, time_lapse=200.0)
            .stage("emit", "marshall_palmer", emitter_min=(-0.004, 0.012, 0.0), emitter_max=(0.004, 0.012, h),
                   on_overflow="error")
            .stage("p2g", "flip", open_walls=["x-", "x+", "y-"], solid="levelset")
            .stage("forces", "gravity_wind")
            .stage("adhesion", "wetting")
            .stage("projection", "pcg")
            .stage("g2p", "flip")
            .stage("advect", "rk", max_speed=12.0)
            .stage("sticking", "none", wall_friction=nusselt_wall_friction(dt, r_d))
            .build())


@pytest.mark.slow
def test_drainage_from_a_warm_cylinder():
    """Water that lands on the top runs round to the underside and drips: every drop that has left the cylinder
    left within ±15° of the bottom, and emitted = liquid + removed. Where a drop left is its x when first seen
    below the cylinder (y < −R − 2.5 mm, sampled every 20 ms; a drop falls from the film with the film's sideways
    speed, so farther down its x no longer tells where it left)."""
    sim = drainage("cpu")
    st = sim.state
    left_at = {}  # particle id -> x when first seen below the cylinder
    for _ in range(50):
        sim.run(sim.step_index + 10, progress=False)
        x = st.live_particles("particle_x")
        joined = st.live_particles("particle_in_flight") == 0
        liquid = st.live_particles("particle_phase") <= WATER
        below = liquid & joined & (x[:, 1] < -R_CYL - 2.5e-3)
        for i, xi in zip(st.live_particles("particle_id")[below], x[below, 0]):
            left_at.setdefault(int(i), float(xi))
    assert sim.step_index == 500
    dripped = np.array(list(left_at.values()))
    assert len(dripped) >= 20, len(dripped)  # it drips
    half_width = (R_CYL + 0.5e-3) * math.sin(math.radians(15.0))  # x of the film's edge 15° off the bottom
    assert np.abs(dripped).max() <= half_width, np.abs(dripped).max()
    liquid = st.live_particles("particle_phase") <= WATER
    emitted = float(st.rain_mass_emitted.numpy()[0])
    m = st.live_particles("particle_mass")
    held = float(m[liquid].sum()) + float(st.particles_removed_mass.numpy()[0])
    assert held == pytest.approx(emitted, rel=1e-5)


def test_face_open_fractions_are_exact_for_a_plane():
    """The open fraction of a face from φ at its corners (two triangles, Batty et al. 2007) is exact when φ is
    linear: a plane n·x = c cutting a unit square face leaves the analytic area on its open side."""
    import warp as wp

    from glaze_flip.solid import weigh_tiles
    from glaze_core.tiles import ActiveTiles
    rng = np.random.default_rng(3)
    n_cells = 6
    node = np.zeros((n_cells + 1, n_cells + 1, n_cells + 1), np.float32)
    idx = np.indices(node.shape).transpose(1, 2, 3, 0).astype(float)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    c = float(normal @ np.full(3, n_cells / 2))
    node[...] = idx @ normal - c
    kind = wp.zeros((n_cells, n_cells, n_cells), dtype=wp.int32)
    walls = wp.array([0b111111], dtype=wp.int32)  # open walls: no face is closed
    wu, w, ww = (wp.zeros((n_cells + (a == 0), n_cells + (a == 1), n_cells + (a == 2)), dtype=wp.float32)
                 for a in range(3))  # w: the y-faces
    tiles = ActiveTiles((n_cells,) * 3, "cpu")
    tiles.update()  # no marks yet: every tile is active on the first update
    tiles.cells(weigh_tiles, wp.array(node), kind, walls, 0, wu, w, ww)
    # Monte-Carlo reference: the fraction of each face (x, z) ∈ [i, i+1] × [k, k+1] at y = j with φ > 0
    s = rng.random((20000, 2))
    for i, j, k in [(1, 2, 3), (2, 3, 2), (3, 3, 3), (0, 6, 5), (4, 1, 2)]:
        pts = np.stack([i + s[:, 0], np.full(len(s), j), k + s[:, 1]], axis=1)
        ref = float(((pts @ normal - c) > 0).mean())
        assert w.numpy()[i, j, k] == pytest.approx(ref, abs=0.01), (i, j, k)


def test_nusselt_film_thickness_carries_its_flux():
    """The film of Nusselt's thickness for a flux Γ, at Nusselt's mean speed g·δ²/(3ν), carries Γ; ten times
    the flux thickens it by 10^⅓."""
    for flux in (1e-4, 2.5e-3):
        d = nusselt_film_thickness(flux)
        assert 1000.0 * 9.81 * d**2 / (3 * WATER_NU) * d == pytest.approx(flux, rel=1e-12)
    assert nusselt_film_thickness(2.5e-2) / nusselt_film_thickness(2.5e-3) == pytest.approx(10 ** (1 / 3), rel=1e-12)
