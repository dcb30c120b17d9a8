"""The paper's disc validation (§4, Fig. 6, Table 1) and a grid-refinement study.

Runs the shipped scenes ``disc_grid`` (grid-only method) and ``disc_particles`` (particles +
grid, ``plugins/glaze_disc/scenes/``) as shipped, then both methods on 25², 50², 100², 200²
cells (``glaze_disc.convergence.refined``: the particle count grows with the cell count, the
particle radius with h, dt with h) to t = 1186 s (τ = a t/R0² = 0.1), and writes to ``--out``
(default ``out/disc``):

- ``fig6_rmse.csv`` / ``fig6_rmse.png``: RMSE [K] against the exact solution over time,
- ``table1.md``: time per step of both methods: the median with every stage
  device-synchronised (eager), and the wall time per step of a plain run (on CUDA: the
  substep replayed as a CUDA graph), 200 steps after a warm-up,
- ``convergence.csv`` / ``convergence.png``: RMSE at τ = 0.1 against h, with the observed
  order p from a least-squares fit of log RMSE = p log h + c.

Usage: ``python examples/disc/validate.py [--device cpu] [--sizes 25 50 100 200] [--out DIR]``
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
from pathlib import Path

import numpy as np

from glaze_core import simulate
from glaze_disc.convergence import BOX, documents, order, refined, run


def wall_ms_per_step(doc: dict, device: str, steps: int = 200) -> float:
    """Wall time per step [ms] as a plain run does it (CUDA graph on CUDA), after a warm-up run."""
    doc = copy.deepcopy(doc)
    doc["simulation"].update(device=device, timing=False)
    doc.pop("output", None)
    doc["observers"] = []
    sim = simulate(doc)
    sim.run(steps=5, progress=False)  # compile, capture
    return 1e3 * sim.run(steps=steps, progress=False)["wall_s"] / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--sizes", type=int, nargs="+", default=[25, 50, 100, 200])
    ap.add_argument("--out", default="out/disc")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    docs = documents()

    curves, timing = {}, {}
    for method, doc in docs.items():
        summary, table = run(doc, args.device)
        curves[method] = table
        timing[method] = (summary["ms_per_step_median"], wall_ms_per_step(doc, args.device), summary["device"])
    with open(out / "fig6_rmse.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "grid_rmse_K", "particles_rmse_K"])
        for a, b in zip(curves["grid"], curves["particles"]):
            w.writerow([a[0], a[1], b[2]])
    from glaze_disc.plot import plot_rmse

    plot_rmse({"grid only (cells)": curves["grid"][:, :2], "particles + grid (particles)": curves["particles"][:, [0, 2]]},
              str(out / "fig6_rmse.png"), title="disc validation, 50x50 cells, 1000 particles (paper Fig. 6)")
    (out / "table1.md").write_text(
        "| method | cells | particles | ms per step, stages synchronised | ms per step, plain run | device |\n"
        "|---|---|---|---|---|---|\n"
        + "".join(f"| {label} | 50x50 | {parts} | {timing[m][0]:.3f} | {timing[m][1]:.3f} | {timing[m][2]} |\n"
                  for m, label, parts in (("grid", "grid only", "-"), ("particles", "particles + grid", "1000"))))

    rows = []
    for n in args.sizes:
        for method, doc in docs.items():
            summary, table = run(refined(doc, n), args.device)
            col = 1 if method == "grid" else 2
            rows.append({"method": method, "cells_per_side": n, "h_m": BOX / n, "rmse_K": float(table[-1, col]),
                         "ms_per_step": summary["ms_per_step_median"]})
            print(json.dumps(rows[-1]))
    with open(out / "convergence.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    orders = {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    for method in docs:
        h = np.array([r["h_m"] for r in rows if r["method"] == method])
        e = np.array([r["rmse_K"] for r in rows if r["method"] == method])
        orders[method] = order(h, e) if len(h) > 1 else float("nan")
        ax.loglog(h * 1e3, e, "o-", label=f"{method} (order {orders[method]:.2f})")
    ax.set_xlabel("cell size h [mm]")
    ax.set_ylabel("RMSE at τ = 0.1 [K]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "convergence.png")
    (out / "convergence.json").write_text(json.dumps({"orders": orders, "rows": rows}, indent=2))
    print((out / "table1.md").read_text())
    print("observed convergence orders:", json.dumps(orders))


if __name__ == "__main__":
    main()
