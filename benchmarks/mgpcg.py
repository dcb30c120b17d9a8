"""The cold pressure solve of the dam break under each multigrid configuration: iterations, history, launches, time.

The dam break of ``glaze bench`` (``glaze_flip.lab.dam_break_scene``: a ½×½×1 column in an n³ box, 8 particles per
liquid cell, FLIP + multigrid PCG, dt 2 ms) is built at each ``--sizes`` n and run ``--steps`` substeps; the
stages up to the projection then run once more (as ``glaze_lab.bench.solver_metrics`` does) and the system they
leave, A q = b on the liquid cells, is re-solved cold (q = 0) with each ``--configs`` configuration of the
preconditioner's cycle (``glaze_core.solvers.multigrid.Cycle``; ``jacobi-pcg``: the Jacobi preconditioner), to
‖r‖/‖b‖ ≤ ``--tolerance`` with no absolute stop and the projection's true-residual restart (``refinements``), as
the bench's cold solve. Per configuration:

- ``iterations`` (restart included) and ``relative_residual`` (‖r‖/‖b‖ at the end, the solver's ``stats()``);
- ``history``: ‖r‖/‖b‖ after each iteration (the recursive residual; from an eager run of the same launches that
  ``wp.capture_while`` replays, reading the loop flag and the residual after each iteration);
- ``launches_per_iteration``: ``wp.launch`` and ``wp.copy`` calls of one CG iteration (the preconditioner's
  cycle included), counted on the host; ``launches_setup``: those of one solve outside the loop;
- ``solve_ms``: wall time of one whole cold ``solve()`` (median of ``--repeats``, synchronised; on CUDA the solve
  captured once as a CUDA graph and replayed, as the bench does); ``solve_process_cpu_ms``: the process's CPU time
  over the same solve (on the CPU device Warp runs the kernels in this thread, so this is the solve's cost even
  on a machine shared with other work).

Progress is printed as it goes; every result is appended to ``--out`` (JSON) and to the CSV beside it.

    nice -n 10 python3 benchmarks/mgpcg.py --sizes 32,64 --device cpu --out /tmp/mgpcg.json
    python3 benchmarks/mgpcg.py --sizes 128 --device cuda:0 --repeats 10 --out results/mgpcg.json
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import statistics
import sys
import time
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "plugins"))

import warp as wp  # noqa: E402

from glaze_core.solvers.cg import BB, RR  # noqa: E402
from glaze_core.solvers.multigrid import Cycle, Multigrid  # noqa: E402

CONFIGS = {
    "jacobi-pcg": None,
    "J2/3-2-V-c4": Cycle(smoother="jacobi", omega=2 / 3, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=15),
    "J2/3-1-V-c4": Cycle(smoother="jacobi", omega=2 / 3, sweeps=1, shape="V", coarsest=4, coarsest_sweeps=15),
    "J0.8-2-V-c4": Cycle(smoother="jacobi", omega=0.8, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=15),
    "J2/3-2-W-c4": Cycle(smoother="jacobi", omega=2 / 3, sweeps=2, shape="W", coarsest=4, coarsest_sweeps=15),
    "J2/3-2-V-c2": Cycle(smoother="jacobi", omega=2 / 3, sweeps=2, shape="V", coarsest=2, coarsest_sweeps=15),
    "J2/3-2-V-c8": Cycle(smoother="jacobi", omega=2 / 3, sweeps=2, shape="V", coarsest=8, coarsest_sweeps=31),
    "RB1-1-V-c4": Cycle(smoother="rbgs", omega=1.0, sweeps=1, shape="V", coarsest=4, coarsest_sweeps=8),
    "RB1-2-V-c4": Cycle(smoother="rbgs", omega=1.0, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=8),
    "RB1-1-W-c4": Cycle(smoother="rbgs", omega=1.0, sweeps=1, shape="W", coarsest=4, coarsest_sweeps=8),
    "RB1.2-1-V-c4": Cycle(smoother="rbgs", omega=1.2, sweeps=1, shape="V", coarsest=4, coarsest_sweeps=8),
    "RB1-1-V-c2": Cycle(smoother="rbgs", omega=1.0, sweeps=1, shape="V", coarsest=2, coarsest_sweeps=4),
    "RB1-1-V-c4s2": Cycle(smoother="rbgs", omega=1.0, sweeps=1, shape="V", coarsest=4, coarsest_sweeps=2),
    "J0.75-2-V-c4": Cycle(smoother="jacobi", omega=0.75, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=15),
    "J0.85-2-V-c4": Cycle(smoother="jacobi", omega=0.85, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=15),
    "J0.9-2-V-c4": Cycle(smoother="jacobi", omega=0.9, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=15),
    "J0.8-3-V-c4": Cycle(smoother="jacobi", omega=0.8, sweeps=3, shape="V", coarsest=4, coarsest_sweeps=15),
    "J0.8-2-V-c4s5": Cycle(smoother="jacobi", omega=0.8, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=5),
    "J0.8-2-V-c2s3": Cycle(smoother="jacobi", omega=0.8, sweeps=2, shape="V", coarsest=2, coarsest_sweeps=3),
    "RB1-2-V-c4s2": Cycle(smoother="rbgs", omega=1.0, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=2),
    "RB1-2-V-c2s1": Cycle(smoother="rbgs", omega=1.0, sweeps=2, shape="V", coarsest=2, coarsest_sweeps=1),
    "RB1.1-2-V-c4s2": Cycle(smoother="rbgs", omega=1.1, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=2),
    "C2-V-c4s5": Cycle(smoother="chebyshev", sweeps=2, chebyshev_lower=1 / 3, coarsest=4, coarsest_sweeps=5),
    "C2l.25-V-c4s5": Cycle(smoother="chebyshev", sweeps=2, chebyshev_lower=0.25, coarsest=4, coarsest_sweeps=5),
    "C2l.5-V-c4s5": Cycle(smoother="chebyshev", sweeps=2, chebyshev_lower=0.5, coarsest=4, coarsest_sweeps=5),
    "C3-V-c4s5": Cycle(smoother="chebyshev", sweeps=3, chebyshev_lower=1 / 3, coarsest=4, coarsest_sweeps=5),
    "C1-V-c4s5": Cycle(smoother="chebyshev", sweeps=1, chebyshev_lower=1 / 3, coarsest=4, coarsest_sweeps=5),
    "C2-V-c4": Cycle(smoother="chebyshev", sweeps=2, chebyshev_lower=1 / 3, coarsest=4, coarsest_sweeps=15),
    "J0.9-2-V-c4s5": Cycle(smoother="jacobi", omega=0.9, sweeps=2, shape="V", coarsest=4, coarsest_sweeps=5),
    "C2-V-c4s3": Cycle(smoother="chebyshev", sweeps=2, coarsest=4, coarsest_sweeps=3),
    "C2-V-c4s1": Cycle(smoother="chebyshev", sweeps=2, coarsest=4, coarsest_sweeps=1),
    "C2-V-c8s5": Cycle(smoother="chebyshev", sweeps=2, coarsest=8, coarsest_sweeps=5),
    "C2-V-c8s9": Cycle(smoother="chebyshev", sweeps=2, coarsest=8, coarsest_sweeps=9),
    "C2-V-c2s2": Cycle(smoother="chebyshev", sweeps=2, coarsest=2, coarsest_sweeps=2),
    "C2-W-c4s5": Cycle(smoother="chebyshev", sweeps=2, shape="W", coarsest=4, coarsest_sweeps=5),
    "C2-V-c4s5-b1": Cycle(smoother="chebyshev", sweeps=2, coarsest=4, coarsest_sweeps=5, boundary_sweeps=1),
    "C2-V-c4s5-b2": Cycle(smoother="chebyshev", sweeps=2, coarsest=4, coarsest_sweeps=5, boundary_sweeps=2),
    "C2-V-c4s5-b1all": Cycle(smoother="chebyshev", sweeps=2, coarsest=4, coarsest_sweeps=5, boundary_sweeps=1,
                             boundary_levels=99),
    "C2-V-c4s5-b2all": Cycle(smoother="chebyshev", sweeps=2, coarsest=4, coarsest_sweeps=5, boundary_sweeps=2,
                             boundary_levels=99),
    "default": Cycle(),
}
"""Named configurations of the study (``--configs``); J/RB/C: Jacobi / red-black Gauss–Seidel / Chebyshev-weighted
Jacobi, then ω (C: ``l`` the lower end of the damped interval when not 1/3), sweeps before (and after) the coarse
correction, V/W, and the coarsest level's cells per axis (``s``: its sweeps when not the usual; ``b``: boundary
Gauss–Seidel sweeps on level 0, ``all``: on every level above the coarsest)."""


@contextlib.contextmanager
def counting_launches():
    """Count ``wp.launch`` and ``wp.copy`` calls within the block (``counter[0]``)."""
    counter = [0]
    launch, copy = wp.launch, wp.copy

    def counted(original):
        def call(*args, **kwargs):
            counter[0] += 1
            return original(*args, **kwargs)
        return call

    wp.launch, wp.copy = counted(launch), counted(copy)
    try:
        yield counter
    finally:
        wp.launch, wp.copy = launch, copy


def dam_break_system(n: int, device: str, steps: int):
    """The dam break at n³ after ``steps`` substeps, its projection's system rebuilt: (sim, projection stage)."""
    from glaze_core import simulate
    from glaze_flip.lab import dam_break_scene

    scene = dam_break_scene(n, device, preconditioner="multigrid")
    doc = scene.doc
    doc["simulation"]["steps"] = max(steps, 1)
    sim = simulate(doc)
    for _ in range(steps):
        sim.step()
    k = next(i for i, s in enumerate(sim.stages) if s.slot == "projection")
    with wp.ScopedDevice(sim.device):
        for st in sim.stages[: k + 1]:  # b is scratch: rebuild the system the projection solves
            st.step(sim.state)
    wp.synchronize_device(sim.device)
    return sim, sim.stages[k]


def run_config(sol, name: str, cycle, b, tolerance: float, repeats: int, log) -> dict:
    """Cold solves of the system (b restored each time) with one preconditioner configuration."""
    dev = sol.device
    sol.pre = None if cycle is None else Multigrid(sol.sys, dev, None, cycle)
    if cycle is None and not sol.sys.stored:  # Jacobi needs the stored diagonal the multigrid dropped
        sol.sys.stored = 1
        sol.sys.diag = wp.zeros(sol.sys.size, dtype=wp.float32, device=dev)
    if cycle is not None:
        sol.sys.stored = 0
    sol.rel2, sol.abs2 = tolerance**2, 0.0

    def reset():
        wp.copy(sol.b, b)
        sol.x.zero_()

    # eager run with the history: the launches capture_while replays, the loop flag and residual read per iteration
    reset()
    history, restarts = [], []
    t0 = time.perf_counter()
    with counting_launches() as setup:
        sol.sys.prepare()
        if sol.pre is not None:
            sol.pre.prepare()
    per_iteration = None
    restart_at = []
    for restart in range(1 + sol.refinements):
        restart_at.append(len(history))
        with counting_launches() as c:
            sol._start(restart)
        setup[0] += c[0]
        s = sol.scal.numpy()
        restarts.append(math.sqrt(max(float(s[RR]), 0.0) / float(s[BB])) if s[BB] > 0 else 0.0)
        while int(sol.active.numpy()[0]):
            with counting_launches() as c:
                sol._iterate()
            per_iteration = c[0]
            s = sol.scal.numpy()
            history.append(math.sqrt(max(float(s[RR]), 0.0) / float(s[BB])) if s[BB] > 0 else 0.0)
            log(f"    {name}: iteration {len(history)}: ‖r‖/‖b‖ = {history[-1]:.3e}")
    wp.synchronize_device(dev)
    eager_ms = 1e3 * (time.perf_counter() - t0)
    st_hist = sol.stats()

    graph = None
    if dev.is_cuda:
        reset()
        with wp.ScopedCapture(device=dev) as cap:
            sol.solve()
        graph = cap.graph
    times, cpu = [], []
    for _ in range(repeats):
        reset()
        wp.synchronize_device(dev)
        t0, c0 = time.perf_counter(), time.process_time()
        wp.capture_launch(graph) if graph is not None else sol.solve()
        wp.synchronize_device(dev)
        times.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
    st = sol.stats() if repeats else st_hist
    return {"config": name, "cycle": asdict(cycle) if cycle is not None else "jacobi preconditioner",
            "levels": len(sol.pre.levels) if sol.pre is not None else 0,
            "iterations": st["iterations"], "relative_residual": st["relative_residual"],
            "converged": st["converged"], "iterations_eager": st_hist["iterations"], "history": history,
            "true_residual_at_starts": restarts, "iterations_at_restart": restart_at,
            "launches_per_iteration": per_iteration, "launches_setup": setup[0],
            "solve_ms": statistics.median(times) if times else None, "solve_ms_all": times,
            "solve_process_cpu_ms": statistics.median(cpu) if cpu else None,
            "eager_with_history_ms": eager_ms, "cuda_graph": graph is not None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="32,64", help="n of the n³ boxes [cells]")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--steps", type=int, default=25,
                    help="substeps before the solve (the bench's cold solve follows its 5 + 20) [1]")
    ap.add_argument("--configs", default=",".join(c for c in CONFIGS if c != "jacobi-pcg"),
                    help=f"configurations, of: {', '.join(CONFIGS)}")
    ap.add_argument("--tolerance", type=float, default=1e-6, help="‖r‖/‖b‖ to reach [1]")
    ap.add_argument("--repeats", type=int, default=1, help="timed cold solves per configuration (median) [1]")
    ap.add_argument("--out", type=Path, default=Path("mgpcg.json"), help="JSON result (a .csv beside it)")
    a = ap.parse_args(argv)
    names = a.configs.split(",")
    bad = [c for c in names if c not in CONFIGS]
    if bad:
        ap.error(f"--configs: unknown configuration(s) {', '.join(bad)}; available: {', '.join(CONFIGS)}")

    def log(msg):
        print(msg, flush=True)

    wp.init()
    out = {"command": "python3 benchmarks/mgpcg.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "device": str(wp.get_device(a.device)), "device_name": wp.get_device(a.device).name,
           "tolerance": a.tolerance, "steps": a.steps, "results": []}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for n in (int(v) for v in a.sizes.split(",")):
        t0 = time.perf_counter()
        log(f"{n}³: building the dam break and running {a.steps} substeps on {a.device} ...")
        sim, proj = dam_break_system(n, a.device, a.steps)
        sol = proj.solver
        b = wp.clone(sol.b)
        unknowns = int(sol.sys.count.numpy()[0])
        log(f"{n}³: {unknowns} unknowns ({time.perf_counter() - t0:.1f} s)")
        with wp.ScopedDevice(sim.device):
            for name in names:
                t1 = time.perf_counter()
                r = run_config(sol, name, CONFIGS[name], b, a.tolerance, a.repeats, lambda m: None)
                r.update(n=n, unknowns=unknowns, wall_s=time.perf_counter() - t1)
                out["results"].append(r)
                starts = " ".join(f"{v:.1e}" for v in r["true_residual_at_starts"])
                log(f"{n}³ {name}: {r['iterations']} iterations (‖r‖/‖b‖ {r['relative_residual']:.2e}), "
                    f"{r['launches_per_iteration']} launches/iteration, solve {r['solve_ms'] or 0:.1f} ms "
                    f"({r['solve_process_cpu_ms'] or 0:.1f} ms CPU time); true residual at the starts {starts} "
                    f"(after {r['iterations_at_restart']} iterations); history "
                    + " ".join(f"{h:.1e}" for h in r["history"]))
                a.out.write_text(json.dumps(out, indent=1))
        del sim, proj, sol
    with a.out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["n", "unknowns", "config", "iterations", "relative_residual", "launches_per_iteration",
                    "solve_ms", "solve_process_cpu_ms", "device"])
        for r in out["results"]:
            w.writerow([r["n"], r["unknowns"], r["config"], r["iterations"], f"{r['relative_residual']:.3e}",
                        r["launches_per_iteration"], f"{r['solve_ms'] or 0:.2f}",
                        f"{r['solve_process_cpu_ms'] or 0:.2f}", out["device_name"]])
    log(f"wrote {a.out} and {a.out.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
