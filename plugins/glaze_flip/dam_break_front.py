"""Dam break: simulated surge front vs Martin & Moyce (1952), plot and deviation.

    python -m glaze_flip.dam_break_front [--scene SCENE.toml] [--device cpu] [--out out/]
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
from pathlib import Path

import numpy as np

from .dam_break import SCENE, deviation, front_series, load_experiment, vary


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
    ap.add_argument("--scene", type=Path, default=SCENE, help="default: the shipped scene dam_break")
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
