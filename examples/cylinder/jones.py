"""Cylinder in uniform rain vs Jones (1998): the tables of docs/results/2026-12-16-glaze-scenes-jones-cpu/.

Runs ``glaze_ice.validation.jones_cylinder`` (every impinging drop frozen) for two radii
without wind and for 5 and 10 m/s of wind, on the CPU unless ``--device`` says otherwise,
and prints accreted ice per metre and hour, the radial growth rate and the direction of the
ice maximum next to Jones's numbers and the flux tilt; and the rain the emitter delivered:
its liquid water content W (Jones's empirical W = 0.067·R^0.846 g/m³ in the header), the ice
against Jones's model with that W, and against what straight paths from the emitted drops
bring to the cylinder (the capture of an ideal ballistic pipeline on the same drops).

    python examples/cylinder/jones.py [--device cpu] [--time 14] [--pipeline particles|flip] [--only N ...]
    python examples/cylinder/jones.py --rain-only --seeds 8 [--only N ...]   # the sampling noise

``--rain-only`` runs the emitter alone (no capture; ~1 s a seed) for seeds 0..N−1 and prints the mean and
standard deviation over seeds of the straight-path capture against Jones's model with each draw's W: the
sampling noise of the rain itself, which the pipelines reproduce to within 0.5 % (the table's last ratio).
"""

from __future__ import annotations

import argparse

import math

import numpy as np

from glaze_ice.rain import MM_PER_H
from glaze_ice.validation import cylinder_rain_scene, delivered_rain, jones_cylinder

MP = dict(slope=None, D_max=6e-3)  # Marshall–Palmer's Λ(R), drops up to 6 mm
CASES = [
    ("R = 10 mm, no wind", dict(radius=0.01)),
    ("R = 20 mm, no wind", dict(radius=0.02)),
    ("R = 10 mm, no wind, Marshall-Palmer sizes", dict(radius=0.01, **MP)),
    ("R = 10 mm, 5 m/s, Marshall-Palmer, emitter 0.3 m upwind", dict(radius=0.01, wind=5.0, **MP)),
    ("R = 10 mm, 5 m/s, Marshall-Palmer, emitter 1.5 m upwind", dict(radius=0.01, wind=5.0, max_upwind=1.5, **MP)),
    ("R = 10 mm, 5 m/s, drops 1-3 mm (the FLIP test's rain)", dict(radius=0.01, wind=5.0, slope=4000.0, D_min=1e-3,
                                                                  D_max=3e-3, v_min=4.0, max_upwind=0.35)),
    ("R = 10 mm, 10 m/s, Marshall-Palmer (dt 5 ms, emitter 0.6 m upwind)",
     dict(radius=0.01, wind=10.0, dt=0.005, v_min=1.5, max_upwind=0.6, **MP)),
]


def rain_only(kw: dict, time: float, length: float, seeds: int) -> tuple[float, float]:
    """Mean and standard deviation over seeds of (straight-path capture)/(Jones with the delivered W)."""
    p = dict(radius=0.01, rain_rate=25 * MM_PER_H, wind=0.0, length=length, time=time, dt=0.02, particle_radius=5e-4,
             cell_size=5e-3, slope=4000.0, D_min=2e-4, D_max=3e-3, device="cpu", seed=0, capacity=None,
             max_upwind=0.3, v_min=1.0)
    p.update(kw)
    ratios = []
    for seed in range(seeds):
        p["seed"] = seed
        b, geom = cylinder_rain_scene(**p)
        r = delivered_rain(b.document(), geom)
        jones = math.hypot(r["F"], r["W"] * abs(p["wind"])) * 2 * geom["r_eff"] * geom["steps"] * geom["dt"]
        ratios.append(r["ballistic_kg_per_m"] / jones)
    return float(np.mean(ratios)), float(np.std(ratios))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--time", type=float, default=14.0, help="simulated seconds of rain per case")
    ap.add_argument("--length", type=float, default=0.6, help="cylinder length [m]")
    ap.add_argument("--pipeline", default="particles", choices=["particles", "flip"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", type=int, nargs="*", help="run only these cases (1-based rows of the table)")
    ap.add_argument("--rain-only", action="store_true", help="the rain's sampling noise over seeds (no capture)")
    ap.add_argument("--seeds", type=int, default=8)
    a = ap.parse_args()
    if a.rain_only:
        print(f"{a.time:g} s on {a.length:g} m, seeds 0..{a.seeds - 1}: straight-path capture / Jones with this W")
        for i, (name, kw) in enumerate(CASES, 1):
            if not a.only or i in a.only:
                mean, sd = rain_only(kw, a.time, a.length, a.seeds)
                print(f"| {name} | mean {mean:.3f} | s.d. {sd:.3f} |", flush=True)
        return
    print(f"pipeline {a.pipeline}, {a.time:g} s on {a.length:g} m, seed {a.seed}; Jones's W at 25 mm/h = 1.020 g/m³")
    print("| case | ice kg/(m·h) | Jones kg/(m·h) | ratio | rain W g/m³ | ratio, Jones with this W | ratio to straight "
          "paths | dR/dt mm/h | Jones mm/h | ice direction | flux tilt | Jones tilt | captured particles | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, (name, kw) in enumerate(CASES, 1):
        if a.only and i not in a.only:
            continue
        d = jones_cylinder(device=a.device, time=a.time, length=a.length, pipeline=a.pipeline, seed=a.seed, **kw)
        print(f"| {name} | {d['ice_kg_per_m_per_h']:.4f} | {d['jones_kg_per_m_per_h']:.4f} | {d['ratio']:.3f} | "
              f"{d['rain_W_kg_m3'] * 1e3:.3f} | {d['ratio_own_W']:.3f} | {d['ratio_ballistic']:.3f} | "
              f"{d['thickness_mm_per_h']:.2f} | {d['jones_thickness_mm_per_h']:.2f} | {d['ice_direction_deg']:.1f}° | "
              f"{d['flux_tilt_deg']:.1f}° | {d['jones_tilt_deg']:.1f}° | {d['captured_particles']} | "
              f"{d['wall_s']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
