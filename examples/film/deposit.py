"""The apparent density of a deposit on a horizontal cylinder, column by column (issue 28's measure).

A column is a sector of the shell around the cylinder's axis (along z): ``sector`` degrees wide about the axis,
``slab`` long along it. Its ice is the mass of the ICE particles whose centres lie in it, plus the film's ice not
yet a particle (``particle_film_ice``) and the deposits (``particle_deposit``) of the fixed particles in it. Its
volume lies between the object's surface (radius ``r_in``) and the deposit's outer surface there (the outermost
ICE particle's centre plus r_d), Δφ/2·(r_out² − r_in²)·Δz. The apparent density is the ice over the volume, summed
over the columns of the top (|φ| < 60°, φ = 0 straight up); the median column's is given too.
"""

from __future__ import annotations

import math

import numpy as np

from glaze_core.phases import ICE


def apparent_density(state, centre, r_in: float, r_d: float, z_range, sector: float = 10.0, slab: float = 1e-3,
                     top: float = 60.0, stores: bool = True) -> dict[str, float]:
    """{"density": Σ ice / Σ volume [kg/m³] over the top's columns, "median": the median column's [kg/m³],
    "thickness": the median column's r_out − r_in [m], "columns": how many held ice} (host; a state between
    steps). ``centre`` (x, y) [m], ``r_in`` the object's surface radius [m], ``z_range`` the columns' axial extent
    [m]; ``stores``: count the ice held below a particle's mass (film ice, deposits) too, which has mass but no
    place in the outer surface yet (up to a particle per element: it raises a thin deposit's density)."""
    x = state.live_particles("particle_x").astype(np.float64)
    ph = state.live_particles("particle_phase")
    m = state.live_particles("particle_mass").astype(np.float64)
    held = np.zeros(len(x))
    for name in ("particle_film_ice", "particle_deposit") if stores else ():
        if state.has(name):
            held += state.live_particles(name).astype(np.float64)
    dx, dy = x[:, 0] - centre[0], x[:, 1] - centre[1]
    r = np.hypot(dx, dy)
    phi = np.degrees(np.arctan2(dx, dy))  # 0 up
    ice = np.where(ph == int(ICE), m, 0.0) + np.where(ph >= int(ICE), held, 0.0)
    edges_phi = np.arange(-top, top + 1e-9, sector)
    edges_z = np.arange(z_range[0], z_range[1] + 1e-12, slab)
    masses, volumes, thick = [], [], []
    for a0, a1 in zip(edges_phi[:-1], edges_phi[1:]):
        for z0, z1 in zip(edges_z[:-1], edges_z[1:]):
            col = (phi >= a0) & (phi < a1) & (x[:, 2] >= z0) & (x[:, 2] < z1)
            mass = float(ice[col].sum())
            grown = col & (ph == int(ICE))
            if mass <= 0.0 or not grown.any():
                continue
            r_out = float(r[grown].max()) + r_d
            vol = math.radians(a1 - a0) / 2.0 * (r_out**2 - r_in**2) * (z1 - z0)
            masses.append(mass)
            volumes.append(vol)
            thick.append(r_out - r_in)
    masses, volumes = np.array(masses), np.array(volumes)
    if not len(masses):
        return {"density": 0.0, "median": 0.0, "thickness": 0.0, "columns": 0}
    return {"density": float(masses.sum() / volumes.sum()), "median": float(np.median(masses / volumes)),
            "thickness": float(np.median(thick)), "columns": len(masses)}


def main(argv=None) -> None:
    """Run a cylinder scene file (its scene must use the ``cylinder`` builder) and print its deposit's apparent
    density over the top's columns of the middle of its length, and the stage's ledger."""
    import argparse
    import time

    from glaze_core.runner import plan_file, simulation_from_plan

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--steps", type=int, default=None)
    args = ap.parse_args(argv)
    p = plan_file(args.scene)
    sim = simulation_from_plan(p)
    t = time.perf_counter()
    sim.run(args.steps, progress=False)
    wall = time.perf_counter() - t
    sp = p.config.scene.params
    z0, z1 = sp["z_range"]
    mid = 0.5 * (z0 + z1)
    r_d = p.config.particles.radius
    dens = apparent_density(sim.state, sp["centre"], sp["radius"], r_d, (mid - 1e-3, mid + 1e-3))
    bare = apparent_density(sim.state, sp["centre"], sp["radius"], r_d, (mid - 1e-3, mid + 1e-3), stores=False)
    film = next(st for st in sim.stages if st.key == "film/lubrication")
    d = film.diagnostics(sim.state)
    print(f"{args.scene}: {args.steps or p.config.simulation.steps} steps in {wall:.1f} s")
    print(f"apparent density over the top (|phi| < 60 deg, {dens['columns']} columns): "
          f"{dens['density'] / 1000:.3f} g/cm3 (median column {dens['median'] / 1000:.3f} g/cm3, "
          f"median thickness {dens['thickness'] * 1e3:.2f} mm); the ICE particles alone: "
          f"{bare['density'] / 1000:.3f} g/cm3 (median column {bare['median'] / 1000:.3f} g/cm3)")
    print(f"ice particles made {d['film_particles_made']:.0f}, film {d['film_mass_kg'] * 1e3:.4f} g, film ice not "
          f"yet particles {d['film_ice_kg'] * 1e3:.4f} g, frozen {d['film_frozen_kg'] * 1e3:.4f} g, impinged "
          f"{d['film_impinged_kg'] * 1e3:.4f} g, deposits without a site {d['film_deposits_without_site']:.0f}")


if __name__ == "__main__":
    main()
