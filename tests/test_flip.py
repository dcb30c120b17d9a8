"""FLIP stages (plugins/glaze_flip) on every device present: rest, divergence, conservation,
collisions, outflow, extremes and parameter errors. The dam-break validation and the
CPU/CUDA agreement are in ``test_flip_validation.py``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import ConfigError, simulate
from glaze_core.phases import SOLID
from glaze_flip.fields import LIQUID, SOLID_CELL
from glaze_flip.presets import flip_document

H = 0.01  # cell size of the small scenes [m]
MONITOR = {"name": "flip_monitor", "params": {"every": 5}}


def tank(device, steps=100, transfer="flip", projection="pcg", **kw):
    """16×16 2-D tank, liquid in the lower half, at rest."""
    return flip_document(shape=(16, 16, 1), cell_size=H, dt=0.005, steps=steps, device=device,
                         liquid=[((0, 0, 0), (0.16, 0.08, H))], transfer=transfer, projection=projection,
                         observers=[MONITOR], **kw)


def run(doc):
    sim = simulate(doc)
    summary = sim.run(progress=False)
    return sim, summary


def live(sim, name):
    return sim.state.live_particles(name)


@pytest.mark.parametrize("transfer", ["flip", "apic"])
def test_tank_at_rest_stays_at_rest(device, transfer):
    sim, s = run(tank(device, transfer=transfer))
    spurious = s["flip_monitor.max_speed_seen_m_per_s"]
    print(f"\n{transfer} on {device}: largest spurious speed over 100 steps (0.5 s) = {spurious:.3g} m/s")
    assert spurious < 1e-4
    # the surface stays where it was (top particle row at 0.08 − h/4)
    assert s["flip_monitor.height_m"] == pytest.approx(0.08 - H / 4, abs=1e-4)
    # hydrostatic pressure, free surface at the first air cell's centre (0.085 m): p = ρ g (0.085 − y)
    p = sim.state.cell_p.numpy()[:, :, 0]
    rho = sim.plan.context.materials.liquid.density
    expected = rho * 9.81 * (0.085 - (np.arange(8) + 0.5) * H)
    np.testing.assert_allclose(p[8, :8], expected, rtol=1e-2)
    assert np.all(p[:, 8:] == 0.0)


def test_jacobi_alternative_is_cheaper_and_less_exact(device):
    dam = dict(shape=(24, 16, 1), cell_size=H, dt=0.004, steps=25, device=device,
               liquid=[((0, 0, 0), (0.06, 0.12, H))])
    _, pcg = run(flip_document(**dam, projection="pcg", projection_params={"tolerance": 1e-4}))
    _, jac = run(flip_document(**dam, projection="jacobi", projection_params={"iterations": 10}))
    print(f"\nrelative divergence left: pcg {pcg['projection/pcg.divergence_relative']:.2e} "
          f"({pcg['projection/pcg.cg_iterations_last']} its), jacobi(10) "
          f"{jac['projection/jacobi.divergence_relative']:.2e}")
    assert jac["projection/jacobi.divergence_relative"] < 1.0
    assert jac["projection/jacobi.divergence_relative"] > 10 * pcg["projection/pcg.divergence_relative"]


@pytest.mark.parametrize("tolerance", [1e-3, 1e-4])
def test_divergence_after_projection_below_tolerance(device, tolerance):
    doc = flip_document(shape=(24, 16, 1), cell_size=H, dt=0.004, steps=20, device=device,
                        liquid=[((0, 0, 0), (0.06, 0.12, H))], projection_params={"tolerance": tolerance})
    _, s = run(doc)
    rel = s["projection/pcg.divergence_relative"]
    print(f"\ntol {tolerance:g}: divergence before {s['projection/pcg.divergence_rms_before_per_s']:.3g} 1/s, after "
          f"{s['projection/pcg.divergence_rms_per_s']:.3g} 1/s (rms), {s['projection/pcg.divergence_max_per_s']:.3g} "
          f"1/s (max), relative {rel:.2e}, {s['projection/pcg.cg_iterations_last']} iterations")
    assert s["projection/pcg.divergence_rms_before_per_s"] > 1.0  # the dam break is moving: a real test
    assert rel <= tolerance
    assert s["projection/pcg.cg_iterations_last"] < 500
    assert s["projection/pcg.cg_converged_last"] == 1


def test_closed_box_conserves_count_and_volume_3d(device):
    """3-D dam break in a closed 10³ box: no particle lost, volume kept, every particle inside."""
    doc = flip_document(shape=(10, 10, 10), cell_size=H, dt=0.004, steps=40, device=device,
                        liquid=[((0, 0, 0), (0.04, 0.06, 0.1))], jitter=0.5, observers=[MONITOR])
    sim, s = run(doc)
    rows = sim.observers[0].rows
    n0 = rows[0]["liquid_particles"]
    assert n0 == 4 * 6 * 10 * 8
    assert all(r["liquid_particles"] == n0 and r["removed"] == 0 for r in rows)
    assert s["flip_monitor.max_speed_seen_m_per_s"] > 0.3  # it did collapse
    v0 = 0.04 * 0.06 * 0.1  # the column [m^3]
    assert all(r["volume_particles_m3"] == pytest.approx(v0) for r in rows)
    vols = np.array([r["volume_cells_m3"] for r in rows[1:]])  # cell_kind exists after the first P2G
    print(f"\nliquid-cell volume: start {v0:.3e} m^3, min {vols.min():.3e}, max {vols.max():.3e}")
    assert vols[0] == pytest.approx(v0, rel=0.25)  # jittered particles may reach one cell further
    assert np.all(np.abs(vols / v0 - 1.0) < 0.5)  # a splashing front occupies more cells, never vanishes
    x = live(sim, "particle_x")
    assert np.all(x >= 0.0) and np.all(x <= 0.1)
    assert np.all(np.isfinite(live(sim, "particle_v")))


def test_no_liquid_particle_ends_inside_a_solid(device):
    """Dam break onto a solid block (SOLID particles): the liquid flows over it, never into it."""
    solid_box = ((0.10, 0.0, 0.0), (0.14, 0.04, H))
    doc = flip_document(shape=(24, 16, 1), cell_size=H, dt=0.004, steps=50, device=device,
                        liquid=[((0, 0, 0), (0.06, 0.12, H))], solid=[solid_box], observers=[MONITOR])
    sim, s = run(doc)
    phase = live(sim, "particle_phase")
    x = live(sim, "particle_x")
    kind = sim.state.cell_kind.numpy()
    solid_cells = kind == int(SOLID_CELL)
    assert solid_cells[10:14, 0:4, 0].all() and solid_cells.sum() == 16
    liquid = phase != int(SOLID)
    idx = np.floor(x[liquid] / H).astype(int)
    assert not solid_cells[idx[:, 0], idx[:, 1], idx[:, 2]].any()
    assert s["advect/rk.stuck_in_solid"] == 0
    assert s["flip_monitor.front_m"] > 0.14  # the front got past the block
    np.testing.assert_array_equal(x[~liquid], sim.plan.builder._points(sim.state.grid)[1].astype(np.float32))


def test_outflow_through_open_floor_is_removed_and_counted(device):
    doc = flip_document(shape=(8, 16, 1), cell_size=H, dt=0.004, steps=60, device=device,
                        liquid=[((0.02, 0.10, 0), (0.06, 0.14, H))], open_walls=["y-"], observers=[MONITOR])
    sim, s = run(doc)
    rows = sim.observers[0].rows
    n0 = rows[0]["particles"]
    assert all(r["particles"] + r["removed"] == n0 for r in rows)
    assert rows[-1]["particles"] == 0 and s["advect/rk.particles_removed"] == n0
    assert int(sim.state.particle_count.numpy()[0]) == 0


def test_wind_40_m_per_s_blows_drops_out(device):
    """Extreme wind on drops in a box open on x+ and y+: finite, drops accelerate downwind and leave, counted."""
    drops = [(0.02 + 0.01 * i, 0.08, 0.005) for i in range(5)]
    doc = flip_document(shape=(16, 16, 1), cell_size=H, dt=0.001, steps=40, device=device, drops=drops,
                        open_walls=["x+", "y+"], forces={"wind": (40.0, 0.0, 0.0), "wind_rate": 20.0},
                        advect_params={"max_speed": 50.0}, observers=[MONITOR])
    sim, s = run(doc)
    rows = sim.observers[0].rows
    assert all(r["particles"] + r["removed"] == 5 for r in rows)
    assert s["flip_monitor.max_speed_seen_m_per_s"] > 5.0
    assert rows[-1]["removed"] > 0
    assert np.all(np.isfinite(live(sim, "particle_x")))


def test_wind_profile_power_law_and_rate(device):
    """A uniform wind pushes a resting drop exactly as du/dt = k (U − u) (ballistic single drop)."""
    doc = flip_document(shape=(32, 8, 1), cell_size=H, dt=0.002, steps=10, device=device, drops=[(0.05, 0.04, 0.005)],
                        forces={"wind": (2.0, 0.0, 0.0), "wind_rate": 5.0, "gravity": (0.0, 0.0, 0.0)})
    sim, _ = run(doc)
    vx = live(sim, "particle_v")[0, 0]
    t = 10 * 0.002
    assert vx == pytest.approx(2.0 * (1.0 - math.exp(-5.0 * t)), rel=0.02)
    doc = flip_document(shape=(32, 8, 1), cell_size=H, dt=0.002, steps=10, device=device,
                        drops=[(0.05, 0.005, 0.005), (0.15, 0.065, 0.005)],
                        forces={"wind": (2.0, 0.0, 0.0), "wind_rate": 5.0, "gravity": (0.0, 0.0, 0.0),
                                "wind_profile": "power", "wind_reference_height": 0.065, "wind_exponent": 0.5})
    sim, _ = run(doc)
    low, high = live(sim, "particle_v")[:, 0]
    assert 0.0 < low < 0.5 * high


@pytest.mark.parametrize("scheme", ["rk2", "rk3"])
def test_single_particle_falls_and_lands(device, scheme):
    doc = flip_document(shape=(8, 16, 1), cell_size=H, dt=0.004, steps=60, device=device, drops=[(0.04, 0.12, 0.005)],
                        advect_params={"scheme": scheme}, observers=[{"name": "flip_monitor", "params": {"every": 1}}])
    sim, s = run(doc)
    x = live(sim, "particle_x")
    assert x.shape == (1, 3)
    assert 0.0 < x[0, 1] < 0.002  # resting on the floor, inside the domain
    t_fall = math.sqrt(2 * (0.12 - 0.005) / 9.81)  # free fall to the floor's last cell
    assert t_fall < 60 * 0.004
    rows = sim.observers[0].rows
    print("\n", [round(r["max_speed_m_per_s"], 3) for r in rows])
    assert s["flip_monitor.max_speed_seen_m_per_s"] == pytest.approx(9.81 * t_fall, rel=0.15)


def test_zero_particles_runs(device):
    doc = flip_document(shape=(8, 8, 1), cell_size=H, dt=0.01, steps=5, device=device, observers=[MONITOR])
    sim, s = run(doc)
    assert s["flip_monitor.particles"] == 0
    assert s["projection/pcg.liquid_cells"] == 0
    assert not sim.state.face_v.numpy().any()


def test_liquid_filled_box_stays_still(device):
    """Pure Neumann problem (no air): finite, converged, at rest."""
    doc = flip_document(shape=(8, 8, 1), cell_size=H, dt=0.01, steps=20, device=device,
                        liquid=[((0, 0, 0), (0.08, 0.08, H))], observers=[MONITOR])
    sim, s = run(doc)
    assert s["projection/pcg.liquid_cells"] == 64
    assert s["flip_monitor.max_speed_seen_m_per_s"] < 1e-3
    assert np.all(np.isfinite(sim.state.cell_p.numpy()))
    assert s["flip_monitor.particles"] == 256


def test_paper_dt_one_second_with_substeps(device):
    """The paper's dt = 1 s, split into CFL-sized substeps: a 2-D dam break completes, finite, conserved."""
    doc = flip_document(shape=(16, 8, 1), cell_size=0.05, dt=1.0, substeps=25, steps=2, device=device,
                        liquid=[((0, 0, 0), (0.2, 0.3, 0.05))], advect_params={"max_speed": 5.0},
                        observers=[MONITOR])
    sim, s = run(doc)
    assert s["advect/rk.inner_steps"] == 4
    assert s["flip_monitor.liquid_particles"] == 4 * 6 * 4
    assert np.all(np.isfinite(live(sim, "particle_x")))


def test_too_large_substep_is_a_clear_config_error():
    doc = flip_document(shape=(16, 8, 1), cell_size=0.05, dt=1.0, substeps=1, steps=1, device="cpu",
                        liquid=[((0, 0, 0), (0.2, 0.3, 0.05))])
    with pytest.raises(ConfigError) as exc:
        simulate(doc)
    msg = str(exc.value)
    assert "pipeline[4]" in msg and "simulation.substeps" in msg and "max_speed" in msg


@pytest.mark.parametrize("slot,params,needle", [
    ("g2p", {"flip_ratio": 1.5}, "flip_ratio"),
    ("projection", {"tolerance": 0.0}, "tolerance"),
    ("forces", {"wind": (300.0, 0.0, 0.0)}, "wind"),
    ("p2g", {"open_walls": ["top"]}, "open_walls"),
])
def test_bad_parameters_name_themselves(slot, params, needle):
    doc = tank("cpu", steps=1)
    for st in doc["pipeline"]:
        if st["slot"] == slot:
            st["params"].update(params)
    with pytest.raises(ConfigError) as exc:
        simulate(doc)
    assert needle in str(exc.value)


def test_liquid_cells_follow_particles(device):
    sim, _ = run(tank(device, steps=1))
    kind = sim.state.cell_kind.numpy()[:, :, 0]
    assert np.all(kind[:, :8] == int(LIQUID)) and np.all(kind[:, 8:] == 0)


def test_tank_at_rest_3d_with_jitter(device):
    """10³ tank, jittered particles (not on the lattice), half full: settles without spurious flow."""
    doc = flip_document(shape=(10, 10, 10), cell_size=H, dt=0.005, steps=60, device=device, jitter=0.5,
                        liquid=[((0, 0, 0), (0.1, 0.05, 0.1))], observers=[MONITOR])
    sim, s = run(doc)
    rows = sim.observers[0].rows
    assert len(rows) == 13
    print(f"\n3-D jittered tank on {device}: largest speed {s['flip_monitor.max_speed_seen_m_per_s']:.3g} m/s")
    assert s["flip_monitor.max_speed_seen_m_per_s"] < 1e-4  # g·dt = 0.049 m/s: the kick is cancelled each substep
    assert s["flip_monitor.liquid_particles"] == 10 * 5 * 10 * 8


@pytest.mark.parametrize("viscosity", [0.0, 1.0])
def test_viscosity_decays_a_shear_mode_at_the_viscous_rate(device, viscosity):
    """u(y) = U cos(πy/L) in a long liquid layer (walls y± free-slip for u, x± open, no gravity): divergence-free,
    so only viscosity acts; away from the open ends the amplitude decays as exp(−ν k² t), k² the discrete
    eigenvalue of the mode. Measured on CPU: μ = 0 keeps 99.9 %, μ = 1 Pa·s within 0.8 % of the law."""
    L, U, dt, steps, n = 0.08, 0.01, 0.005, 40, 32
    doc = flip_document(shape=(n, 8, 1), cell_size=H, dt=dt, steps=steps, device=device,
                        liquid=[((0, 0, 0), (n * H, L, H))], open_walls=["x-", "x+"],
                        forces={"gravity": (0.0, 0.0, 0.0), "viscosity": viscosity}, g2p_params={"flip_ratio": 1.0})
    sim = simulate(doc)
    x = sim.state.particle_x.numpy()
    v = np.zeros_like(x)
    v[:, 0] = U * np.cos(np.pi * x[:, 1] / L)
    sim.state.particle_v.assign(v)
    sim.run(progress=False)
    xl, vl = live(sim, "particle_x"), live(sim, "particle_v")
    mid = (xl[:, 0] > 0.3 * n * H) & (xl[:, 0] < 0.7 * n * H)
    mode = np.cos(np.pi * xl[mid, 1] / L)
    amplitude = float((vl[mid, 0] * mode).sum() / (mode * mode).sum())
    nu = viscosity / sim.plan.context.materials.liquid.density
    k2 = 2.0 * (1.0 - math.cos(math.pi * H / L)) / H**2  # discrete Laplacian eigenvalue of cos(πy/L)
    expected = U * math.exp(-nu * k2 * dt * steps)
    print(f"\nμ = {viscosity} Pa·s on {device}: amplitude {amplitude:.6f} m/s, expected {expected:.6f} m/s")
    assert np.abs(vl[mid, 1]).max() < 0.01 * U
    assert amplitude == pytest.approx(expected, rel=0.03)


def test_builder_errors_and_2d_layer():
    bad = flip_document(shape=(8, 8, 1), cell_size=H, dt=0.01, steps=1, device="cpu", drops=[(0.5, 0.02, 0.005)],
                        capacity=4)
    with pytest.raises(ConfigError, match=r"scene.params.drops\[0\]"):
        simulate(bad)
    thin = flip_document(shape=(8, 8, 1), cell_size=H, dt=0.01, steps=1, device="cpu",
                         liquid=[((0, 0, 0.002), (0.04, 0.04, 0.003))])  # z extent inside the layer only
    assert thin["particles"]["capacity"] == 4 * 4 * 4


def test_p2g_weights_by_the_particle_mass_field(device):
    """Two drops in one cell, 1 kg at 1 m/s and 3 kg at rest: the faces get the mass-weighted 0.25 m/s."""
    doc = flip_document(shape=(4, 4, 1), cell_size=H, dt=0.001, steps=1, device=device,
                        drops=[(0.015, 0.015, 0.005), (0.015, 0.015, 0.005)], particle_mass=1.0,
                        p2g_params={"mass": "field"}, forces={"gravity": (0.0, 0.0, 0.0)})
    sim = simulate(doc)
    sim.state.particle_mass.assign(np.array([1.0, 3.0], np.float32))
    sim.state.particle_v.assign(np.array([[1.0, 0, 0], [0, 0, 0]], np.float32))
    sim.run(progress=False)
    u = sim.state.face_u_p2g.numpy()
    mark = sim.state.face_mark_u.numpy()
    assert u[1, 1, 0] == pytest.approx(0.25, rel=1e-5)  # (1 kg · 1 m/s + 3 kg · 0) / 4 kg, whatever the weights
    assert mark[1, 1, 0] == 1 and mark[0, 1, 0] == -1  # a liquid face; the closed x- wall's face is solid
    no_field = flip_document(shape=(4, 4, 1), cell_size=H, dt=0.001, steps=1, device="cpu",
                             drops=[(0.015, 0.015, 0.005)], p2g_params={"mass": "field"})
    with pytest.raises(ConfigError, match="particle_mass"):
        simulate(no_field)


def test_liquid_list_kernels_loop_past_their_launch_size(device, monkeypatch):
    """The list kernels (forces, projection) launched with fewer threads than liquid cells give the same flow."""
    import glaze_flip.common as common

    def dam():
        doc = flip_document(shape=(32, 24, 1), cell_size=H, dt=0.004, steps=5, device=device,
                            liquid=[((0, 0, 0), (0.16, 0.24, H))], forces={"viscosity": 0.5})
        sim = simulate(doc)
        s = sim.run(progress=False)
        return s, live(sim, "particle_x")

    s_ref, x_ref = dam()
    monkeypatch.setattr(common, "MAX_LIST_THREADS", 256)
    s_small, x_small = dam()
    assert s_ref["projection/pcg.liquid_cells"] > 256
    assert np.abs(x_small - x_ref).max() < 1e-6
    assert s_small["projection/pcg.divergence_relative"] == pytest.approx(
        s_ref["projection/pcg.divergence_relative"], rel=0.05, abs=1e-7)


@pytest.mark.parametrize("transfer,flip_ratio,keeps", [("apic", None, 0.85), ("flip", 0.95, 0.85), ("flip", 0.0, None)])
def test_rotating_block_keeps_angular_momentum(device, transfer, flip_ratio, keeps):
    """A 12×12-cell liquid block spinning at 2 rad/s, no gravity, 40 steps (0.2 s): APIC and FLIP keep the angular
    momentum (measured on CPU: 0.888 and 0.886 of it), PIC loses it (0.567): the transfer choice is visible."""
    doc = flip_document(shape=(24, 24, 1), cell_size=H, dt=0.005, steps=40, device=device,
                        liquid=[((0.06, 0.06, 0), (0.18, 0.18, H))], transfer=transfer,
                        g2p_params={"flip_ratio": flip_ratio} if flip_ratio is not None else None,
                        forces={"gravity": (0.0, 0.0, 0.0)})
    sim = simulate(doc)
    r = sim.state.particle_x.numpy() - np.array([0.12, 0.12, 0.0])
    v = np.stack([-2.0 * r[:, 1], 2.0 * r[:, 0], np.zeros(len(r))], axis=1).astype(np.float32)
    sim.state.particle_v.assign(v)
    L0 = float((r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]).sum())
    sim.run(progress=False)
    x, v = live(sim, "particle_x"), live(sim, "particle_v")
    r = x - x.mean(axis=0)
    ratio = float((r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]).sum()) / L0
    print(f"\n{transfer} {flip_ratio} on {device}: angular momentum kept {ratio:.3f}")
    if keeps is not None:
        assert keeps < ratio <= 1.02
    else:
        assert ratio < 0.7


def test_absolute_tolerance_stops_cg_at_the_rms_divergence(device):
    doc = flip_document(shape=(24, 16, 1), cell_size=H, dt=0.004, steps=10, device=device,
                        liquid=[((0, 0, 0), (0.06, 0.12, H))],
                        projection_params={"tolerance": 1e-9, "absolute_tolerance": 0.01, "refinements": 0})
    _, s = run(doc)
    rms = s["projection/pcg.divergence_rms_per_s"]
    print(f"\nabsolute tolerance 0.01 1/s: RMS divergence {rms:.3g} 1/s after {s['projection/pcg.cg_iterations_last']} its")
    assert rms <= 0.011
    assert rms > 1e-4  # it stopped there, not at the (unreachable) relative tolerance
    assert s["projection/pcg.cg_iterations_last"] < 500
    assert s["projection/pcg.cg_converged_last"] == 1
    _, capped = run(flip_document(shape=(24, 16, 1), cell_size=H, dt=0.004, steps=3, device=device,
                                  liquid=[((0, 0, 0), (0.06, 0.12, H))],
                                  projection_params={"tolerance": 1e-9, "max_iterations": 3, "warm_start": False}))
    assert capped["projection/pcg.cg_iterations_last"] == 3 and capped["projection/pcg.cg_converged_last"] == 0


def test_full_tank_open_at_the_top_is_hydrostatic(device):
    """Liquid up to an open y+ wall: the wall is the free surface (q = 0 half a cell above the top cell's
    centre), nothing flows out, the pressure is hydrostatic."""
    doc = flip_document(shape=(8, 8, 1), cell_size=H, dt=0.005, steps=40, device=device,
                        liquid=[((0, 0, 0), (0.08, 0.08, H))], open_walls=["y+"], observers=[MONITOR])
    sim, s = run(doc)
    assert s["flip_monitor.removed"] == 0 and s["flip_monitor.particles"] == 256
    assert s["flip_monitor.max_speed_seen_m_per_s"] < 1e-4
    p = sim.state.cell_p.numpy()[4, :, 0]
    rho = sim.plan.context.materials.liquid.density
    expected = rho * 9.81 * (0.08 + 0.5 * H - (np.arange(8) + 0.5) * H)
    np.testing.assert_allclose(p, expected, rtol=1e-2)
