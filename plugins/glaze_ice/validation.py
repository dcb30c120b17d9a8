"""Validation scenes assembled in code (used by the tests and ``examples/cylinder/jones.py``).

``jones_cylinder`` rains on a horizontal cylinder (axis z) with every impinging drop
frozen (``freeze/threshold`` at T_m) and returns the accreted ice mass per metre and hour
next to Jones (1998). Two pipelines:

- ``"particles"``: ``advect/ballistic`` without gravity: drops keep their entry velocity
  (Atlas fall speed plus wind) and stop at the first contact;
- ``"flip"``: the paper's pipeline, emit → p2g → forces (gravity, drag toward the wind) →
  exchange/fourier → conduction/crank_nicolson → projection → g2p → advect/rk → freeze,
  with the air held (the open sky) and the storm unscaled (k = 1); the rain flies
  ballistically (``advect/rk`` ``rain = "ballistic"``), as in the particle pipeline without
  gravity or drag, until it touches the cylinder, where it freezes.
"""

from __future__ import annotations

import math

import numpy as np

from glaze_core import SceneBuilderAPI, simulate
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER

from .common import ice_mass
from .rain import MM_PER_H, jones_flux, jones_thickness_rate
from .sticking import nusselt_wall_friction


def cylinder_rain_scene(radius, rain_rate, wind, length, time, dt, particle_radius, cell_size, slope, D_min, D_max, device,
                   seed, capacity, max_upwind, v_min):
    """The cylinder-in-rain scene up to its emitter (a SceneBuilderAPI) and its geometry."""
    h = cell_size
    gap = 1.2 * 9.65 * dt + 2 * h  # the emitter sits above the cylinder by more than a substep's fall
    tilt_run = abs(wind) / v_min * (gap + 2 * radius) if wind else 0.0
    half_w = radius + 3 * particle_radius + 2 * h
    x_lo = -half_w - (tilt_run if wind > 0 else 0.0)
    x_hi = half_w + (tilt_run if wind < 0 else 0.0)
    x_lo = max(x_lo, -half_w - max_upwind)  # upwind extent of the emitter, capped
    x_hi = min(x_hi, half_w + max_upwind)
    nx = int(math.ceil((x_hi - x_lo) / h)) + 2
    y_lo = -radius - 2 * h
    ny = int(math.ceil((radius + gap + h - y_lo) / h)) + 1
    nz = max(1, int(round(length / h)))
    L = nz * h
    origin = (x_lo - h, y_lo, 0.0)
    top = radius + gap
    steps = int(round(time / dt))
    rho = 1000.0
    area = (x_hi - x_lo) * L
    n_solid = int(2 * math.pi * radius / (2 * particle_radius) + 1) * (int(L / (2 * particle_radius)) + 1)
    cap = capacity or n_solid + int(rho * rain_rate * area * time / (rho * 4 / 3 * math.pi * particle_radius**3) * 3 + 4000)
    emit = dict(emitter_min=(x_lo, top, 0.0), emitter_max=(x_hi, top, L), D_min=D_min, D_max=D_max, temperature=268.15,
                on_overflow="error", wind=(wind, 0.0, 0.0))
    if slope is not None:
        emit["slope"] = slope
    b = (SceneBuilderAPI(dt=dt, steps=steps, grid=(nx, ny, nz), cell_size=h, origin=origin, device=device, seed=seed,
                         check_every=max(1, steps // 4))
         .particles(cap, particle_radius)
         .materials(liquid={"density": rho, "specific_heat": 4217.0, "conductivity": 0.569})
         .scene("cylinder", T_air=268.15, rain_rate=rain_rate, wind=(wind, 0.0, 0.0), centre=(0.0, 0.0),
                radius=radius, layers=1)
         .stage("emit", "marshall_palmer", **emit))
    return b, dict(L=L, steps=steps, dt=dt, area=area, r_eff=radius + particle_radius)


def delivered_rain(doc: dict, geom: dict) -> dict:
    """Measure the rain the emitter of the scene document ``doc`` delivers (the same seed and stage index give the same drops as the
    full run): its mass flux F = Σm/(A·t) [kg m⁻² s⁻¹] and liquid water content W = Σ(m/|v_y|)/(A·t) [kg/m³]
    over the emitted particles, and the mass per metre that straight lines from the emitted particles (the
    rain's paths without gravity or drag) bring within r_eff = R + r_d of the cylinder's axis before the run
    ends [kg/m] — the capture of an ideal ballistic pipeline on exactly these drops, with the ids of the
    particles it catches. The emitter runs alone (no advect: the particles stay where they were born)."""
    sim = simulate(doc)
    st = sim.state
    n0 = int(st.particle_count.numpy()[0])
    born = []
    for _ in range(geom["steps"]):
        sim.step()
        born.append(int(st.particle_count.numpy()[0]))
    x = st.live_particles("particle_x").astype(np.float64)[n0:]
    v = st.live_particles("particle_v").astype(np.float64)[n0:]
    m = st.live_particles("particle_mass").astype(np.float64)[n0:]
    ids = st.live_particles("particle_id")[n0:]
    step_of = np.searchsorted(np.asarray(born) - n0, np.arange(len(m)), side="right")  # the step that emitted it
    remaining = (geom["steps"] - step_of) * geom["dt"]  # advect moves it once in its own step, then every step
    t_run = geom["steps"] * geom["dt"]
    F = m.sum() / (geom["area"] * t_run)
    W = np.sum(m / np.abs(v[:, 1])) / (geom["area"] * t_run)
    p, u = x[:, :2], v[:, :2]
    speed = np.linalg.norm(u, axis=1)
    e = u / speed[:, None]
    along = -np.sum(p * e, axis=1)  # path length to the closest approach to the axis
    miss = np.abs(p[:, 0] * e[:, 1] - p[:, 1] * e[:, 0])
    r = geom["r_eff"]
    hit = (miss < r) & (along > 0)
    t_hit = (along - np.sqrt(np.maximum(r * r - miss * miss, 0.0))) / speed
    hit &= t_hit <= remaining
    return {"F": float(F), "W": float(W), "ballistic_kg_per_m": float(m[hit].sum() / geom["L"]),
            "hit_ids": ids[hit], "emitted_kg": float(m.sum())}


def jones_cylinder(radius: float = 0.01, rain_rate: float = 25 * MM_PER_H, wind: float = 0.0,
                   length: float = 0.6, time: float = 14.0, dt: float = 0.02, particle_radius: float = 5e-4,
                   cell_size: float = 5e-3, slope: float | None = 4000.0, D_min: float = 2e-4,
                   D_max: float = 3e-3, device: str = "cpu", seed: int = 0, capacity: int | None = None,
                   max_upwind: float = 0.3, v_min: float = 1.0, pipeline: str = "particles",
                   contact_distance: float = 1.25, measure_rain: bool = True) -> dict:
    """Run the cylinder-in-rain scene and compare with Jones (1998). Lengths in m, times in s.

    With wind the emitter reaches upwind by V/v_min·(fall height) so that drops down to
    ``v_min`` [m/s] still reach the cylinder, at most ``max_upwind`` [m]; slower drops of a
    longer drift are missed (an under-estimate at high wind).

    A long cylinder and a short time keep the accreted layer to less than a monolayer of
    particles: a covered surface captures at R + 3r_d instead of R + r_d (each ice particle
    stands for less ice than its sphere holds), which at 40 s on 0.2 m biased the mass 4 %
    high at R = 10 mm. The drop-size distribution does not enter Jones's model; a narrow one (``slope``
    4000 /m, D ≤ 3 mm: ~1 particle per drop) gives many small drops and so a low sampling
    noise in the captured mass for a given run time. ``slope=None`` uses Marshall–Palmer's Λ(R).
    """
    b, geom = cylinder_rain_scene(radius, rain_rate, wind, length, time, dt, particle_radius, cell_size, slope, D_min,
                             D_max, device, seed, capacity, max_upwind, v_min)
    rain = delivered_rain(b.document(), geom) if measure_rain else None
    steps, L = geom["steps"], geom["L"]
    if pipeline == "particles":
        b = b.stage("advect", "ballistic", gravity=(0.0, 0.0, 0.0), drag_time=0.0, on_contact="stop")
    elif pipeline == "flip":
        b = (b.stage("p2g", "flip", open_walls=["x-", "x+", "y-"])
             .stage("forces", "gravity_wind", wind=(wind, 0.0, 0.0), wind_applies_to="all")
             .stage("exchange", "fourier")
             .stage("conduction", "crank_nicolson")
             .stage("projection", "pcg")
             .stage("g2p", "flip")
             .stage("advect", "rk", max_speed=12.0, gravity=(0.0, 0.0, 0.0), drag_time=0.0))
    else:
        raise ValueError(f"pipeline {pipeline!r}: 'particles' or 'flip'")
    b = b.stage("freeze", "threshold", contact_distance=contact_distance)
    sim = b.build()
    summary = sim.run(progress=False)
    st = sim.state
    ph = st.live_particles("particle_phase")
    m = st.live_particles("particle_mass").astype(np.float64)
    x = st.live_particles("particle_x").astype(np.float64)
    ice = ph == ICE
    frozen = float(m[ice].sum())
    t_hours = steps * dt / 3600.0
    per_m_h = frozen / L / t_hours
    r_eff = radius + particle_radius  # a drop particle touches when its centre is r_d from the surface
    jones_w = jones_flux(rain_rate, abs(wind))
    jones_per_m_h = jones_w * 2 * r_eff * 3600.0
    thickness = per_m_h / (math.pi * 2 * r_eff * 900.0)  # m/h, Jones's ρ_ice = 900
    ang = np.arctan2(x[ice, 0], x[ice, 1])  # from +y (top), positive toward +x
    mean_dir = math.degrees(math.atan2(np.sum(m[ice] * np.sin(ang)), np.sum(m[ice] * np.cos(ang)))) if ice.any() else 0.0
    emitter = next(s for s in sim.stages if s.slot == "emit")
    vbar = emitter.dist.mean_fall_speed_mass_weighted()
    flux_tilt = math.degrees(math.atan2(-wind, vbar))  # the ice faces into the flux: upwind of the top
    liquid = float(m[np.isin(ph, (SUPERCOOLED, WATER))].sum())
    out = {
        "ice_mass_kg": frozen, "ice_kg_per_m_per_h": per_m_h, "jones_kg_per_m_per_h": jones_per_m_h,
        "ratio": per_m_h / jones_per_m_h, "thickness_mm_per_h": thickness * 1e3,
        "jones_thickness_mm_per_h": jones_thickness_rate(rain_rate, abs(wind)) * 1e3 * 3600.0,
        "thickness_nominal_radius_mm_per_h": per_m_h / (math.pi * 2 * radius * 900.0) * 1e3,
        "ice_direction_deg": mean_dir, "flux_tilt_deg": flux_tilt,
        "jones_tilt_deg": -math.degrees(math.atan(3.6 * abs(wind) * 0.067 * (rain_rate / MM_PER_H) ** 0.846
                                                  / max(rain_rate / MM_PER_H, 1e-12))) * (1 if wind >= 0 else -1),
        "emitted_kg": float(st.rain_mass_emitted.numpy()[0]), "removed_kg": float(st.particles_removed_mass.numpy()[0]),
        "liquid_kg": liquid, "particles": int(len(ph)), "wall_s": summary["wall_s"], "length_m": L,
        "captured_particles": int(ice.sum()),
    }
    if rain is not None:
        ids = st.live_particles("particle_id")
        caught = np.isin(ids, rain["hit_ids"])
        own_w = math.hypot(rain["F"], rain["W"] * abs(wind))  # Jones's model with the delivered rain's W
        out.update({
            "rain_flux_kg_m2_s": rain["F"], "rain_W_kg_m3": rain["W"],
            "jones_W_kg_m3": 1e-3 * 0.067 * (rain_rate / MM_PER_H) ** 0.846,
            "jones_own_W_kg_per_m_per_h": own_w * 2 * r_eff * 3600.0,
            "ratio_own_W": per_m_h / (own_w * 2 * r_eff * 3600.0),
            "ballistic_kg_per_m_per_h": rain["ballistic_kg_per_m"] / t_hours,
            "ratio_ballistic": frozen / L / rain["ballistic_kg_per_m"],
            "ice_off_path_kg": float(m[ice & ~caught].sum()), "on_path_not_ice_kg": float(
                rain["ballistic_kg_per_m"] * L - m[ice & caught].sum()),
        })
    return out


def wet_growth_scene(radius: float = 0.006, rain_rate: float = 25 * MM_PER_H, T_air: float = 268.15,
                        time_lapse: float = 1000.0, length: float = 0.02, time: float = 3.0, dt: float = 0.002,
                        particle_radius: float = 5e-4, cell_size: float = 4e-3, device: str = "cpu",
                        seed: int = 0, pipeline: str = "particles", contact_distance: float = 1.25,
                        adhesion: bool = True, balance: str = "surface", D_min: float | None = None,
                        skin_conduction: bool = True, growth: str = "whole"):
    """The scene of :func:`wet_growth_cylinder` (its arguments), up to ``build()``: a SceneBuilderAPI whose
    ``steps`` are the first half of ``time``."""
    h = cell_size
    top = radius + 0.03
    nx = int(math.ceil(2 * (radius + 3 * h) / h))
    ny = int(math.ceil((top + h + radius + 4 * h) / h))
    nz = max(1, int(round(length / h)))
    L = nz * h
    origin = (-0.5 * nx * h, -radius - 4 * h, 0.0)
    steps = int(round(time / dt))
    half = radius + 2 * particle_radius
    b = (SceneBuilderAPI(dt=dt, steps=steps // 2, grid=(nx, ny, nz), cell_size=h, origin=origin, device=device,
                         seed=seed, check_every=max(1, steps // 4))
         .particles(60000, particle_radius)
         .scene("cylinder", T_air=T_air, rain_rate=rain_rate, centre=(0.0, 0.0), radius=radius, layers=1,
                time_lapse=time_lapse)
         .stage("emit", "marshall_palmer", emitter_min=(-half, top, 0.0), emitter_max=(half, top, L), slope=4000.0,
                D_min=D_min if D_min is not None else 2.0 * particle_radius, D_max=3e-3))
    if pipeline == "particles":
        b = (b.stage("advect", "ballistic")
             .stage("sticking", "paper", preset="physical", wall_friction=1.0, liquid_push=0.5))
    elif pipeline == "flip":
        b = b.stage("p2g", "flip", open_walls=["x-", "x+", "y-"], solid="levelset").stage("forces", "gravity_wind")
        if adhesion:
            b = b.stage("adhesion", "wetting")
        b = (b.stage("exchange", "fourier")
             .stage("conduction", "crank_nicolson")
             .stage("projection", "pcg")
             .stage("g2p", "flip")
             .stage("advect", "rk", max_speed=12.0, max_substeps=128))
        if adhesion:  # the wall shear of a film thinner than a cell (Nusselt), as in the drainage test
            b = b.stage("sticking", "none", wall_friction=nusselt_wall_friction(dt, particle_radius))
        else:
            b = b.stage("sticking", "paper", preset="physical", wall_friction=1.0)
    else:
        raise ValueError(f"pipeline {pipeline!r}: 'particles' or 'flip'")
    b = b.stage("freeze", "heat_balance", preset="physical", contact_distance=contact_distance, balance=balance,
                   **({"skin_conduction": skin_conduction, "growth": growth} if balance == "surface" else {}))
    return b


def wet_growth_cylinder(radius: float = 0.006, rain_rate: float = 25 * MM_PER_H, T_air: float = 268.15,
                        time_lapse: float = 1000.0, length: float = 0.02, time: float = 3.0, dt: float = 0.002,
                        particle_radius: float = 5e-4, cell_size: float = 4e-3, device: str = "cpu",
                        seed: int = 0, pipeline: str = "particles", contact_distance: float = 1.25,
                        adhesion: bool = True, balance: str = "surface", D_min: float | None = None,
                        skin_conduction: bool = True, growth: str = "whole") -> dict:
    """Rain on a horizontal cylinder (axis z) in the wet regime (n < 1) with the physical heat balance, and the
    ice rate next to the heat-limited one. ``pipeline``: ``"particles"`` (advect/ballistic, sticking with
    ``liquid_push``) or ``"flip"`` (the paper's: emit → p2g (level-set solid) → forces → exchange/fourier →
    conduction/crank_nicolson → projection → g2p → advect/rk (ballistic rain) → sticking → freeze, air held);
    FLIP needs cells larger than 2r_d (``cell_size``). With ``adhesion`` the FLIP film clings by
    ``adhesion/wetting`` before the projection and feels the wall shear of a film thinner than a cell
    (``sticking/none`` with Nusselt's wall friction 1 − exp(−3ν·dt/r_d²)); without, by the physical
    ``sticking/paper`` with full wall friction. ``balance``: the freeze stage's (``"surface"``, the wetted surface's
    heat loss, or the paper's ``"particle"``); ``skin_conduction``: the surface balance's lateral conduction of
    the dry patches' cold (``freeze.surface.SkinConduction``); ``growth``: its ``"whole"``-particle or ``"layer"``
    growth (``freeze.layer``; the ice then includes the deposits below a particle's mass). The rain's drops are at least ``D_min`` (default
    2r_d) across: a smaller drop is one particle of full size and little mass, which freezes into a full sphere of ice and puffs
    the deposit (and its surface) up; the heat-limited rate does not depend on the drop size.

    Heat-limited rate per metre: the surface loses q = −(Qs+Qi)/π per unit *surface* area (eqs. 10–11
    are per projected area, hence their π) over the wetted circumference 2π(R + r_d), so
    dm/dt = k·q·2π(R + r_d)/L_f = n · (k·w·2(R + r_d)); the rest of the impinging water runs off.
    The first half of ``time`` wets the cylinder (the attached integral needs H_f/(k·q) to reach
    its first freeze); the rate is measured over the second half, with the run-off (what left the domain, as
    drips off the floor) over the same span, and, sampled every 25 substeps, the wetted patches' area (fixed
    particles with liquid within the contact distance) and all patches' area over the cylinder's 2π(R + r_d)·L
    (``balance = "surface"``), and the surface balance's heat ledger at the end. ``ratio`` is the ice rate over the
    bare cylinder's heat-limited rate; ``ratio_own_surface`` over the heat-limited rate of the deposit's own surface
    (all patches, their mean over the second half), which a porous deposit makes larger than the cylinder's."""
    from .freeze import PRESETS
    from .timelapse import freezing_fraction, surface_heat_flux

    b = wet_growth_scene(radius, rain_rate, T_air, time_lapse, length, time, dt, particle_radius, cell_size, device,
                         seed, pipeline, contact_distance, adhesion, balance, D_min, skin_conduction, growth)
    h = cell_size
    nz = max(1, int(round(length / h)))
    L = nz * h
    steps = int(round(time / dt))
    sim = b.build()
    lapse = sim.plan.context.scene.lapse  # the storm compression k the run applies (the scene's time_lapse)
    sim.run(progress=False)

    freeze = next(s for s in sim.stages if s.slot == "freeze")
    reach = freeze.params.contact_distance * 2.0 * particle_radius

    def attached_liquid(st):
        """(liquid within the freeze stage's contact distance of ice or solid [kg], its mean cooling integral
        [J/m²], the patches with liquid that near, the patches of all fixed particles [m²]; 0 without patches)."""
        from scipy.spatial import cKDTree

        ph = st.live_particles("particle_phase")
        x = st.live_particles("particle_x").astype(np.float64)
        liq = np.isin(ph, (SUPERCOOLED, WATER))
        fixed = np.isin(ph, (ICE, SOLID))
        if not liq.any():
            return 0.0, 0.0, 0.0, 0.0
        d, _ = cKDTree(x[fixed]).query(x[liq], distance_upper_bound=reach)
        m = st.live_particles("particle_mass").astype(np.float64)[liq][np.isfinite(d)]
        cooling = st.live_particles("particle_cooling").astype(np.float64)[liq][np.isfinite(d)]
        wet_area = all_area = 0.0
        if "particle_surface_area" in st.fields:
            patch = st.live_particles("particle_surface_area").astype(np.float64)[fixed]
            dw, _ = cKDTree(x[liq]).query(x[fixed], distance_upper_bound=reach)
            wet_area, all_area = float(patch[np.isfinite(dw)].sum()), float(patch.sum())
        return float(m.sum()), float(np.sum(m * cooling) / max(m.sum(), 1e-30)), wet_area, all_area

    def removed(st):  # liquid that left the domain (dripped off the floor or the open sides) [kg]
        return float(st.particles_removed_heat.numpy()[0][0])

    m0, out0 = ice_mass(sim.state), removed(sim.state)
    samples = []
    for i in range(steps - steps // 2):
        sim.step()
        if i % 25 == 0:
            samples.append(attached_liquid(sim.state))
    m1 = ice_mass(sim.state)
    span = (steps - steps // 2) * dt
    rate = (m1 - m0) / L / span  # kg/(m s), simulated
    r_eff = radius + particle_radius
    w_sim = lapse * jones_flux(rain_rate, 0.0)
    c = PRESETS["physical"]
    q = -surface_heat_flux(T_air, c["h_a"], c["L_e"], c["h_v"], c["delta_rho_v"]) / math.pi  # W/m² of surface
    heat_limited = lapse * q * 2 * math.pi * r_eff / c["L_f"]
    n = freezing_fraction(T_air, rain_rate, 0.0, c["h_a"], c["L_e"], c["h_v"], c["delta_rho_v"], c["L_f"])
    st = sim.state
    # an attached particle freezes after H_f/(k·|Qs+Qi|) of attachment whatever its mass, so attached liquid
    # M_att that stays attached freezes at M_att·k·|Qs+Qi|/H_f: the rate the freeze law implies
    m_att = float(np.mean([a[0] for a in samples]))
    progress = float(np.mean([a[1] for a in samples])) / freeze.H_f  # 1/2 if attached water stays until it freezes
    implied = m_att * lapse * math.pi * q / freeze.H_f / L
    nominal = 2 * math.pi * r_eff * L  # the cylinder's surface, where a touching liquid particle's centre lies [m²]
    d = freeze.diagnostics(sim.state)
    return {"ice_rate_kg_m_s": rate, "heat_limited_kg_m_s": heat_limited, "ratio": rate / heat_limited,
            "attached_liquid_kg": m_att, "attached_implied_kg_m_s": implied, "attached_cooling_over_H_f": progress,
            "attached_needed_kg": heat_limited * L * freeze.H_f / (lapse * math.pi * q),
            "impinging_kg_m_s": w_sim * 2 * r_eff, "n": n, "H_f": freeze.H_f,
            "removed_kg": removed(st), "runoff_rate_kg_m_s": (removed(st) - out0) / L / span,
            "wet_area_over_nominal": float(np.mean([a[2] for a in samples])) / nominal,
            "patch_area_over_nominal": float(np.mean([a[3] for a in samples])) / nominal,
            "ratio_own_surface": rate / heat_limited / max(float(np.mean([a[3] for a in samples])) / nominal, 1e-30),
            **{k: v for k, v in d.items() if k.startswith(("surface_heat", "layer_"))},
            "emitted_kg": float(st.rain_mass_emitted.numpy()[0]), "ice_kg": m1,
            "liquid_kg": float(st.live_particles("particle_mass").astype(np.float64)[st.live_particles("particle_phase") <= 1].sum())}


def _slab_diameter(xz: np.ndarray, r_d: float) -> float:
    """Diameter [m] of the circle with the area of the particles' footprint in one horizontal slab: the convex
    hull of their centres (x–z, m) dilated by r_d (area A + perimeter·r_d + π r_d²)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xz) >= 3:
        try:
            hull = ConvexHull(xz)
            area = hull.volume + hull.area * r_d + math.pi * r_d * r_d  # 2-D: volume = area, area = perimeter
            return 2.0 * math.sqrt(area / math.pi)
        except QhullError:  # collinear centres: fall back to their span
            pass
    span = float(np.max(np.linalg.norm(xz - xz[0], axis=1))) if len(xz) > 1 else 0.0
    return span + 2.0 * r_d


def _cross_section(pts: np.ndarray, y: float, axis: np.ndarray, r_d: float, link: float, slab: float) -> float:
    """Diameter [m] of the icicle whose axis passes through ``axis`` (x, z) [m], at height y: the x–z connected
    set (``link``) of the particles of the slab |y' − y| ≤ slab/2 nearest the axis (``_slab_diameter``); 0 if the
    slab holds no particle within ``link`` of the axis."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    xz = pts[np.abs(pts[:, 1] - y) <= 0.5 * slab][:, [0, 2]]
    if not len(xz):
        return 0.0
    near = np.linalg.norm(xz - axis, axis=1)
    if near.min() > link:
        return 0.0
    tree = cKDTree(xz)
    _, label = connected_components(tree.sparse_distance_matrix(tree, link, output_type="coo_matrix"), directed=False)
    return _slab_diameter(xz[label == label[np.argmin(near)]], r_d)


def _bottom_of(pts: np.ndarray, i: int, link: float, slab: float) -> np.ndarray:
    """Indices of the particles of ``pts`` in the x–z connected set (``link``) around particle i within a
    ``slab`` above its height: the bottom of the icicle whose lowest particle i is."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    near = np.flatnonzero((pts[:, 1] >= pts[i, 1] - 1e-12) & (pts[:, 1] <= pts[i, 1] + slab))
    tree = cKDTree(pts[near][:, [0, 2]])
    _, label = connected_components(tree.sparse_distance_matrix(tree, link, output_type="coo_matrix"), directed=False)
    return near[label == label[np.flatnonzero(near == i)[0]]]


def _strand_labels(pts: np.ndarray, link: float) -> tuple[int, np.ndarray]:
    """The connected sets of ``pts`` [(n, 3) m] (particles within ``link`` [m]): their number and each particle's
    label."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(pts).query_pairs(link, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    return connected_components(graph, directed=False)


def _strand_sizes(pts: np.ndarray, mass: np.ndarray, n: int, label: np.ndarray, r_d: float, rho_ice: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per connected set (``_strand_labels``): its length ℓ [m] (vertical span + 2r_d), mass M [kg] and
    mass-equivalent diameter √(4M/(π·ρ_ice·ℓ)) [m]."""
    top = np.full(n, -np.inf)
    bottom = np.full(n, np.inf)
    np.maximum.at(top, label, pts[:, 1])
    np.minimum.at(bottom, label, pts[:, 1])
    length = top - bottom + 2.0 * r_d
    M = np.bincount(label, weights=mass, minlength=n)
    return length, M, np.sqrt(4.0 * M / (math.pi * rho_ice * length))


def _ice_mass(snap) -> np.ndarray:
    """Each particle's ice [kg]: ``particle_mass`` plus, with layer growth, ``particle_deposit``."""
    m = np.asarray(snap["particle_mass"], np.float64)
    if "particle_deposit" in snap:  # layer growth: the ice a particle holds below a particle's mass
        m = m + np.asarray(snap["particle_deposit"], np.float64)
    return m


def find_icicles(snap, r_d: float, link: float, depth: float | None = None, slab: float | None = None,
                 separation: float | None = None, tips: np.ndarray | None = None, rho_ice: float = 917.0) -> dict:
    """The icicles of one snapshot (a mapping with ``particle_x`` [m, (n, 3)] and ``particle_phase``).

    The branch's underside is y_b = min(y of the SOLID particles) − r_d ("up" is +y); hanging ice is every ICE
    particle whose centre lies more than ``depth`` (default 2·r_d: deeper than a one-particle coat) below y_b.
    The tips are the local minima (no hanging particle within ``link`` lies lower), taken lowest first: the
    lowest is a tip, and so is every next lowest one farther than ``separation`` (default 8·r_d) in x–z from all tips found
    and not part of their bottoms (the x–z connected set within a slab above a tip, ``_bottom_of``) (or, given ``tips`` [(k, 2) x–z, m], the lowest hanging particle within separation/2 of each). For each
    icicle: its length L = y_b − (tip y − r_d) [m], from the branch's underside to the tip, and its diameters
    at half its length (``D_mid``) and at its root, y_b − depth (``D_root``) [m]: the equal-area diameter of the
    x–z connected set of the hanging ice in a ``slab`` (default 4·r_d) nearest the tip's vertical
    (``_cross_section``: adjacent icicles that merge at the root give one wide root). With ``particle_mass``
    (and layer growth's ``particle_deposit``) in the snapshot, also ``D_eq`` [m]: the mass-equivalent diameter
    √(4M/(π·ρ_ice·ℓ)) of the connected hanging ice (particles within ``link``) that holds the tip, of mass M
    and length ℓ (its vertical span + 2r_d; ``hanging_strands``' strand), which follows a slanted or branching
    icicle and resolves a thickening below a particle (0 where no icicle is found). Returns
    ``{"y_b": y_b, "icicles": [{"x", "z", "L", "D_mid", "D_root"[, "D_eq"]}, ...]}`` (deepest first when
    searching)."""
    from glaze_core.phases import ICE, SOLID

    depth = 2.0 * r_d if depth is None else depth
    slab = 4.0 * r_d if slab is None else slab
    separation = 8.0 * r_d if separation is None else separation
    x, ph = np.asarray(snap["particle_x"], np.float64), np.asarray(snap["particle_phase"])
    y_b = float(x[ph == int(SOLID), 1].min()) - r_d
    hang = (ph == int(ICE)) & (x[:, 1] < y_b - depth)
    pts = x[hang]
    found = []  # the index in pts of each icicle's tip particle, None where none
    if tips is None:
        from scipy.spatial import cKDTree

        covered = np.zeros(len(pts), bool)
        if len(pts):  # a tip is a local minimum: no particle within the link lies lower
            lower = [min((pts[j, 1] for j in nb), default=np.inf) for nb in cKDTree(pts).query_ball_point(pts, link)]
            covered |= np.asarray(lower) < pts[:, 1] - 1e-9
        for i in np.argsort(pts[:, 1]):
            p = pts[i]
            if covered[i] or any(np.hypot(p[0] - pts[j, 0], p[2] - pts[j, 2]) <= separation for j in found):
                continue
            found.append(i)
            covered[_bottom_of(pts, i, link, slab)] = True  # a flat or blunt tip is one tip
    else:
        for t in np.asarray(tips, np.float64).reshape(-1, 2):
            near = np.flatnonzero(np.hypot(pts[:, 0] - t[0], pts[:, 2] - t[1]) <= 0.5 * separation)
            found.append(int(near[np.argmin(pts[near, 1])]) if len(near) else None)
    with_mass = "particle_mass" in snap
    if with_mass and len(pts):
        n, label = _strand_labels(pts, link)
        D_eq = _strand_sizes(pts, _ice_mass(snap)[hang], n, label, r_d, rho_ice)[2]
    out = []
    for i in found:
        if i is None:
            out.append({"x": math.nan, "z": math.nan, "L": 0.0, "D_mid": 0.0, "D_root": 0.0}
                       | ({"D_eq": 0.0} if with_mass else {}))
            continue
        p = pts[i]
        L = y_b - (p[1] - r_d)
        axis = p[[0, 2]]
        out.append({"x": float(p[0]), "z": float(p[2]), "L": L,
                    "D_mid": _cross_section(pts, y_b - 0.5 * L, axis, r_d, link, slab),
                    "D_root": _cross_section(pts, y_b - depth - 0.5 * slab, axis, r_d, link, slab)}
                   | ({"D_eq": float(D_eq[label[i]])} if with_mass else {}))
    return {"y_b": y_b, "icicles": out}


def hanging_strands(snap, r_d: float, link: float, depth: float | None = None, rho_ice: float = 917.0,
                    min_particles: int = 6) -> dict:
    """The hanging ice of one snapshot as strands, with no icicle tracking: the connected sets (particles within
    ``link`` [m]) of ICE more than ``depth`` (default 2·r_d) below the branch's underside y_b (as
    ``find_icicles``), of at least ``min_particles``. Per strand its length ℓ [m] (vertical span + 2r_d) and its
    mass-equivalent diameter D = √(4M/(π·ρ_ice·ℓ)) [m], the diameter of a solid ice cylinder of the strand's
    mass M [kg] and length (``particle_mass`` required, plus ``particle_deposit`` when stored; ρ_ice [kg/m³]): a thickening icicle's D grows whatever
    its slant or branching, where ``find_icicles``' cross-sections follow a vertical. Returns
    ``{"length": (n,) m, "diameter": (n,) m, "mass": (n,) kg}`` (empty arrays without hanging ice)."""
    from glaze_core.phases import ICE, SOLID

    depth = 2.0 * r_d if depth is None else depth
    x, ph = np.asarray(snap["particle_x"], np.float64), np.asarray(snap["particle_phase"])
    m = _ice_mass(snap)
    y_b = float(x[ph == int(SOLID), 1].min()) - r_d
    hang = (ph == int(ICE)) & (x[:, 1] < y_b - depth)
    pts, mass = x[hang], m[hang]
    empty = {"length": np.zeros(0), "diameter": np.zeros(0), "mass": np.zeros(0)}
    if len(pts) < min_particles:
        return empty
    n, label = _strand_labels(pts, link)
    keep = np.flatnonzero(np.bincount(label, minlength=n) >= min_particles)
    if not len(keep):
        return empty
    length, M, D = _strand_sizes(pts, mass, n, label, r_d, rho_ice)
    return {"length": length[keep], "diameter": D[keep], "mass": M[keep]}


def before_floor(snaps, floor: float, r_d: float, margin: float = 4.0) -> list:
    """The snapshots (oldest first) up to the last one before any ICE particle's centre comes within
    ``margin``·r_d of ``floor`` [m], the lowest y of the grid: an icicle that reaches the domain's floor cannot
    lengthen, so a growth fit that includes those snapshots reads the domain's depth, not the icicle's growth.
    All of them when none comes that near."""
    from glaze_core.phases import ICE

    for k, s in enumerate(snaps):
        x, ph = np.asarray(s["particle_x"]), np.asarray(s["particle_phase"])
        ice = ph == int(ICE)
        if ice.any() and float(x[ice, 1].min()) < floor + margin * r_d:
            return list(snaps[:k])
    return list(snaps)


def icicle_growth(snaps, r_d: float, link: float, min_length: float | None = None, t_from: float = 0.0,
                  time_lapse: float = 1.0, **kw) -> list[dict]:
    """Length and diameters over time of the icicles of the last snapshot, and their growth rates.

    ``snaps``: snapshots oldest first (``glaze_core.output.read_snapshots``). The icicles of the last one
    (``find_icicles``, at least ``min_length`` long, default 3·2r_d) are followed back along their verticals:
    at an earlier time an icicle is the lowest hanging ice within separation/2 of the final tip's x–z (ice does
    not move). dL/dt and dD/dt [m/s, simulated time] are least-squares slopes over the snapshots from ``t_from``
    [s] on where the icicle has length; ``ratio`` = (dL/dt)/(dD_mid/dt), ``ratio_root`` with D_root (∞ where
    the diameter grew by less than r_d/2 over the fit: a growth the particles do not resolve). With particle
    masses in the snapshots, also ``dD_eq_dt`` and ``ratio_eq`` = (dL/dt)/(dD_eq/dt) of the mass-equivalent
    diameter (``find_icicles``' ``D_eq``; ∞ where D_eq did not grow), which counts layer growth's deposits and
    follows a slanted icicle. ``time_lapse`` k converts to the storm's time: rates per storm hour are 3600/k
    times the simulated ones."""
    min_length = 6.0 * r_d if min_length is None else min_length
    final = [c for c in find_icicles(snaps[-1], r_d, link, **kw)["icicles"] if c["L"] >= min_length]
    if not final:
        return []
    tips = np.array([[c["x"], c["z"]] for c in final])
    series = [(s["time"], find_icicles(s, r_d, link, tips=tips, **kw)["icicles"]) for s in snaps if s["time"] >= t_from]
    result = []
    for k, ic in enumerate(final):
        rows = [(t, found[k]) for t, found in series if found[k]["L"] > 0.0]
        if len(rows) < 3:
            continue
        t = np.array([r[0] for r in rows])
        L, Dm, Dr = (np.array([r[1][key] for r in rows]) for key in ("L", "D_mid", "D_root"))
        dL, dDm, dDr = (float(np.polyfit(t, v, 1)[0]) for v in (L, Dm, Dr))
        resolved = 0.5 * r_d / (t[-1] - t[0])  # a diameter that grew less than r_d/2 over the fit: no rate

        def ratio(dD):
            return dL / dD if dD > resolved else math.inf

        per_h = 1e3 * 3600.0 / time_lapse  # [m/s simulated] → [mm per storm hour]
        one = {"x": ic["x"], "z": ic["z"], "t": t, "L": L, "D_mid": Dm, "D_root": Dr, "dL_dt": dL,
               "dD_mid_dt": dDm, "dD_root_dt": dDr, "ratio": ratio(dDm), "ratio_root": ratio(dDr),
               "dL_dt_mm_per_storm_h": dL * per_h, "dD_mid_dt_mm_per_storm_h": dDm * per_h}
        if "D_eq" in ic:
            De = np.array([r[1]["D_eq"] for r in rows])
            dDe = float(np.polyfit(t, De, 1)[0])
            one |= {"D_eq": De, "dD_eq_dt": dDe, "ratio_eq": dL / dDe if dDe > 0.0 else math.inf,
                    "dD_eq_dt_mm_per_storm_h": dDe * per_h}
        result.append(one)
    return result


def cylinder_heat_transfer(wind: float, diameter: float, k_air: float = 0.0241, nu_air: float = 1.32e-5,
                           prandtl: float = 0.71, rho_c_air: float = 1.30 * 1005.0, lewis: float = 0.86
                           ) -> tuple[float, float]:
    """h_a [W/(m²·K)] and h_v [m/s] of a cylinder of ``diameter`` [m] in a cross wind [m/s]: Churchill & Bernstein
    (1977, J. Heat Transfer 99:300), Nu = 0.3 + 0.62·Re^½·Pr^⅓/[1 + (0.4/Pr)^⅔]^¼·[1 + (Re/282000)^⅝]^⅘, and
    h_v = h_a/(ρc·Le^⅔) by the Chilton–Colburn analogy (as the ``physical`` preset's h_v); air near −2 °C."""
    re = wind * diameter / nu_air
    nu = 0.3 + 0.62 * re**0.5 * prandtl ** (1 / 3) / (1 + (0.4 / prandtl) ** (2 / 3)) ** 0.25 * (
        1 + (re / 282000.0) ** 0.625) ** 0.8
    h_a = nu * k_air / diameter
    return h_a, h_a / (rho_c_air * lewis ** (2 / 3))
