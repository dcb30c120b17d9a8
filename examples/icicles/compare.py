"""Icicle growth of several runs side by side: ``python examples/icicles/compare.py RUN.h5 ... --png FILE``.

For each run (e.g. the held-runoff pair of ``trend.py`` over several seeds) plots, against storm time
(simulated time × the scene's time-lapse k), the depth of the deepest hanging ice below the branch's
underside, the hanging ice's mass and the water that reached the underside (``trend.series``), coloured by
the air temperature, with the fitted rates per storm hour in the legend.
"""

from __future__ import annotations

import argparse

from glaze_core.output import read_snapshots
from glaze_ice.icicle_growth import scene_numbers
from glaze_ice.icicle_trend import rates, series


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--png", required=True)
    ap.add_argument("--from", dest="t_from", type=float, default=2.0, help="fit from this simulated time [s]")
    a = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 6.0))
    colours = {}
    for path in a.runs:
        config, snaps = read_snapshots(path)
        r_d, _, k = scene_numbers(config)
        p = config["scene"]["params"]
        T = float(p["T_air"]) - 273.15
        R = float(p["rain_rate"]) * 3.6e6
        seed = int(config["simulation"].get("seed", 0))
        colour = colours.setdefault(round(T, 2), f"C{len(colours)}")
        sr, g = series(snaps, r_d, 0.0), rates(snaps, r_d, k, a.t_from)
        minutes = sr["t"] * k / 60.0
        style = dict(color=colour, ls=["-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1))][seed % 5], lw=1.4)
        axes[0].plot(minutes, sr["depth"] * 1e3, label=f"{T:g} °C, {R:.2f} mm/h, seed {seed}: {g['depth']:.1f} mm/h",
                     **style)
        axes[1].plot(minutes, sr["hang"] * 1e3, label=f"{T:g} °C, seed {seed}: {g['hang']:.3f} g/h", **style)
        axes[2].plot(minutes, sr["under"] * 1e3, label=f"{T:g} °C, seed {seed}: {g['under']:.2f} g/h "
                     f"(rain {g['emitted']:.2f})", **style)
    titles = ("deepest hanging ice below the underside", "mass of the hanging ice", "water that reached the underside")
    for ax, title, unit in zip(axes, titles, ("depth [mm]", "mass [g]", "mass [g]")):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("storm time [min]")
        ax.set_ylabel(unit)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2)
        ax.grid(alpha=0.3)
    fig.suptitle(f"rates per storm hour, fitted from t = {a.t_from:g} s (×k); line style: seed", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.png, dpi=110)
    print(f"picture: {a.png}")


if __name__ == "__main__":
    main()
