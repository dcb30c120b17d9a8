"""Dam break: simulated surge front vs Martin & Moyce (1952), plot and deviation.

    python examples/dam_break/plot_front.py [--scene dam_break.toml] [--device cpu] [--out out/]
        [--cells-per-a 16] [--transfer flip|apic] [--projection pcg|jacobi] [--flip-ratio 0.95]

Runs the scene (its ``flip_monitor`` records the front every 2 steps), converts to the
experiment's variables T = t·sqrt(2g/a), Z = x_front/a (x_front = the largest liquid
particle x plus half a particle spacing, i.e. the edge of the liquid), interpolates the
simulated Z at the measured T (a = 2.25 in series, while the front is at most 5a so it
has not reached the far wall) and prints the relative deviation; writes
``front_vs_martin_moyce.png`` and ``front_vs_martin_moyce.csv`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
G = 9.81


def load_experiment(a_inch: float = 2.25) -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of Martin & Moyce's Fig. 3 series for column width ``a_inch`` (n² = 2)."""
    lines = [ln for ln in (HERE / "martin_moyce_1952.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    data = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])  # lines[0]: a_inch,T,Z
    sel = data[:, 0] == a_inch
    return data[sel, 1], data[sel, 2]


def front_series(rows, a: float, half_spacing: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([r["time_s"] for r in rows])
    z = np.array([(r["front_m"] + half_spacing) / a for r in rows])
    return t * math.sqrt(2 * G / a), z


def deviation(T_sim, Z_sim, T_exp, Z_exp, z_max: float) -> dict:
    """Relative deviation (Z_sim − Z_exp)/Z_exp at the measured T inside the simulated range with Z_exp ≤ z_max."""
    sel = (T_exp <= T_sim.max()) & (Z_exp <= z_max)
    zs = np.interp(T_exp[sel], T_sim, Z_sim)
    rel = (zs - Z_exp[sel]) / Z_exp[sel]
    return {"points": int(sel.sum()), "T": T_exp[sel].tolist(), "Z_exp": Z_exp[sel].tolist(), "Z_sim": zs.tolist(),
            "mean_relative": float(rel.mean()) if len(rel) else math.nan,
            "mean_abs_relative": float(np.abs(rel).mean()) if len(rel) else math.nan,
            "max_abs_relative": float(np.abs(rel).max()) if len(rel) else math.nan}


def vary(doc: dict, cells_per_a: int | None, transfer: str | None, projection: str | None,
         flip_ratio: float | None) -> dict:
    """The scene with another resolution (same domain in units of a; dt scaled with h) or other stages."""
    liquid = doc["scene"]["params"]["liquid"][0]
    a = liquid[1][0] - liquid[0][0]
    if cells_per_a:
        h_old = doc["grid"]["cell_size"]
        h = a / cells_per_a
        scale = h / h_old
        doc["grid"]["shape"] = [max(1, round(n / scale)) if n > 1 else 1 for n in doc["grid"]["shape"]]
        doc["grid"]["cell_size"] = h
        liquid[1][2] = h  # one cell thick
        doc["simulation"]["dt"] *= scale
        doc["simulation"]["steps"] = round(doc["simulation"]["steps"] / scale)
        doc["particles"]["radius"] *= scale
        ppa = doc["scene"]["params"].get("particles_per_axis", 2)
        doc["particles"]["capacity"] = (cells_per_a * ppa) * (2 * cells_per_a * ppa)
    for st in doc["pipeline"]:
        if transfer and st["slot"] in ("p2g", "g2p"):
            st["impl"] = transfer
            if st["slot"] == "g2p":
                st["params"] = {}
        if projection and st["slot"] == "projection":
            st["impl"], st["params"] = projection, {}
        if flip_ratio is not None and st["slot"] == "g2p" and st["impl"] == "flip":
            st["params"]["flip_ratio"] = flip_ratio
    return doc


def run_scene(scene: Path, device: str | None, out: Path, **variant):
    from glaze_core import simulate
    from glaze_core.config import read_document

    doc = vary(read_document(scene), **variant)
    if device:
        doc["simulation"]["device"] = device
    for ob in doc.get("observers", []):
        if ob["name"] == "flip_monitor":
            ob["params"]["csv"] = str(out / "dam_break_front.csv")
    sim = simulate(doc, base_dir=scene.parent)
    summary = sim.run(progress=False)
    summary["grid_h"] = doc["grid"]["cell_size"]
    monitor = next(o for o in sim.observers if o.name == "flip_monitor")
    liquid = doc["scene"]["params"]["liquid"][0]
    a = liquid[1][0] - liquid[0][0]
    ppa = doc["scene"]["params"].get("particles_per_axis", 2)
    half = doc["grid"]["cell_size"] / (2 * ppa)
    return monitor.rows, a, half, summary


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=HERE / "dam_break.toml")
    ap.add_argument("--device", default=None, help="cpu, cuda or auto (default: the scene's)")
    ap.add_argument("--out", type=Path, default=Path("out"))
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--cells-per-a", type=int, default=None, help="resolution: cells across the column width a")
    ap.add_argument("--transfer", choices=("flip", "apic"), default=None, help="p2g/g2p implementation")
    ap.add_argument("--projection", choices=("pcg", "jacobi"), default=None, help="projection implementation")
    ap.add_argument("--flip-ratio", type=float, default=None, help="FLIP/PIC blend of g2p/flip")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, a, half, summary = run_scene(args.scene, args.device, args.out, cells_per_a=args.cells_per_a,
                                       transfer=args.transfer, projection=args.projection,
                                       flip_ratio=args.flip_ratio)
    T, Z = front_series(rows, a, half)
    T_exp, Z_exp = load_experiment(2.25)
    T_exp2, Z_exp2 = load_experiment(1.125)
    dev = deviation(T, Z, T_exp, Z_exp, z_max=5.0)
    result = {"scene": str(args.scene), "device": summary["device"], "wall_s": summary["wall_s"], "a_m": a,
              "variant": {"cells_per_a": args.cells_per_a, "transfer": args.transfer, "projection": args.projection,
                          "flip_ratio": args.flip_ratio},
              "deviation_vs_a_2.25in": dev}
    np.savetxt(args.out / "front_vs_martin_moyce.csv", np.stack([T, Z], axis=1), delimiter=",",
               header="T = t*sqrt(2g/a), Z = x_front/a (simulated)", comments="# ")
    if not args.no_plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4.2))
        cpa = round(a / summary["grid_h"]) if "grid_h" in summary else args.cells_per_a
        ax.plot(T, Z, "-", color="C0", label=f"glaze {args.transfer or 'flip'} (2-D, h = a/{cpa or 16})")
        ax.plot(T_exp, Z_exp, "o", color="C3", label="Martin & Moyce 1952, a = 2.25 in")
        ax.plot(T_exp2, Z_exp2, "s", mfc="none", color="C2", label="Martin & Moyce 1952, a = 1.125 in")
        ax.set_xlim(0, max(T.max(), 0.5) * 1.02)
        ax.set_ylim(0.9, max(Z.max(), 1.5) * 1.05)
        ax.set_xlabel("T = t·sqrt(2g/a)")
        ax.set_ylabel("Z = front / a")
        ax.set_title(f"dam break front, mean deviation {100 * dev['mean_relative']:+.1f} %")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "front_vs_martin_moyce.png", dpi=130)
        result["plot"] = str(args.out / "front_vs_martin_moyce.png")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
