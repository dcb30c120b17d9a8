"""The deposit on a branch scene (the ``branch`` builder), column by column around its axis: apparent density,
the ice on its top against its flanks, and the mass ledger (issue 28's measures, for examples/film/branch_glaze.toml).

A particle's column is found from the nearest segment of the branch's polylines: its position along the axis s
and its angle φ about it (0 straight up: the direction of +y off the axis; ±90° the flanks). Columns are
``sector`` degrees × ``slab`` along the axis; the density is as examples/film/deposit.py computes it (ice over
the volume between the branch's surface and the outermost ICE particle's surface, summed over |φ| < 60°); the
columns must be several particles wide (a column narrower than a particle's site counts the particle's mass in
the columns that hold its centre only: the default 30° × 6 r_d, 3 × 3 particles of r_d = 1 mm at a 12 mm branch). The
top-vs-flank ratio is the ice per degree within 15° of the top over that within 15° of either flank.
"""

from __future__ import annotations

import math

import numpy as np

from glaze_core.phases import ICE


def axis_coordinates(x: np.ndarray, polylines) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s [m] along the axis, from the first point; φ [°] about it, 0 up; r [m] off it) of positions ``x`` (n, 3)
    against the nearest segment of ``polylines`` (lists of points [m]) (host)."""
    best = np.full(len(x), np.inf)
    s_out, phi_out, r_out = np.zeros(len(x)), np.zeros(len(x)), np.zeros(len(x))
    start = 0.0
    for poly in polylines:
        pts = np.asarray(poly, dtype=np.float64)
        for a, b in zip(pts[:-1], pts[1:]):
            t = b - a
            length = float(np.linalg.norm(t))
            t /= length
            along = np.clip((x - a) @ t, 0.0, length)
            off = x - (a + along[:, None] * t)
            r = np.linalg.norm(off, axis=1)
            up = np.array([0.0, 1.0, 0.0]) - t[1] * t
            up /= np.linalg.norm(up)
            side = np.cross(t, up)
            phi = np.degrees(np.arctan2(off @ side, off @ up))
            near = r < best
            best = np.where(near, r, best)
            s_out = np.where(near, start + along, s_out)
            phi_out = np.where(near, phi, phi_out)
            r_out = np.where(near, r, r_out)
            start += length
    return s_out, phi_out, r_out


def branch_deposit(state, polylines, radius: float, r_d: float, sector: float = 10.0, slab: float = 2e-3,
                   top: float = 60.0, stores: bool = True) -> dict[str, float]:
    """{"density" [kg/m³] over the top's columns, "median" column's, "top_vs_flank" [1], "columns"} (host)."""
    x = state.live_particles("particle_x").astype(np.float64)
    ph = state.live_particles("particle_phase")
    m = state.live_particles("particle_mass").astype(np.float64)
    held = np.zeros(len(x))
    for name in ("particle_film_ice", "particle_deposit") if stores else ():
        if state.has(name):
            held += state.live_particles(name).astype(np.float64)
    ice = np.where(ph == int(ICE), m, 0.0) + np.where(ph >= int(ICE), held, 0.0)
    s, phi, r = axis_coordinates(x, polylines)
    masses, volumes = [], []
    for a0 in np.arange(-top, top, sector):
        for z0 in np.arange(0.0, s.max() + slab, slab):
            col = (phi >= a0) & (phi < a0 + sector) & (s >= z0) & (s < z0 + slab)
            grown = col & (ph == int(ICE))
            mass = float(ice[col].sum())
            if mass <= 0.0 or not grown.any():
                continue
            r_out = float(r[grown].max()) + r_d
            masses.append(mass)
            volumes.append(math.radians(sector) / 2.0 * (r_out**2 - radius**2) * slab)
    on_top = float(ice[np.abs(phi) < 15.0].sum()) / 30.0
    flanks = float(ice[np.abs(np.abs(phi) - 90.0) < 15.0].sum()) / 60.0
    masses, volumes = np.array(masses), np.array(volumes)
    return {"density": float(masses.sum() / volumes.sum()) if len(masses) else 0.0,
            "median": float(np.median(masses / volumes)) if len(masses) else 0.0,
            "top_vs_flank": on_top / flanks if flanks > 0.0 else math.inf, "columns": len(masses)}


def water_ledger(sim, film) -> tuple[float, float]:
    """(all the water of the run [kg]: particles, film, its ice, deposits, what left the domain; the rain emitted
    [kg]) (host)."""
    st = sim.state
    removed = float(st.particles_removed_mass.numpy()[0]) if st.has("particles_removed_mass") else 0.0
    return sum(film.water(st).values()) + removed, float(st.rain_mass_emitted.numpy()[0])


def main(argv=None) -> None:
    """Run a branch scene file with the film stage and print its deposit's measures and ledger."""
    import argparse
    import time

    from glaze_core.runner import plan_file, simulation_from_plan

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--sector", type=float, default=30.0, help="column width about the axis [deg]")
    ap.add_argument("--slab", type=float, default=6.0, help="column length along the axis [particle radii]")
    args = ap.parse_args(argv)
    p = plan_file(args.scene)
    sim = simulation_from_plan(p)
    film = next(st for st in sim.stages if st.key == "film/lubrication")
    t = time.perf_counter()
    sim.run(args.steps, progress=False)
    wall = time.perf_counter() - t
    sp = p.config.scene.params
    r_d = p.config.particles.radius
    cols = {"sector": args.sector, "slab": args.slab * r_d}
    d = branch_deposit(sim.state, sp["polylines"], sp["radius"], r_d, **cols)
    bare = branch_deposit(sim.state, sp["polylines"], sp["radius"], r_d, stores=False, **cols)
    water, rain = water_ledger(sim, film)
    diag = film.diagnostics(sim.state)
    print(f"{args.scene}: {args.steps or p.config.simulation.steps} steps in {wall:.1f} s")
    print(f"apparent density over the top (|phi| < 60 deg, {d['columns']} columns of {args.sector:g} deg x "
          f"{args.slab:g} r_d): {d['density'] / 1000:.3f} g/cm3 "
          f"(median column {d['median'] / 1000:.3f}); the ICE particles alone: {bare['density'] / 1000:.3f} g/cm3 "
          f"(median column {bare['median'] / 1000:.3f})")
    print(f"ice within 15 deg of the top / on the flanks, per degree: {d['top_vs_flank']:.2f}")
    print(f"water {water * 1e3:.5f} g against rain emitted {rain * 1e3:.5f} g (relative {(water - rain) / rain:.1e}); "
          f"frozen {diag['film_frozen_kg'] * 1e3:.4f} g, joined the film {diag['film_joined_kg'] * 1e3:.4f} g, "
          f"ice particles made {diag['film_particles_made']:.0f}, drops shed {diag['film_drops_shed']:.0f}")


if __name__ == "__main__":
    main()
