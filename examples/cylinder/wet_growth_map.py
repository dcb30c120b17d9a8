"""Where the FLIP film wets the cylinder, and where the surface's cold waits
(docs/results/2026-12-24-wet-growth-cylinder-cpu/).

Runs the wet-growth scene of ``glaze_ice.validation.wet_growth_scene`` (FLIP + adhesion/wetting, 1.25 mm cells,
the surface heat balance; −5 °C, 5 mm/h, k = 300) and draws, at the end, the end view of the fixed particles
coloured by the heat their patch holds per unit area (``particle_surface_heat`` / ``particle_surface_area``,
over k·q·t, what a patch never wetted would hold), with the liquid on top; and, against the angle from the top,
the fraction of the surface wetted (liquid within the contact distance), averaged over the second half of the run.

    python examples/cylinder/wet_growth_map.py OUT.png [--time 12] [--device cpu] [--growth layer]

``--growth layer``: the surface balance's layer growth (``glaze_ice.freeze.layer``), whose stores are drawn the same
way; the default is whole-particle growth.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.spatial import cKDTree

from glaze_ice.freeze import PRESETS
from glaze_ice.rain import MM_PER_H
from glaze_ice.timelapse import surface_heat_flux
from glaze_ice.validation import wet_growth_scene

T_AIR, K = 268.15, 300.0
C = PRESETS["physical"]
Q = -surface_heat_flux(T_AIR, C["h_a"], C["L_e"], C["h_v"], C["delta_rho_v"]) / math.pi  # W/m² of surface


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--time", type=float, default=12.0, help="simulated seconds")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--growth", choices=("whole", "layer"), default="whole", help="the surface balance's growth")
    a = ap.parse_args()
    dt, r_d = 0.004, 5e-4
    sim = wet_growth_scene(rain_rate=5 * MM_PER_H, time_lapse=K, T_air=T_AIR, time=a.time, dt=dt, pipeline="flip",
                           cell_size=1.25e-3, device=a.device, growth=a.growth).build()
    st = sim.state
    steps = int(round(a.time / dt))
    edges = np.linspace(-180.0, 180.0, 25)
    wet, every = np.zeros(len(edges) - 1), np.zeros(len(edges) - 1)
    for k in range(steps):
        sim.step()
        if k >= steps // 2 and k % 25 == 0:
            ph = st.live_particles("particle_phase")
            x = st.live_particles("particle_x").astype(np.float64)
            area = st.live_particles("particle_surface_area").astype(np.float64)
            fixed = (ph >= 2) & (area > 0)
            d, _ = cKDTree(x[ph <= 1]).query(x[fixed], distance_upper_bound=1.25 * 2 * r_d)
            ang = np.degrees(np.arctan2(x[fixed, 0], x[fixed, 1]))
            wet += np.histogram(ang, edges, weights=area[fixed] * np.isfinite(d))[0]
            every += np.histogram(ang, edges, weights=area[fixed])[0]
    ph = st.live_particles("particle_phase")
    x = st.live_particles("particle_x").astype(np.float64) * 1e3
    area = st.live_particles("particle_surface_area").astype(np.float64)
    store = st.live_particles("particle_surface_heat").astype(np.float64)
    fixed = (ph >= 2) & (area > 0)
    never_wet = K * Q * a.time  # J/m² a patch never wetted holds by the end
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5.2))
    ax.scatter(x[(ph >= 2) & ~fixed, 0], x[(ph >= 2) & ~fixed, 1], s=6, c="0.85")
    sc = ax.scatter(x[fixed, 0], x[fixed, 1], s=10, c=store[fixed] / area[fixed] / never_wet, cmap="magma_r",
                    vmin=0.0, vmax=1.0)
    liq = ph <= 1
    ax.scatter(x[liq, 0], x[liq, 1], s=6, c="tab:blue", label="liquid")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(f"end view at {a.time:g} s ({a.growth} growth): heat held per patch area / k·q·t")
    ax.legend(loc="lower right")
    fig.colorbar(sc, ax=ax, label="held / never wetted (0: given to water)")
    mid = 0.5 * (edges[1:] + edges[:-1])
    bx.bar(mid, np.where(every > 0, wet / np.maximum(every, 1e-30), 0.0), width=14.0)
    bx.set_xlabel("angle from the top [°] (+: toward +x)")
    bx.set_ylabel("fraction of the surface wet")
    bx.set_title(f"wetted fraction, mean of {a.time / 2:g}–{a.time:g} s (whole surface: "
                 f"{wet.sum() / max(every.sum(), 1e-30):.2f})")
    bx.set_xlim(-180, 180)
    fig.tight_layout()
    fig.savefig(a.out, dpi=90)
    print(f"wrote {a.out}; wetted fraction {wet.sum() / max(every.sum(), 1e-30):.3f}, "
          f"heat held / never-wetted mean {store[fixed].sum() / area[fixed].sum() / never_wet:.2f}")


if __name__ == "__main__":
    main()
