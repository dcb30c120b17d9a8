"""Colder air, more wind: icicle growth rates of two runs each (issue 8, Maeno et al. 1994).

    python examples/icicles/trend.py [--scene examples/icicles/icicles_cold.toml] [--steps 4000] [--only NAME ...]
                                     [--measure-only]

Runs an icicle scene (default ``examples/icicles/icicles_cold.toml``, particle-only, the OBJ twig;
``examples/icicles/icicles_flip.toml``: the FLIP film on a round branch) in four variants,
each at a storm time-lapse that keeps Makkonen's freezing fraction n (docs/ice.md, Time-lapse), and prints
the icicles' growth (``glaze_ice.validation.icicle_growth``) per storm hour:

- temperature pair, still air (h_a = 5.69 W/(m²·K)), 5 mm/h, k = 300: air −2 °C (n = 0.21) and −4 °C (n = 0.29);
- wind pair, −2 °C, 15 mm/h, k = 60: the heat transfer of a 1 and a 2 m/s cross wind on the 10 mm twig
  (``cylinder_heat_transfer``: Churchill–Bernstein, h_v by Chilton–Colburn; n = 0.40 and 0.56). The rain
  itself falls vertically (water supply held fixed, as in Maeno et al.'s laboratory runs), so the wind acts
  through the heat transfer only.

Each run writes glaze-out/<scene>_trend/<name>.h5."""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np

from glaze_core import simulate
from glaze_core.config import read_document
from glaze_core.output import read_snapshots
from glaze_ice.rain import MM_PER_H
from glaze_ice.timelapse import freezing_fraction
from glaze_ice.validation import cylinder_heat_transfer, icicle_growth
from growth import scene_numbers  # examples/icicles/growth.py, next to this script

def variants() -> dict[str, dict]:
    still = {"h_a": 5.69, "h_v": 4.9e-3}
    out = {"-2 °C, still air": dict(T=271.15, R=5.0, k=300.0, **still),
           "-4 °C, still air": dict(T=269.15, R=5.0, k=300.0, **still)}
    for V in (1.0, 2.0):
        h_a, h_v = cylinder_heat_transfer(V, 0.01)
        out[f"-2 °C, wind {V:g} m/s"] = dict(T=271.15, R=15.0, k=60.0, h_a=h_a, h_v=h_v)
    return out


def slug(name: str) -> str:
    """File name of a variant: '-2 °C, wind 1 m/s' -> 'minus2C_wind_1_m_s'."""
    return name.replace("-", "minus").replace(" °", "").replace(",", "").replace("/", "_").replace(" ", "_")


def document(scene: str, v: dict, steps: int, path: str) -> dict:
    doc = copy.deepcopy(read_document(scene))
    doc["simulation"]["steps"] = steps
    p = doc["scene"]["params"]
    p.update(T_air=v["T"], T_solid=v["T"], T_rain=v["T"], rain_rate=v["R"] * MM_PER_H, time_lapse=v["k"])
    freeze = next(s for s in doc["pipeline"] if s["slot"] == "freeze")
    freeze["params"].update(h_a=v["h_a"], h_v=v["h_v"])
    doc["observers"] = []
    doc["output"]["path"] = path
    return doc


def deepest(snaps, r_d: float, k: float, t_from: float = 2.0) -> tuple[float, float]:
    """Growth per storm hour of the deepest hanging ice below the branch [mm] and of the hanging ice's mass
    [g] (ice more than 2·r_d below the underside), least squares over the snapshots from t_from [s] on."""
    t, depth, mass = [], [], []
    for s in snaps:
        if s["time"] < t_from:
            continue
        x, ph, m = s["particle_x"], s["particle_phase"], s["particle_mass"]
        y_b = x[ph == 3, 1].min() - r_d
        hang = (ph == 2) & (x[:, 1] < y_b - 2 * r_d)
        t.append(s["time"])
        depth.append(y_b - (x[hang, 1].min() - r_d) if hang.any() else 0.0)
        mass.append(float(m[hang].sum()))
    per_h = 3600.0 / k
    if len(t) < 2:
        return float("nan"), float("nan")
    return np.polyfit(t, depth, 1)[0] * 1e3 * per_h, np.polyfit(t, mass, 1)[0] * 1e3 * per_h


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="examples/icicles/icicles_cold.toml")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--only", nargs="*", help="run only the variants whose name contains one of these")
    ap.add_argument("--measure-only", action="store_true", help="measure the existing outputs, do not run")
    a = ap.parse_args()
    print("| run | h_a W/(m²K) | n | k | icicles | mean dL/dt mm/storm h | mean dD/dt mm/storm h | ratio median "
          "(quartiles) | deepest tip: dL/dt mm/storm h | hanging ice g/storm h | ice g |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, v in variants().items():
        if a.only and not any(s in name for s in a.only):
            continue
        path = f"glaze-out/{Path(a.scene).stem}_trend/{slug(name)}.h5"
        if not a.measure_only:
            simulate(document(a.scene, v, a.steps, path)).run(progress=False)
        config, snaps = read_snapshots(path)
        r_d, link, _ = scene_numbers(config)
        ics = icicle_growth(snaps, r_d, link, t_from=2.0, time_lapse=v["k"])
        n = freezing_fraction(v["T"], v["R"] * MM_PER_H, 0.0, v["h_a"], 2.498e6, v["h_v"], 1.61e-3, 333.4e3)
        last = snaps[-1]
        ice = float(np.sum(last["particle_mass"][last["particle_phase"] == 2])) * 1e3
        deep, hang = deepest(snaps, r_d, v["k"])
        if ics:
            r = np.array([c["ratio"] for c in ics])
            q1, q2, q3 = np.percentile(r[np.isfinite(r)], [25, 50, 75]) if np.isfinite(r).any() else [np.inf] * 3
            print(f"| {name} | {v['h_a']:.1f} | {n:.2f} | {v['k']:g} | {len(ics)} | "
                  f"{np.mean([c['dL_dt_mm_per_storm_h'] for c in ics]):.2f} | "
                  f"{np.mean([c['dD_mid_dt_mm_per_storm_h'] for c in ics]):.2f} | {q2:.1f} ({q1:.1f}–{q3:.1f}) | "
                  f"{deep:.2f} | {hang:.3f} | {ice:.3f} |", flush=True)
        else:
            print(f"| {name} | {v['h_a']:.1f} | {n:.2f} | {v['k']:g} | 0 | – | – | – | {deep:.2f} | {hang:.3f} | "
                  f"{ice:.3f} |", flush=True)

if __name__ == "__main__":
    main()
