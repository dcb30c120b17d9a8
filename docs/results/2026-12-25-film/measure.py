"""The numbers of docs/film.md's validation, from the test file's own scenes (CPU; run from the repository root
with the tree on PYTHONPATH): python docs/results/2026-12-25-film/measure.py"""

import math
import sys

import numpy as np

from glaze_core.physics import G, celsius

sys.path.insert(0, ".")
from tests.test_surface_film import (D, H_C, LAPSE, NS, NT, NU, R_D, RHO_W, SceneBuilderAPI, cylinder,  # noqa: E402
                                     myers_1d, plate, plate_scene)


def nusselt(theta, h):
    s = math.sin(math.radians(theta))
    q = G * s * h**3 / (3.0 * NU)
    steps = 100
    dt = 2.5 * NS * D / (q / h) / steps
    pos = plate(theta)
    sim = plate_scene(pos, ["solid"] * len(pos), dt, h_c=0.0, impingement="flux", rain_rate=0.0, max_thickness=1.5 * h)
    st = sim.state
    fed = NT + np.arange(NT)
    for _ in range(steps):
        m = st.particle_film_mass.numpy()
        m[fed] += RHO_W * q * D * dt
        st.particle_film_mass.assign(m)
        sim.step()
    n = NS * NT
    m = st.particle_film_mass.numpy()[:n].reshape(NS, NT)
    a = st.particle_surface_area.numpy()[:n].reshape(NS, NT).astype(np.float64)
    got = m[6:12, NT // 2] / (RHO_W * a[6:12, NT // 2])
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
