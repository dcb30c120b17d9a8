"""Cylinder in uniform rain vs Jones (1998): the table of docs/ice.md.

Runs ``glaze_ice.validation.jones_cylinder`` (every impinging drop frozen) for two radii
without wind and for 5 and 10 m/s of wind, on the CPU unless ``--device`` says otherwise,
and prints accreted ice per metre and hour, the radial growth rate and the direction of the
ice maximum next to Jones's numbers and the flux tilt.

    python examples/cylinder/jones.py [--device cpu] [--time 14]
"""

from __future__ import annotations

import argparse

from glaze_ice.validation import jones_cylinder


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--time", type=float, default=14.0, help="simulated seconds of rain per case")
    a = ap.parse_args()
    cases = [("R = 10 mm, no wind", dict(radius=0.01)), ("R = 20 mm, no wind", dict(radius=0.02)),
             ("R = 10 mm, no wind, Marshall-Palmer sizes", dict(radius=0.01, slope=None, D_max=6e-3)),
             ("R = 10 mm, 5 m/s", dict(radius=0.01, wind=5.0, slope=None, D_max=6e-3)),
             ("R = 10 mm, 10 m/s", dict(radius=0.01, wind=10.0, slope=None, D_max=6e-3, dt=0.005, v_min=1.5,
                                        max_upwind=0.6))]
    print("| case | ice kg/(m·h) | Jones kg/(m·h) | ratio | dR/dt mm/h | Jones mm/h | ice direction | flux tilt "
          "| Jones tilt | captured particles | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, kw in cases:
        d = jones_cylinder(device=a.device, time=a.time, **kw)
        print(f"| {name} | {d['ice_kg_per_m_per_h']:.4f} | {d['jones_kg_per_m_per_h']:.4f} | {d['ratio']:.3f} | "
              f"{d['thickness_mm_per_h']:.2f} | {d['jones_thickness_mm_per_h']:.2f} | {d['ice_direction_deg']:.1f}° | "
              f"{d['flux_tilt_deg']:.1f}° | {d['jones_tilt_deg']:.1f}° | {d['captured_particles']} | "
              f"{d['wall_s']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
