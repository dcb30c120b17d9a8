"""The numbers of docs/film.md's validation, from the test file's own scenes (CPU; run from the repository root
with the tree on PYTHONPATH): python docs/results/2026-12-25-film/measure.py"""

import math
import sys

import numpy as np

from glaze_core.physics import celsius

sys.path.insert(0, ".")
from tests.test_surface_film import (D, H_C, LAPSE, R_D, SceneBuilderAPI, cylinder, myers_1d, nusselt_run)  # noqa: E402


def nusselt(theta, h):
    """(min, max) of the film thickness over Nusselt's h on the incline (the test's own run)."""
    _, got, _ = nusselt_run(theta, h)
    return got.min() / h, got.max() / h


def stagnation(T_air):
    dt, steps = 0.005, 200
    pos = cylinder(0.006)
    sim = (SceneBuilderAPI(dt=dt, steps=1, grid=(8, 8, 2), cell_size=0.004, device="cpu", check_every=1)
           .particles(len(pos) + 3000, R_D)
           .scene("placed", T_air=T_air, positions=pos, phases=["solid"] * len(pos), hold_air=True, time_lapse=LAPSE)
           .stage("film", "lubrication", h_c=H_C, impingement="flux", rain_rate=25.0 / 3.6e6, T_rain=T_air,
                  max_thickness=5e-4)
           .build())
    model, B_g = myers_1d(T_air, 25.0, dt * steps)
    st, onset, rows = sim.state, None, []
    for s in range(1, steps + 1):
        sim.step()
        x = st.live_particles("particle_x")
        top = ((st.live_particles("particle_surface_area") > 0) & (np.abs(x[:, 2] - 0.004) < 1.6 * D)
               & (x[:, 1] > 0.016) & (st.live_particles("particle_film_normal")[:, 1] > math.cos(math.radians(15))))
        w = (st.live_particles("particle_surface_area") * st.live_particles("particle_film_normal")[:, 1])[top]
        B = float(np.average(st.live_particles("particle_film_base")[top, 3], weights=w))
        if onset is None and (st.live_particles("particle_film_mass")[top] > 0).mean() >= 0.5:
            onset = B
        if s % 50 == 0:
            rows.append((s, B, float(model(s * dt)[0])))
    return rows, onset, B_g


for theta, h in [(30, 2e-5), (30, 3e-4), (60, 2e-5), (60, 1e-4), (60, 3e-4), (90, 2e-5), (90, 3e-4)]:
    lo, hi = nusselt(theta, h)
    print(f"Nusselt theta = {theta} deg, h = {h * 1e3:.2f} mm: h/h_N = {lo:.4f} .. {hi:.4f} (rows 6-11, middle)")
for T_air in (263.15, 271.15):
    rows, onset, B_g = stagnation(T_air)
    print(f"stagnation line at {celsius(T_air):.0f} C: " + ", ".join(f"step {s}: B = {B * 1e3:.3f} mm, model "
                                                                     f"{m * 1e3:.3f} mm ({B / m:.3f})"
                                                                     for s, B, m in rows))
    print(f"  B_g = {B_g * 1e3:.3f} mm; the top turned wet at B = " + ("never" if onset is None else
                                                                       f"{onset * 1e3:.3f} mm ({onset / B_g:.3f})"))
