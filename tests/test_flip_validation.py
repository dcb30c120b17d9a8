"""FLIP validation: dam break vs Martin & Moyce (1952), and CPU/CUDA agreement (skipped without CUDA)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from glaze_core import simulate
from glaze_core.devices import available_devices
from glaze_flip.presets import flip_document

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "dam_break"


def _plot_front():
    spec = importlib.util.spec_from_file_location("dam_break_plot_front", EXAMPLE / "plot_front.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_dam_break_front_matches_martin_moyce(device, tmp_path):
    """The shipped example (2-D, h = a/16, 2048 particles, 200 steps): the front stays within 15 % (mean)
    and 20 % (worst point) of the measured one up to Z = 5. Measured on CPU: +11.3 % mean, 14.0 % worst
    (the simulation leads, as inviscid models do against this experiment's gate-opening delay)."""
    mod = _plot_front()
    result = mod.main(["--device", device, "--out", str(tmp_path), "--no-plot"])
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
    res = glaze_cli("validate", str(EXAMPLE / "dam_break.toml"))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "p2g/flip" in res.stdout and "advect/rk" in res.stdout


def test_benchmark_quick_mode_writes_its_table_and_json(tmp_path):
    """``benchmarks/bench_flip.py --quick`` (what the lead's GPU run exercises at full size) on the CPU."""
    spec = importlib.util.spec_from_file_location("bench_flip", EXAMPLE.parents[1] / "benchmarks" / "bench_flip.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "quick.json"
    info = mod.main(["--quick", "--device", "cpu", "--out", str(out), "--cases", "paper,paper_empty",
                     "--projections", "pcg,jacobi"])
    import json

    saved = json.loads(out.read_text())
    assert saved["device"] == "cpu" and len(saved["results"]) == 4
    for row in info["results"]:
        assert "error" not in row.get("eager", {}) and "error" not in row.get("stages", {})
        d = row["stages"]["diagnostics"]
        proj = f"projection/{row['projection']}"
        assert d[f"{proj}.liquid_cells"] > 0
        assert row["eager"]["ms_per_step_median"] > 0
        assert set(row["stages"]["stage_ms"]) == {"p2g/flip", "forces/gravity_wind", proj, "g2p/flip", "advect/rk"}
    small, big = (r for r in info["results"] if r["projection"] == "pcg")
    assert big["grid"] == [2 * g for g in small["grid"]] and big["particles"] == small["particles"]
