"""``glaze bench`` on the CPU at tiny sizes: well-formed, finite, self-consistent results (no timed assertions)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from glaze_core import simulate
from glaze_flip.lab import cube_scene, reorder_particles
from glaze_lab import cases
from glaze_lab import bench
from glaze_core.errors import GlazeError


def _finite_pos(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def quick_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    opt = bench.BenchOptions.quick(device="cpu", peer=False, particle_series=(500, 2000), grid_series=(8, 16),
                                   scenes=("paper_branch", "dam_break", "scale_particles", "scale_grid",
                                           "particle_order"))
    result = bench.run_bench(opt, out, log=lambda *_: None, command="pytest")
    return result, out


@pytest.mark.slow
def test_quick_bench_is_well_formed(quick_result):
    result, out = quick_result
    data = json.loads((out / "bench.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert data["device"] == "cpu" and data["warp"] == wp.__version__
    assert data["copy_bandwidth"]["verified"] and _finite_pos(data["copy_bandwidth"]["bandwidth_B_per_s"])
    names = [r["scene"] for r in data["scenes"]]
    assert names == ["paper_branch", "dam_break", "scale_particles_500", "scale_particles_2000", "scale_grid_8",
                     "scale_grid_16", "dam_break_shuffled", "dam_break_sorted", "dam_break_sort_every_1",
                     "dam_break_sort_every_10"]
    for r in data["scenes"]:
        assert "error" not in r, r.get("traceback")
        assert r["finite"], r["finite_message"]
        assert r["plain_mode"] == "eager"  # the CPU has no CUDA graphs
        for key in ("ms_per_step_plain", "ms_per_step_synchronised", "particle_steps_per_s"):
            assert _finite_pos(r[key]), (r["scene"], key)
        # every stage of the pipeline was timed
        assert list(r["stage_ms"]) == r["stages_in_order"] and all(_finite_pos(v) for v in r["stage_ms"].values())
        assert math.isclose(r["particle_steps_per_s"], r["particles_plain"] * 1e3 / r["ms_per_step_plain"],
                            rel_tol=1e-9)
        # both runs start from the same state and take the same steps (rain is seeded): same live count
        assert r["particles_plain"] == r["particles"]
        assert _finite_pos(r["ms_per_step_plain_batched"])
        m = r["memory"]
        assert m["allocated_bytes"] == m["particle_array_bytes"] + m["grid_array_bytes"] \
            == m["field_bytes"] + m["scratch_bytes"]
        assert m["scratch_bytes"] > 0  # the projection's solver vectors at least
        assert m["tracked_peak_bytes"] >= m["field_bytes"]  # the allocator saw at least the state
        assert _finite_pos(m["bytes_per_particle"]) and _finite_pos(m["bytes_per_cell"])
        assert r["cells"] == math.prod(r["grid"])
        for key in ("p2g/flip", "g2p/flip", "advect/rk"):
            bw = r["particle_bandwidth"][key]
            assert _finite_pos(bw["particle_bytes"]) and _finite_pos(bw["bandwidth_B_per_s"])
            assert math.isclose(bw["fraction_of_copy"], bw["bandwidth_B_per_s"]
                                / data["copy_bandwidth"]["bandwidth_B_per_s"], rel_tol=1e-9)
    paper = data["scenes"][0]
    assert {"emit/marshall_palmer", "p2g/flip", "exchange/fourier", "conduction/crank_nicolson", "projection/pcg",
            "sticking/paper", "freeze/heat_balance"} <= set(paper["stage_ms"])
    by = {r["scene"]: r for r in data["scenes"]}
    assert by["dam_break"]["particles"] == 8 * 8 * 16 * 8  # ½ × ½ × 1 of 16³ cells, 8 per cell
    assert by["dam_break_sort_every_1"]["particles"] == by["dam_break"]["particles"]  # sorting keeps them all
    assert by["scale_particles_500"]["particles"] == 8 * 4**3
    assert by["scale_grid_8"]["particles"] == by["scale_grid_16"]["particles"]  # same liquid, bigger box
    assert by["scale_grid_16"]["cells"] == 8 * by["scale_grid_8"]["cells"]
    tg = {t["target"]: t for t in data["targets"]}
    # issue 10's targets of these scenes: paper and dam-break ms, B/particle, B/cell, tracked peak, the three
    # particle kernels' bandwidth, the pressure solve's iterations and ms, the empty domain (no peer here)
    assert len(tg) == 11 and all(isinstance(t["met"], bool) and math.isfinite(t["value"]) for t in tg.values())
    solve = by["dam_break"]["solvers"]["projection/pcg"]
    assert solve["cold_tolerance"] == 1e-6 and solve["cold_relative_residual"] <= 1e-6
    assert tg["pressure solve, iterations to ‖r‖/‖b‖ ≤ 1e-06"]["value"] == solve["cold_iterations"]
    empty = tg["empty domain ×8 at the same liquid, added time (16³ vs 8³)"]
    assert math.isclose(empty["value"], by["scale_grid_16"]["ms_per_step_plain"] / by["scale_grid_8"]["ms_per_step_plain"]
                        - 1.0, rel_tol=1e-9)
    largest = by["dam_break"]["memory"]["largest_arrays"]
    assert {"field:particle_x", "field:face_u"} <= {a["array"] for a in largest}
    assert next(a for a in largest if a["array"] == "field:particle_x")["bytes_per_unit"] == 12.0  # vec3 of float32
    md = (out / "bench.md").read_text()
    for name in names:
        assert f"| {name} |" in md
    assert "peer not run" in md


def test_allocated_bytes_counts_fields_and_scratch():
    doc = cube_scene(cases, 8, 500, "cpu").doc
    sim = simulate(doc)
    m = bench.allocated_bytes(sim)
    size = lambda a: a.size * wp.types.type_size_in_bytes(a.dtype)  # noqa: E731
    fields = sum(size(a) for a in sim.state.fields.values()) + size(sim.state.particle_count)
    assert m["field_bytes"] == fields
    proj = next(s for s in sim.stages if s.slot == "projection")
    own = {a.ptr for a in bench.warp_arrays(proj)} - {a.ptr for a in sim.state.fields.values()}
    assert own and m["scratch_bytes"] >= sum(size(a) for a in bench.warp_arrays(proj) if a.ptr in own)


def test_reorder_particles_permutes_every_particle_field_alike():
    sim = simulate(cube_scene(cases, 8, 500, "cpu").doc)
    n = int(sim.state.particle_count.numpy()[0])
    x0 = sim.state.live_particles("particle_x").copy()
    sim.state.fields["particle_v"].assign(np.concatenate([x0, np.zeros((sim.state.capacity - n, 3))]).astype(np.float32))
    reorder_particles(sim, "shuffled", seed=1)
    x1, v1 = sim.state.live_particles("particle_x"), sim.state.live_particles("particle_v")
    assert not np.array_equal(x1, x0) and np.array_equal(x1, v1)  # moved, and v moved with x
    assert np.array_equal(np.unique(x1, axis=0), np.unique(x0, axis=0))
    reorder_particles(sim, "sorted")
    x2 = sim.state.live_particles("particle_x")
    g = sim.state.grid
    c = np.floor(x2 / g.cell_size).astype(int)
    flat = (c[:, 0] * g.shape[1] + c[:, 1]) * g.shape[2] + c[:, 2]
    assert np.all(np.diff(flat) >= 0) and np.array_equal(x2, sim.state.live_particles("particle_v"))


def test_copy_bandwidth_reads_back_what_it_copied():
    r = bench.measure_copy_bandwidth(wp.get_device("cpu"), 4, repeats=3)
    assert r["verified"] and r["bytes"] == 4 * 2**20 and _finite_pos(r["bandwidth_B_per_s"])


def test_peer_voxel_size_gives_the_particle_count():
    for n in (343, 9261, 19683, 4_173_281):
        vs, count = bench.peer_voxel_size(n)
        k = int(10.0 / vs)  # the example's own truncation
        assert (2 * k + 1) ** 3 == count == n


@pytest.mark.slow
def test_peer_runs_on_cpu():
    """Warp's APIC example at its smallest size (343 particles), in a subprocess, headless."""
    r = bench.run_peer(343, "cpu", warmup=1, steps=2, timeout_s=300)
    assert "skipped" not in r, r.get("skipped")
    assert r["particles"] == 343 and r["finite"] and not r["cuda_graph"]
    assert _finite_pos(r["ms_per_step"]) and _finite_pos(r["particle_steps_per_s"])


@pytest.mark.slow
def test_cli_bench_writes_and_prints_a_table(glaze_cli, tmp_path):
    res = glaze_cli("bench", "--quick", "--device", "cpu", "--no-peer", "--scenes", "dam_break,scale_grid",
                    "--sizes", "8,12", "--out", str(tmp_path / "b"))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert [r["scene"] for r in data["scenes"]] == ["dam_break", "scale_grid_8", "scale_grid_12"]
    assert data["command"].startswith("glaze bench")
    lines = res.stdout.strip().splitlines()
    table = [ln for ln in lines[-12:] if not ln.startswith("target:")][-3:]
    assert table[0].startswith("dam_break") and table[-1].startswith("scale_grid_12")
    assert lines[-1].startswith("target:")  # the targets come last


def test_full_size_bench_refuses_the_cpu():
    with pytest.raises(GlazeError, match="--quick"):
        bench.cli_main(Path("unused"), device="cpu", log=lambda *_: None)


def test_cli_bench_rejects_unknown_scene(glaze_cli, tmp_path):
    res = glaze_cli("bench", "--quick", "--scenes", "dam_brake", "--out", str(tmp_path / "b"))
    assert res.returncode == 2
    assert "dam_brake" in res.stderr and "paper_branch" in res.stderr
    assert not (tmp_path / "b").exists()


def test_summarize_prints_the_bench_table(quick_result, capsys):
    import importlib.util

    _, out = quick_result
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "summarize.py"
    spec = importlib.util.spec_from_file_location("glaze_bench_summarize", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(out)]) == 0
    text = capsys.readouterr().out
    assert "glaze bench on cpu" in text and "dam_break_sorted" in text and "target:" in text
    assert mod.main([str(out / "nothing-here")]) == 1
