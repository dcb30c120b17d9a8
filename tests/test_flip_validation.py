"""FLIP validation: dam break vs Martin & Moyce (1952), and CPU/CUDA agreement (skipped without CUDA)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from glaze_core import simulate
from glaze_core.devices import available_devices
from glaze_flip.presets import flip_document

SCENE = Path(__file__).resolve().parents[1] / "plugins" / "glaze_flip" / "scenes" / "dam_break.toml"


@pytest.mark.slow
def test_dam_break_front_matches_martin_moyce(device, tmp_path):
    """The shipped example (2-D, h = a/16, 2048 particles, 200 steps): the front stays within 15 % (mean)
    and 20 % (worst point) of the measured one up to Z = 5. Measured on CPU: +11.3 % mean, 14.0 % worst
    (the simulation leads, as inviscid models do against this experiment's gate-opening delay)."""
    from glaze_flip import dam_break_front

    result = dam_break_front.main(["--device", device, "--out", str(tmp_path), "--no-plot"])
    dev = result["deviation_vs_a_2.25in"]
    print(f"\ndam break on {device}: {dev['points']} points, mean {100 * dev['mean_relative']:+.1f} %, "
          f"worst {100 * dev['max_abs_relative']:.1f} %")
    assert dev["points"] >= 4
    assert dev["mean_abs_relative"] < 0.15
    assert dev["max_abs_relative"] < 0.20
    assert (tmp_path / "front_vs_martin_moyce.csv").exists()


def _short_dam(device, **kw):
    return flip_document(shape=(24, 16, 1), cell_size=0.01, dt=0.004, steps=10, device=device,
                         liquid=[((0, 0, 0), (0.06, 0.12, 0.01))], solid=[((0.14, 0.0, 0.0), (0.18, 0.03, 0.01))],
                         **kw)


@pytest.mark.skipif(not any(d.startswith("cuda") for d in available_devices()), reason="no CUDA device")
@pytest.mark.parametrize("transfer", ["flip", "apic"])
def test_cpu_and_cuda_agree(transfer):
    """10 steps of a dam break onto a block: CUDA (graph and eager) vs CPU within 1 % of a cell.

    The kernels are the same; only the order of float atomics and reductions differs."""
    out = {}
    for name, device, graph in (("cpu", "cpu", False), ("cuda_graph", "cuda:0", True), ("cuda_eager", "cuda:0", False)):
        sim = simulate(_short_dam(device, transfer=transfer, cuda_graph=graph))
        sim.run(progress=False)
        out[name] = (sim.state.live_particles("particle_x"), sim.state.live_particles("particle_v"))
    x_cpu, v_cpu = out["cpu"]
    for name in ("cuda_graph", "cuda_eager"):
        x, v = out[name]
        assert x.shape == x_cpu.shape
        dx = np.abs(x - x_cpu).max()
        dv = np.abs(v - v_cpu).max()
        print(f"\n{transfer} {name} vs cpu: max |dx| = {dx:.2e} m, max |dv| = {dv:.2e} m/s")
        assert dx < 1e-4
        assert dv < 1e-2


def test_dam_break_scene_validates(glaze_cli):
    res = glaze_cli("validate", str(SCENE))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "p2g/flip" in res.stdout and "advect/rk" in res.stdout


def test_bench_flip_groups_quick(tmp_path):
    """The former ``benchmarks/bench_flip.py`` cases, now ``glaze bench`` groups of the flip plugin: a block falling
    onto a bar in an n³ and a (2n)³ box (same cells, same particles), and the dam break with Jacobi sweeps."""
    from glaze_lab import bench

    opt = bench.BenchOptions.quick(device="cpu", peer=False, steps=2, warmup=1,
                                   scenes=("falling_block", "falling_block_empty", "dam_break_jacobi"))
    rows = {r["scene"]: r for r in bench.run_bench(opt, tmp_path, log=lambda *_: None)["scenes"]}
    assert set(rows) == {"falling_block", "falling_block_empty", "dam_break_jacobi"}
    for r in rows.values():
        assert "error" not in r, r.get("traceback")
        assert r["ms_per_step_plain"] > 0 and r["finite"]
    small, big = rows["falling_block"], rows["falling_block_empty"]
    assert big["grid"] == [2 * g for g in small["grid"]] and big["particles_initial"] == small["particles_initial"]
    assert small["diagnostics"]["projection/pcg.liquid_cells"] > 0
    assert set(rows["dam_break_jacobi"]["stage_ms"]) == {"p2g/flip", "forces/gravity_wind", "projection/jacobi",
                                                         "g2p/flip", "advect/rk"}
