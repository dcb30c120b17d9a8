"""Thermal stages on every device: energy conservation, stability, accuracy against the exact disc solution."""

from __future__ import annotations

import numpy as np
import pytest

from glaze_core import ConfigError, simulate

from .conftest import small_disc


def _energy(sim) -> float:
    """Σ C_p (T_p − 273.15 K) + Σ C_c (T_c − 273.15 K) [J], in float64."""
    st, ex = sim.state, sim.stages[0]
    C_p = ex.C.numpy()[st.live_particles("particle_phase")].astype(np.float64)
    Tp = st.live_particles("particle_T").astype(np.float64) - 273.15
    Tc = st.cell_T.numpy().astype(np.float64) - 273.15
    return float(np.sum(C_p * Tp) + ex.C_cell * np.sum(Tc))


@pytest.mark.parametrize("dt", [1.0, 1.0e5])
def test_exchange_conserves_energy_and_is_monotone(device, dt):
    doc = small_disc(n=16, particles=200, steps=3, dt=dt)
    doc["simulation"]["device"] = device
    doc["pipeline"] = [{"slot": "exchange", "impl": "fourier"}]
    sim = simulate(doc)
    sim.state.cell_T_fixed.zero_()  # no reservoir: a closed system
    rng = np.random.default_rng(1)
    T0 = rng.uniform(250.0, 300.0, 200).astype(np.float32)
    T = sim.state.particle_T.numpy()
    T[:200] = T0
    sim.state.particle_T.assign(T)
    e0 = _energy(sim)
    sim.run(progress=False)
    Tp = sim.state.live_particles("particle_T")
    assert np.isfinite(Tp).all()
    scale = float(np.sum(sim.stages[0].C.numpy()[3] * np.abs(T0 - 273.15)))
    assert abs(_energy(sim) - e0) <= 1e-4 * scale
    assert Tp.min() >= 250.0 - 1e-3 and Tp.max() <= 300.0 + 1e-3
    assert np.std(Tp) < np.std(T0)  # heat really moved


def _disc_rmse(n: int, impl: str, device: str, dt: float = 10.0, steps: int = 40, **params) -> tuple[float, dict]:
    doc = small_disc(n=n, steps=steps, dt=dt, **params)
    doc["simulation"]["device"] = device
    doc["pipeline"][0]["impl"] = impl
    if impl == "explicit_euler":
        doc["pipeline"][0]["params"].pop("tolerance")
    doc["observers"] = [{"name": "disc_error", "params": {}}]
    sim = simulate(doc)
    summary = sim.run(progress=False)
    return summary["disc.rmse_cells_final_K"], summary


@pytest.mark.parametrize("impl", ["crank_nicolson", "backward_euler"])
def test_implicit_conduction_converges_second_order_in_space(device, impl):
    """Sub-cell held boundary: the grid method's error falls ~4x per halving of h."""
    coarse, _ = _disc_rmse(16, impl, device, dt=4.0, steps=100)
    fine, summary = _disc_rmse(32, impl, device, dt=4.0, steps=100)
    assert fine < 0.05  # K, on a 10 K contrast
    assert coarse / fine > 2.8
    key = f"conduction/{impl}.cg_iterations_last"
    assert 0 < summary[key] < 200


def test_subcell_boundary_beats_staircase(device):
    staircase, _ = _disc_rmse(32, "crank_nicolson", device, dt=4.0, steps=100, held_boundary="cell")
    subcell, _ = _disc_rmse(32, "crank_nicolson", device, dt=4.0, steps=100)
    assert staircase > 5 * subcell


def test_explicit_substeps_and_matches_implicit(device):
    err_explicit, summary = _disc_rmse(24, "explicit_euler", device, dt=40.0, steps=10, held_boundary="cell")
    assert summary["conduction/explicit_euler.substeps"] > 1  # 40 s is beyond its limit here
    err_cn, _ = _disc_rmse(24, "crank_nicolson", device, dt=40.0, steps=10, held_boundary="cell", rannacher_steps=0)
    assert abs(err_explicit - err_cn) < 0.05


def test_explicit_refuses_beyond_limit_when_asked():
    doc = small_disc(n=24, dt=40.0)
    doc["pipeline"][0] = {"slot": "conduction", "impl": "explicit_euler", "params": {"beyond_limit": "refuse"}}
    with pytest.raises(ConfigError, match=r"pipeline\[0\].*stability limit"):
        simulate(doc)


@pytest.mark.parametrize("impl", ["crank_nicolson", "backward_euler"])
def test_implicit_stable_at_huge_dt(device, impl):
    doc = small_disc(n=16, steps=5, dt=1.0e6)
    doc["simulation"]["device"] = device
    doc["pipeline"][0]["impl"] = impl
    sim = simulate(doc)
    free = sim.state.cell_T_fixed.numpy() == 0
    norms = []
    for _ in range(5):
        norms.append(np.linalg.norm(sim.state.cell_T.numpy()[free] - 273.15))
        sim.step()
    T = sim.state.cell_T.numpy()
    assert np.isfinite(T).all()
    assert all(b <= a * (1 + 1e-4) for a, b in zip(norms, norms[1:]))  # A-stable: no growth
    if impl == "backward_euler":  # L-stable and monotone: straight to the steady state
        assert np.abs(T - 273.15).max() < 1e-2


def test_particles_follow_exact_solution(device):
    """Particle + grid method: particles track the exact solution within the paper's error level."""
    doc = small_disc(n=32, particles=400, steps=60, dt=20.0)
    doc["simulation"]["device"] = device
    doc["observers"] = [{"name": "disc_error", "params": {}}]
    summary = simulate(doc).run(progress=False)
    # K on a 10 K contrast; measured 0.32 K (CPU, 32², 400 particles), largest near the held boundary
    assert summary["disc.rmse_particles_final_K"] < 0.6
    assert summary["disc.rmse_cells_final_K"] < 0.3  # measured 0.14 K (CPU, 32², 400 particles)


def test_multigrid_preconditioner_gives_the_same_disc_in_fewer_iterations(device):
    """Backward Euler at dt·a/h² ≈ 14 (dt = 1000 s on 32²): the multigrid-preconditioned CG reaches the same
    temperatures as the Jacobi one (both to ‖r‖/‖b‖ ≤ 1e-6) in fewer iterations."""
    runs = {pre: _disc_rmse(32, "backward_euler", device, dt=1000.0, steps=3, preconditioner=pre)
            for pre in ("jacobi", "multigrid")}
    its = {pre: s["conduction/backward_euler.cg_iterations_last"] for pre, (_, s) in runs.items()}
    print(f"\nbackward Euler, 32², dt·a/h² large: rmse {runs['jacobi'][0]:.4g} / {runs['multigrid'][0]:.4g} K, "
          f"iterations {its}")
    assert runs["multigrid"][0] == pytest.approx(runs["jacobi"][0], rel=1e-3, abs=1e-4)
    assert its["multigrid"] < its["jacobi"] / 2


def test_conduction_in_held_air_has_no_rows(device):
    """Every cell held (a scene's ``hold_air``): conduction lists no rows, solves nothing and leaves T as it was."""
    from .test_ice_stages import placed

    sim = placed(device, [(0.008, 0.008, 0.008)], ["supercooled"], hold_air=True,
                 stages=[("conduction", "crank_nicolson", {"preconditioner": "multigrid"})])
    T0 = sim.state.cell_T.numpy().copy()
    sim.run(progress=False)
    cond = sim.stages[0]
    assert int(cond.system.count.numpy()[0]) == 0
    assert cond.diagnostics(sim.state)["cg_iterations_last"] == 0
    np.testing.assert_array_equal(sim.state.cell_T.numpy(), T0)


def test_implicit_conduction_rows_follow_the_change(monkeypatch):
    """A hot spot in uniform (partly held) medium: the rows follow the cells whose temperature changes, and the result
    and the held cells' heat match a solve on every free cell to the CG's tolerance."""
    import glaze_thermal.conduction as conduction

    def run(follow: bool):
        if not follow:
            monkeypatch.setattr(conduction, "band_tiles", lambda s: 1000)  # a band wider than the grid: every row
        doc = small_disc(n=128, steps=1, dt=1.0)
        sim = simulate(doc)
        cond = next(s for s in sim.stages if s.slot == "conduction")
        a = cond.s * sim.state.grid.cell_size**2 / 1.0
        doc["simulation"].update(dt=0.2 * sim.state.grid.cell_size**2 / a, steps=4)  # s = dt·a/h² = 0.2
        sim = simulate(doc)
        cond = next(s for s in sim.stages if s.slot == "conduction")
        T = np.full(sim.state.grid.shape, 270.0, np.float32)
        T[62:65, 62:65, 0] = 280.0
        sim.state.cell_T.assign(T)
        sim.run(progress=False)
        rows = int(cond.system.count.numpy()[0])
        return sim.state.cell_T.numpy(), float(cond.reservoir.numpy()[0]), rows, cond

    T_f, q_f, rows_f, cond_f = run(True)
    T_a, q_a, rows_a, cond_a = run(False)
    assert cond_f.active is not None and cond_a.active is None
    assert rows_f < rows_a / 4  # the band around the spot, not the disc
    assert np.abs(T_f - T_a).max() <= 2e-5  # float32 at 270 K: 3e-5 per ulp
    assert (T_a != 270.0).sum() > 9  # heat really spread
    assert q_f == pytest.approx(q_a, rel=1e-3, abs=1e-9)


def test_particle_method_converges_at_first_order():
    """The shipped disc_particles scene refined from 25² to 50² cells (dt ∝ h, to τ = 0.1): the particles' RMSE
    halves (measured 0.339 → 0.163 K, order 1.06, CPU). The old scene (the cells conducting with 0.539 W/(m·K),
    the exact solution using 1.349e-7 m²/s) gives 0.403 → 0.239 K here (order 0.75) and fails."""
    from glaze_disc.convergence import BOX, documents, order, refined, run

    doc = documents()["particles"]
    err = [run(refined(doc, n), "cpu", timing=False)[0]["disc.rmse_particles_final_K"] for n in (25, 50)]
    p = order(np.array([BOX / 25, BOX / 50]), np.array(err))
    assert 0.8 < p < 1.3, (err, p)
    assert err[1] < 0.2, err
