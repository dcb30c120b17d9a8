"""FLIP benchmark: ms per substep (eager and CUDA graph) and per stage, on CUDA.

    python benchmarks/bench_flip.py --out results.json            # full set, on cuda:0
    python benchmarks/bench_flip.py --quick --device cpu --out q.json   # small smoke run (CPU ok)

Cases (grid n³, n = ``--n``, cell size 1/n m, dt = ``--dt``, one substep per step):

- ``dam_break``: a column 0.25 × 0.5 × 1 of the box (x × y × z), ``--ppa``³ particles per
  liquid cell (8 by default: ~2.1 M particles at n = 128).
- ``paper``: the paper's scene size: n³ grid, a liquid block of ~``--paper-particles``
  particles (20,000) falling onto a solid bar (a "branch", 2 × 2 cells × the z length, SOLID
  particles).
- ``paper_empty``: the ``paper`` liquid and bar (same cells, same particles) in a box of
  (2n)³ cells: the empty part of the domain grown ×8.
- ``dam_break_empty`` (only with ``--cases``): the dam-break column in a (2n)³ box.

Each case is run three times from the same initial state: eager (``cuda_graph = false``),
CUDA graph (the whole substep captured once, replayed), and with per-stage timing
(device-synchronised around every stage; slower in total). Each run does ``--warmup`` steps
(graph capture and module load happen there) and then ``--steps`` timed steps, ending with a
device synchronisation. The table gives the median ms per step of the timed steps, the
per-stage medians, the last CG iteration count and divergence, the device name and the
particle and liquid-cell counts; ``--out`` writes the same as JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import warp as wp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "plugins"))
sys.path.insert(0, str(ROOT))

from glaze_core import simulate  # noqa: E402
from glaze_flip.presets import flip_document  # noqa: E402


def case_document(case: str, n: int, ppa: int, paper_particles: int, dt: float, steps: int, device: str,
                  projection: str, transfer: str, graph: bool, timing: bool) -> dict:
    big = case.endswith("_empty")
    n_box = 2 * n if big else n
    h = 1.0 / n  # the same cell size in the big box: the liquid is the same, the box is 8× the cells
    L = n * h
    if case.startswith("dam_break"):
        liquid = [((0.0, 0.0, 0.0), (0.25 * L, 0.5 * L, L))]
        solid = []
    else:
        cells = max(1, paper_particles // ppa**3)
        side = max(1, round(cells ** (1.0 / 3.0)))
        depth = max(1, round(cells / side**2))
        c = 0.5 * L
        lo = (c - 0.5 * side * h, 0.55 * L, c - 0.5 * depth * h)
        liquid = [(lo, (lo[0] + side * h, lo[1] + side * h, lo[2] + depth * h))]
        solid = [((c - h, 0.4 * L, 0.0), (c + h, 0.4 * L + 2 * h, L))]
    return flip_document(shape=(n_box, n_box, n_box), cell_size=h, dt=dt, steps=steps, device=device,
                         liquid=liquid, solid=solid, particles_per_axis=ppa, transfer=transfer,
                         projection=projection, advect_params={"max_speed": 5.0}, cuda_graph=graph, timing=timing)


def run_mode(doc: dict, warmup: int, steps: int) -> dict:
    t0 = time.perf_counter()
    sim = simulate(doc)
    assemble_s = time.perf_counter() - t0
    dev = sim.device
    t0 = time.perf_counter()
    for _ in range(warmup):
        sim.step()
    wp.synchronize_device(dev)
    warmup_s = time.perf_counter() - t0
    per_step = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step()
        wp.synchronize_device(dev)
        per_step.append(time.perf_counter() - t0)
    diag = {}
    for st in sim.stages:
        for k, v in st.diagnostics(sim.state).items():
            diag[f"{st.key}.{k}"] = v
    return {"ms_per_step_median": 1e3 * statistics.median(per_step), "ms_per_step_min": 1e3 * min(per_step),
            "stage_ms": sim.stage_timing_ms(), "assemble_s": assemble_s, "warmup_s": warmup_s,
            "particles": int(sim.state.particle_count.numpy()[0]), "grid": list(sim.state.grid.shape),
            "diagnostics": diag}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="FLIP benchmark (ms per substep, eager vs CUDA graph, per stage)")
    ap.add_argument("--out", type=Path, default=Path("bench_flip.json"), help="JSON results file")
    ap.add_argument("--device", default=None, help="default cuda:0 (cpu only with --quick or --allow-cpu)")
    ap.add_argument("--n", type=int, default=128, help="cells per axis of the base grid")
    ap.add_argument("--ppa", type=int, default=2, help="particles per cell per axis (2 → 8 per cell)")
    ap.add_argument("--paper-particles", type=int, default=20_000, help="liquid particles of the paper case")
    ap.add_argument("--dt", type=float, default=0.002, help="substep length [s]")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per mode")
    ap.add_argument("--warmup", type=int, default=3, help="untimed steps first (compile, capture)")
    ap.add_argument("--cases", default="dam_break,paper,paper_empty",
                    help="comma list of dam_break, paper, paper_empty, dam_break_empty")
    ap.add_argument("--modes", default="eager,graph,stages", help="comma list of eager, graph, stages")
    ap.add_argument("--projections", default="pcg,jacobi", help="comma list of pcg, jacobi")
    ap.add_argument("--transfer", default="flip", choices=("flip", "apic"))
    ap.add_argument("--quick", action="store_true", help="n = 16, 2 timed steps, 1 warm-up (a smoke test)")
    ap.add_argument("--allow-cpu", action="store_true", help="run the full sizes on the CPU (slow)")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.steps, args.warmup, args.paper_particles = 16, 2, 1, 500
    wp.init()
    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    if device == "cpu" and not (args.quick or args.allow_cpu):
        ap.error("no CUDA device: this benchmark is meant for CUDA; use --quick (or --allow-cpu) to run on the CPU")
    dev = wp.get_device(device)
    info = {"device": device, "device_name": dev.name, "warp": wp.__version__, "python": platform.python_version(),
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}}
    if dev.is_cuda:
        try:
            drv, tk = wp.get_cuda_driver_version(), wp.get_cuda_toolkit_version()
            info["cuda_driver"] = list(drv) if drv else None
            info["cuda_toolkit"] = list(tk) if tk else None
            info["sm_count"] = dev.sm_count
            info["total_memory_GiB"] = round(dev.total_memory / 2**30, 1)
        except Exception as exc:  # informational only
            info["cuda_info_error"] = str(exc)
    results = []
    modes = [m for m in args.modes.split(",") if m]
    for case in [c for c in args.cases.split(",") if c]:
        for projection in [p for p in args.projections.split(",") if p]:
            row = {"case": case, "projection": projection}
            for mode in modes:
                graph = mode == "graph"
                if graph and not dev.is_cuda:
                    continue
                doc = case_document(case, args.n, args.ppa, args.paper_particles, args.dt, args.steps, device,
                                    projection, args.transfer, graph, mode == "stages")
                try:
                    r = run_mode(doc, args.warmup, args.steps)
                except Exception as exc:  # keep going: one failing mode must not lose the other numbers
                    row[mode] = {"error": f"{type(exc).__name__}: {exc}"}
                    print(f"  {case:16s} {projection:6s} {mode:6s} FAILED: {row[mode]['error']}", flush=True)
                    continue
                row.setdefault("particles", r["particles"])
                row.setdefault("grid", r["grid"])
                row[mode] = r
                print(f"  {case:16s} {projection:6s} {mode:6s} {r['ms_per_step_median']:9.3f} ms/step "
                      f"(assemble {r['assemble_s']:.1f} s, warm-up {r['warmup_s']:.1f} s)", flush=True)
            results.append(row)
    info["results"] = results
    print_table(info)
    args.out.write_text(json.dumps(info, indent=2, default=float))
    print(f"wrote {args.out}")
    return info


def print_table(info: dict) -> None:
    print(f"\nFLIP benchmark on {info['device']} ({info['device_name']}), Warp {info['warp']}")
    head = f"{'case':16s} {'proj':6s} {'grid':>13s} {'particles':>10s} {'liq cells':>9s} {'eager':>9s} " \
           f"{'graph':>9s} {'CG it':>6s} {'div rel':>8s}  stages (ms, synchronised)"
    print(head)
    print("-" * len(head))
    for row in info["results"]:
        ok = {m: r for m, r in row.items() if m in ("eager", "graph", "stages") and "error" not in r}
        if not ok:
            print(f"{row['case']:16s} {row['projection']:6s} every mode failed")
            continue
        row = {**{k: v for k, v in row.items() if k not in ("eager", "graph", "stages")}, **ok}
        any_mode = row.get("stages") or row.get("eager") or row.get("graph")
        d = any_mode["diagnostics"]
        proj = f"projection/{row['projection']}"
        cells = d.get(f"{proj}.liquid_cells", 0)
        its = d.get(f"{proj}.cg_iterations_last", d.get(f"{proj}.jacobi_iterations", ""))
        rel = d.get(f"{proj}.divergence_relative", float("nan"))
        eager = f"{row['eager']['ms_per_step_median']:9.3f}" if "eager" in row else f"{'-':>9s}"
        graph = f"{row['graph']['ms_per_step_median']:9.3f}" if "graph" in row else f"{'-':>9s}"
        stages = ""
        if "stages" in row:
            stages = " ".join(f"{k.split('/')[0]} {v:.3f}" for k, v in row["stages"]["stage_ms"].items())
        grid = "x".join(str(g) for g in row["grid"])
        print(f"{row['case']:16s} {row['projection']:6s} {grid:>13s} {row['particles']:>10d} {cells:>9d} {eager} "
              f"{graph} {its!s:>6s} {rel:8.1e}  {stages}")


if __name__ == "__main__":
    main()
