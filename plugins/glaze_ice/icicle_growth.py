"""Icicle growth from a run's snapshots: ``python -m glaze_ice.icicle_growth RUN.h5 [--png FILE] [--from T]``.

Finds the icicles of the last snapshot (``glaze_ice.validation.find_icicles``: tips of the ice hanging more
than 2·r_d below the branch's underside, 8·r_d apart at least; cross-sections linked within the freeze stage's
contact distance), follows each back in time along its vertical, fits dL/dt and dD/dt (least squares,
snapshots from ``--from`` on) and prints, per icicle, its length L, its diameter at half its length and at its
root, the rates (simulated and per storm hour, the scene's time-lapse k) and the ratio (dL/dt)/(dD/dt), next
to Maeno et al.'s (1994, J. Glaciol. 40:319) measured 8–32. With ``--png`` it draws the particles at four
times, side (x–y) and end (z–y) views, the hanging ice highlighted and the icicles' tips marked, and L(t),
D(t) of the longest icicles.
"""

from __future__ import annotations

import argparse

import numpy as np

from glaze_core.output import read_snapshots
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER
from glaze_ice.freeze import FreezeParams
from glaze_ice.validation import before_floor, find_icicles, hanging_strands, icicle_growth


def scene_numbers(config: dict) -> tuple[float, float, float]:
    """r_d [m], the icicle link distance [m] (the freeze stage's contact_distance·2r_d) and the time-lapse k."""
    r_d = float(config["particles"]["radius"])
    freeze = next((s for s in config["pipeline"] if s["slot"] == "freeze"), {"params": {}})
    contact = float((freeze.get("params") or {}).get("contact_distance",
                                                     FreezeParams.model_fields["contact_distance"].default))
    k = float(config["scene"]["params"].get("time_lapse", 1.0))
    return r_d, contact * 2.0 * r_d, k


def fitted_snapshots(config: dict, snaps: list, r_d: float) -> list:
    """The snapshots a growth fit may use: those before the ice comes within 4·r_d of the grid's floor
    (``before_floor``), where an icicle can no longer lengthen."""
    return before_floor(snaps, float(config["grid"]["origin"][1]), r_d)


def strand_growth(snaps, r_d: float, link: float, t_from: float, k: float) -> dict:
    """The hanging ice as strands (``hanging_strands``: connected sets, no tracking), per snapshot from t_from [s]:
    time [s], their number, mean length and mean mass-equivalent diameter [m]; and the least-squares slopes of
    the two means per storm hour [mm/h] (the time-lapse k)."""
    rows = []
    for s in snaps:
        if s["time"] >= t_from:
            st = hanging_strands(s, r_d, link)
            if len(st["length"]):
                rows.append((s["time"], len(st["length"]), st["length"].mean(), st["diameter"].mean()))
    out = {"rows": rows}
    if len(rows) >= 2:
        t, _, ell, dia = (np.array(c, dtype=float) for c in zip(*rows))
        out["dL_mm_per_storm_h"], out["dD_mm_per_storm_h"] = (float(np.polyfit(t, v, 1)[0]) * 1e3 * 3600.0 / k
                                                              for v in (ell, dia))
    return out


def draw(snaps, icicles, r_d: float, link: float, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = [snaps[i] for i in np.unique(np.linspace(0, len(snaps) - 1, 4).round().astype(int))]
    fig, axes = plt.subplots(2, len(picks) + 1, figsize=(3.2 * (len(picks) + 1), 7.0),
                             gridspec_kw={"width_ratios": [1] * len(picks) + [1.3]})
    colours = {SUPERCOOLED: "#9ecae1", WATER: "#9ecae1", ICE: "#08519c", SOLID: "#8c510a"}
    last = snaps[-1]["particle_x"] * 1e3
    solid = snaps[0]["particle_x"][snaps[0]["particle_phase"] == SOLID] * 1e3
    y_lim = (last[:, 1].min() - 2, solid[:, 1].max() + 8)  # from the lowest particle to just above the branch
    for j, s in enumerate(picks):
        x, ph = s["particle_x"], s["particle_phase"]
        y_b = find_icicles(s, r_d, link)["y_b"]
        hang = (ph == ICE) & (x[:, 1] < y_b - 2.0 * r_d)
        for row, (a, name) in enumerate(((0, "x"), (2, "z"))):
            ax = axes[row, j]
            ax.scatter(x[:, a] * 1e3, x[:, 1] * 1e3, s=4, c=[colours[int(p)] for p in ph], lw=0)
            ax.scatter(x[hang, a] * 1e3, x[hang, 1] * 1e3, s=5, c="#e6550d", lw=0)
            ax.axhline(y_b * 1e3, color="0.5", lw=0.5, ls=":")
            for ic in icicles:
                k = np.searchsorted(ic["t"], s["time"] - 1e-9)
                if k < len(ic["t"]) and abs(ic["t"][k] - s["time"]) < 1e-9:
                    ax.plot((ic["x"] if a == 0 else ic["z"]) * 1e3, (y_b - ic["L"][k]) * 1e3, "kv", ms=4)
            ax.set_xlim(min(solid[:, a].min(), last[:, a].min()) - 2, max(solid[:, a].max(), last[:, a].max()) + 2)
            ax.set_ylim(*y_lim)
            ax.set_aspect("equal")
            ax.set_xlabel(f"{name} [mm]")
            if j == 0:
                ax.set_ylabel("y [mm] (up)")
            ax.set_title(f"t = {s['time']:.1f} s, {'side (x–y)' if a == 0 else 'end (z–y)'}", fontsize=9)
    ax = axes[0, -1]
    for k, ic in enumerate(icicles[:4]):
        ax.plot(ic["t"], np.asarray(ic["L"]) * 1e3, "o-", ms=3, label=f"#{k + 1} L, ratio " + (f"{ic['ratio']:.1f}" if np.isfinite(ic["ratio"]) else "– (D steady)"))
        c = ax.lines[-1].get_color()
        ax.plot(ic["t"], np.asarray(ic["D_mid"]) * 1e3, "s--", ms=3, color=c, label=f"#{k + 1} D at half length")
        ax.plot(ic["t"], np.asarray(ic["D_eq"]) * 1e3, ":", color=c,
                label=f"#{k + 1} D_eq (mass), ratio " + (f"{ic['ratio_eq']:.1f}" if np.isfinite(ic["ratio_eq"]) else "–"))
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("length L, diameter D [mm]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("icicle length and diameter", fontsize=9)
    axes[1, -1].axis("off")
    axes[1, -1].text(0.0, 0.9, "brown: branch   light blue: water\ndark blue: ice   orange: hanging ice\n"
                     "dotted: the branch's underside\n▼: icicle tips (L measured from the dotted line)", fontsize=9, va="top", transform=axes[1, -1].transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--png", default=None, help="write the growth picture here")
    ap.add_argument("--from", dest="t_from", type=float, default=0.0, help="fit from this simulated time [s]")
    ap.add_argument("--link", type=float, default=None, help="link distance [m] (default: the freeze stage's "
                                                                 "contact_distance·2r_d)")
    a = ap.parse_args()
    config, snaps = read_snapshots(a.run)
    r_d, link, k = scene_numbers(config)
    link = a.link or link
    fit = fitted_snapshots(config, snaps, r_d)
    icicles = icicle_growth(fit, r_d, link, t_from=a.t_from, time_lapse=k)
    print(f"{a.run}: {len(snaps)} snapshots to t = {snaps[-1]['time']:.2f} s, time-lapse k = {k:g}, "
          f"r_d = {r_d * 1e3:.2f} mm, link {link * 1e3:.2f} mm")
    if len(fit) < len(snaps):
        print(f"the ice reaches the domain's floor after t = {fit[-1]['time']:.2f} s: the icicles are those of that "
              f"snapshot, fitted up to it ({len(fit)} snapshots)")
    print("| icicle | x mm | z mm | L mm | D half-length mm | D root mm | dL/dt mm/s | dD/dt mm/s | dL/dt mm/storm h "
          "| dD/dt mm/storm h | ratio (Maeno 8–32) | ratio, root D | D_eq mm | dD_eq/dt mm/storm h | ratio, D_eq |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, ic in enumerate(icicles):
        print(f"| {i + 1} | {ic['x'] * 1e3:.1f} | {ic['z'] * 1e3:.1f} | {ic['L'][-1] * 1e3:.1f} | "
              f"{ic['D_mid'][-1] * 1e3:.1f} | {ic['D_root'][-1] * 1e3:.1f} | {ic['dL_dt'] * 1e3:.3f} | "
              f"{ic['dD_mid_dt'] * 1e3:.3f} | {ic['dL_dt_mm_per_storm_h']:.2f} | {ic['dD_mid_dt_mm_per_storm_h']:.2f} | "
              f"{ic['ratio']:.1f} | {ic['ratio_root']:.1f} | {ic['D_eq'][-1] * 1e3:.2f} | "
              f"{ic['dD_eq_dt_mm_per_storm_h']:.2f} | {ic['ratio_eq']:.1f} |")
    if icicles:
        rl = np.array([ic["ratio"] for ic in icicles])
        fin = rl[np.isfinite(rl)]
        spread = f"median {np.median(fin):.1f}, range {fin.min():.1f}–{fin.max():.1f}" if len(fin) else "–"
        print(f"{len(icicles)} icicles: mean dL/dt {np.mean([ic['dL_dt_mm_per_storm_h'] for ic in icicles]):.2f} mm per "
              f"storm hour, mean dD/dt {np.mean([ic['dD_mid_dt_mm_per_storm_h'] for ic in icicles]):.2f}; ratio over the "
              f"{len(fin)} with a resolved diameter growth: {spread}")
        re = np.array([ic["ratio_eq"] for ic in icicles])
        fe = re[np.isfinite(re)]
        print(f"mass-equivalent diameter D_eq: mean dD_eq/dt "
              f"{np.mean([ic['dD_eq_dt_mm_per_storm_h'] for ic in icicles]):.2f} mm per storm hour; ratio over the "
              f"{len(fe)} whose D_eq grew: " + (f"median {np.median(fe):.1f}, quartiles "
                                                f"{np.percentile(fe, 25):.1f}–{np.percentile(fe, 75):.1f}" if len(fe) else "–"))
    if not icicles:
        print("no icicles (no hanging ice at least 3 particle diameters long)")
    sg = strand_growth(fit, r_d, link, a.t_from, k)
    if "dL_mm_per_storm_h" in sg:
        (t0, n0, l0, d0), (t1, n1, l1, d1) = sg["rows"][0], sg["rows"][-1]
        print(f"strands (connected hanging ice, no tracking; D: mass-equivalent): t = {t0:.1f} s: {n0}, mean length "
              f"{l0 * 1e3:.1f} mm, mean D {d0 * 1e3:.2f} mm; t = {t1:.1f} s: {n1}, {l1 * 1e3:.1f} mm, {d1 * 1e3:.2f} mm; "
              f"fitted: mean length {sg['dL_mm_per_storm_h']:.2f}, mean D {sg['dD_mm_per_storm_h']:.2f} mm per storm hour")
    if a.png:
        draw(fit, icicles, r_d, link, a.png)
        print(f"picture: {a.png}")


if __name__ == "__main__":
    main()
