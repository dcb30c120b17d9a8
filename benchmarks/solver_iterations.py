"""Pressure-solve iteration counts of the dam break against the grid size, Jacobi-PCG vs MGPCG.

The dam break of ``glaze bench`` (a ½×½×1 column in an n³ box, 8 particles per liquid
cell, FLIP, dt 2 ms) is run for ``--steps`` substeps with each preconditioner; after each
step the projection's CG iterations (restart included) and its relative residual are
read. Tolerance 1e-6 on ‖r‖/‖b‖ (issue 10's target) and no absolute stop, cold start
(``warm_start = false``) so the count measures the solver, not the warm start.

    python benchmarks/solver_iterations.py --sizes 16,32,64 --steps 3 --device cpu

With ``--study``: instead, the projection trials of ``glaze study``'s 2-D dam break (Martin
& Moyce 1952) with the Jacobi and the multigrid preconditioner forced, at ``--tolerances``:
cost (wall s, ms/step), front deviation, divergence left and CG iterations.
"""

from __future__ import annotations

import argparse
import json
import time

from glaze_core import simulate
from glaze_flip.presets import flip_document


def dam_break(n: int, device: str, preconditioner: str, warm: bool) -> dict:
    h = 1.0 / n
    return flip_document(shape=(n, n, n), cell_size=h, dt=2.0e-3, steps=1, device=device,
                         liquid=[((0.0, 0.0, 0.0), (0.5, 0.5, 1.0))], particles_per_axis=2, projection="pcg",
                         capacity=2 * n**3,  # 8 particles in each of the column's n³/4 cells
                         projection_params={"preconditioner": preconditioner, "tolerance": 1e-6,
                                            "absolute_tolerance": 0.0, "max_iterations": 2000, "warm_start": warm},
                         advect_params={"max_speed": 5.0})


def measure(n: int, device: str, preconditioner: str, steps: int, warm: bool) -> dict:
    sim = simulate(dam_break(n, device, preconditioner, warm))
    proj = next(s for s in sim.stages if s.slot == "projection")
    its, rel, secs = [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step()
        secs.append(time.perf_counter() - t0)
        st = proj.solver.stats()
        its.append(st["iterations"])
        rel.append(st["relative_residual"])
    return {"n": n, "preconditioner": preconditioner, "liquid_cells": int(proj.count.numpy()[0]),
            "iterations": its, "relative_residual": rel, "step_s": secs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="16,32")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--warm", action="store_true", help="warm-start from the last pressure")
    ap.add_argument("--study", action="store_true", help="the study's dam-break projection trials instead")
    ap.add_argument("--tolerances", default="1e-3,1e-5,1e-7")
    a = ap.parse_args()
    if a.study:
        from glaze_flip.lab import dam_break_trials
        from glaze_lab import cases

        tols = [float(t) for t in a.tolerances.split(",")]
        for t in dam_break_trials(cases, a.device, False, tuple(f"{p}-pcg tol {tol:g}" for tol in tols
                                                          for p in ("jacobi", "multigrid"))):
            m = t.metrics or {}
            print(json.dumps({"setting": t.setting, "cost_s": t.cost_s, "ms_per_step": t.ms_per_step,
                              "front_deviation": t.error, "divergence_relative": m.get("divergence_relative"),
                              "cg_iterations_last": m.get("cg_iterations_last")}), flush=True)
        return
    for n in (int(s) for s in a.sizes.split(",")):
        for pre in ("jacobi", "multigrid"):
            r = measure(n, a.device, pre, a.steps, a.warm)
            print(json.dumps(r))


if __name__ == "__main__":
    main()
