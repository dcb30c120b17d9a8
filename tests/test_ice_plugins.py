"""Scene builders (cylinder, forked branch, OBJ mesh) and the third-party law package."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import ConfigError, SceneBuilderAPI, simulate
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER
from glaze_ice import geometry

from .test_ice_validation import ice_positions, small_branch


def solids(sim):
    st = sim.state
    return st.live_particles("particle_x")[st.live_particles("particle_phase") == SOLID]


def test_cylinder_surface_is_at_the_nominal_radius(device):
    r_d = 5e-4
    sim = (SceneBuilderAPI(dt=0.01, steps=0, grid=(10, 10, 4), cell_size=0.004, device=device,
                           origin=(-0.02, -0.02, 0.0))
           .particles(20000, r_d).scene("cylinder", centre=(0.0, 0.0), radius=0.01, layers=2).build())
    x = solids(sim)
    rho = np.hypot(x[:, 0], x[:, 1])
    assert rho.max() == pytest.approx(0.01 - r_d, rel=1e-6)
    assert rho.min() == pytest.approx(0.01 - 3 * r_d, rel=1e-6)
    assert x[:, 2].min() > 0 and x[:, 2].max() < 0.016
    m = sim.state.live_particles("particle_mass")
    assert np.allclose(m, 700.0 * 4 / 3 * math.pi * r_d**3)  # materials.solid: green wood


def test_forked_branch_covers_every_polyline():
    r_d, R = 5e-4, 4e-3
    fork = [[(0.0, 0.0, 0.0), (0.03, 0.01, 0.0)], [(0.03, 0.01, 0.0), (0.06, 0.03, 0.0)],
            [(0.03, 0.01, 0.0), (0.06, -0.005, 0.0)]]
    p = geometry.sample_polyline([np.asarray(q) for q in fork], R, r_d, 2 * r_d, layers=0)
    d = geometry.distance_to_polyline(p, np.asarray(fork[0]))
    for q in fork[1:]:
        d = np.minimum(d, geometry.distance_to_polyline(p, np.asarray(q)))
    assert d.max() <= R - r_d + 1e-9
    for q in fork:  # points all along each limb
        dq = geometry.distance_to_polyline(p, np.asarray(q))
        near = p[dq < 0.5 * R]
        t = (near - q[0]) @ (np.subtract(q[1], q[0])) / np.sum(np.subtract(q[1], q[0]) ** 2)
        assert t.min() < 0.1 and t.max() > 0.9
    # no two samples closer than half the spacing
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(p).query(p, k=2)
    assert dist[:, 1].min() >= 0.5 * 2 * r_d - 1e-12


def test_mesh_builder_samples_the_shipped_obj(device):
    r_d = 5e-4
    sim = (SceneBuilderAPI(dt=0.01, steps=0, grid=(14, 6, 6), cell_size=0.004, device=device,
                           origin=(-0.008, -0.012, -0.012))
           .particles(20000, r_d).scene("mesh", path="twig.obj").build())
    x = solids(sim)
    V, F = geometry.read_obj(geometry.__file__.replace("geometry.py", "data/twig.obj"))
    assert len(x) > 500
    assert np.all(x >= V.min(0) - 1e-9) and np.all(x <= V.max(0) + 1e-9)
    inside = geometry.inside_mesh(np.array([[0.02, 0.0, 0.0], [0.02, 0.0, 0.006]]) + 1e-7, V, F)
    assert inside.tolist() == [True, False]


def test_mesh_builder_names_a_missing_file():
    with pytest.raises(ConfigError, match="scene.params.path"):
        (SceneBuilderAPI(dt=0.01, steps=0, grid=(4, 4, 4), cell_size=0.004, device="cpu")
         .particles(100, 5e-4).scene("mesh", path="no-such.obj").build())


def test_third_party_law_package_is_selected_from_a_config(glaze_cli):
    """examples/glaze-example-law, installed as its own distribution, provides sticking/capillary and
    freeze/nucleation; selected by name they run and change the result."""
    r = glaze_cli("plugins")
    assert "glaze-example-law" in r.stdout and "sticking/capillary" in r.stdout and "freeze/nucleation" in r.stdout
    changes = {"pipeline.3.params.H_f": 1200.0}  # ~0.1 s attached at the time-lapse x60
    base = simulate(small_branch(steps=300, **changes))
    base.run(progress=False)
    sim = simulate(small_branch(steps=300, **{"pipeline.2.impl": "capillary", "pipeline.2.params": {},
                                              "pipeline.3.impl": "nucleation",
                                              "pipeline.3.params": {"preset": "paper", "H_f": 1200.0,
                                                                    "contact_distance": 3.0}}))
    sim.run(progress=False)
    assert type(sim.stages[2]).__module__ == "glaze_example_law"
    assert type(sim.stages[3]).__module__ == "glaze_example_law"
    _, m0 = ice_positions(base)
    _, m1 = ice_positions(sim)
    assert m1.sum() > 0 and abs(m1.sum() / m0.sum() - 1.0) > 0.05


def test_preview_and_ledger_observers_write_files(tmp_path):
    doc = small_branch(steps=40)
    doc["observers"] = [
        {"name": "ice_preview", "params": {"every": 20, "directory": str(tmp_path / "png"), "prefix": "b"}},
        {"name": "ice_ledger", "params": {"every": 10, "csv": str(tmp_path / "ledger.csv")}},
    ]
    sim = simulate(doc)
    summary = sim.run(progress=False)
    pngs = sorted(p.name for p in (tmp_path / "png").glob("*.png"))
    assert pngs == ["b_000000.png", "b_000020.png", "b_000040.png", "b_ledger.png", "b_montage.png"]
    assert all((tmp_path / "png" / p).stat().st_size > 5000 for p in pngs)
    rows = (tmp_path / "ledger.csv").read_text().splitlines()
    assert rows[0].startswith("step,time_s,emitted_kg,liquid_kg,ice_kg,removed_kg,residual_kg") and len(rows) == 6
    assert abs(summary["ledger.max_abs_residual_kg"]) < 1e-9


def test_rain_warms_into_water_with_the_thermal_exchange(device):
    """exchange/fourier (glaze_thermal) + freeze: a free supercooled drop in +2 °C air becomes WATER
    once its temperature passes T_m, and ice melts there."""
    r_d = 5e-4
    sim = (SceneBuilderAPI(dt=0.05, steps=0, grid=(4, 4, 4), cell_size=0.004, device=device)
           .particles(4, r_d)
           .scene("placed", T_air=275.15, positions=[(0.006, 0.006, 0.006), (0.01, 0.01, 0.01)],
                  phases=["supercooled", "ice"], temperatures=[268.15, 268.15])
           .stage("exchange", "fourier").stage("freeze", "heat_balance").build())
    seen = []
    for _ in range(400):
        sim.step()
        seen.append(sim.state.live_particles("particle_phase").copy())
    seen = np.asarray(seen)
    T = sim.state.live_particles("particle_T")
    assert seen[0, 0] == SUPERCOOLED and seen[-1, 0] == WATER and T[0] > 273.15  # supercooled -> water
    assert seen[-1, 1] == WATER  # the ice warmed to T_m, took up m·L_f and melted
    assert (seen[:, 1] == ICE).sum() > 10  # ... but only after holding at T_m for a while
