"""The glaze-ice plugin's contributions to ``glaze bench`` and ``glaze study`` (``glaze_lab`` hooks).

Bench group ``paper_branch``: the paper-sized glaze scene, every stage on (rain emission, P2G,
forces, particle↔cell exchange, Crank–Nicolson conduction, PCG projection, G2P, RK advection,
sticking, heat-balance freezing): a filled branch of SOLID particles along z in an n³ box of
h = 2.5 mm cells, its radius chosen so that the branch holds about 60 % of ``paper_particles``
(20,000), in 360 mm/h supercooled rain at −5 °C, ×50 time-lapse.

Study problems: ``cylinder`` (rain freezing on a horizontal cylinder against Jones (1998),
``validation.jones_cylinder``; knobs dt, particle radius, cell size, run length, wind; error
|ice mass / Jones − 1|) and ``laws`` (sticking law × freezing law on a small glaze branch scene;
known answer: water is conserved, emitted = ice + liquid + removed; error: the relative
residual). Stability scene ``glaze``: dt, substeps, air temperature, wind, rain rate, κ and grid
axes around a small glaze branch scene.
"""

from __future__ import annotations

import math

from glaze_core.physics import kelvin

PAPER_H = 2.5e-3  # [m] cell size of the paper-sized branch scene
PAPER_RADIUS = 1.0e-3  # [m] particle radius r_d (the paper's)
PAPER_TIME_LAPSE = 50.0  # storm time-lapse of the paper-sized scene (scene.params.time_lapse)


def branch_radius_for(particles: int, length: float, r: float = PAPER_RADIUS, spacing: float = 2.0) -> float:
    """Radius [m] of a filled tube of ``length`` whose samples (spacing·r apart) number about ``particles``."""
    return math.sqrt(particles * (spacing * r) ** 3 / (math.pi * length))


def paper_branch_document(n: int, particles: int, device: str) -> tuple[dict, str]:
    """The paper-sized scene's document and description: n³ cells of 2.5 mm, a branch of ~0.6·``particles``
    SOLID particles, rain, every stage."""
    h = PAPER_H
    L = n * h
    # ~60 % of the particles in the branch, the rest rain: a time-lapse rain (×50 denser than 360 mm/h) that
    # falls through the box in ~20 steps keeps a few thousand drops in flight at 128³
    R = min(branch_radius_for(int(0.6 * particles), L), 0.2 * L)
    cx, cy = 0.5 * L, 0.45 * L
    top = L - 2 * h
    doc = {
        "title": "paper-sized branch scene",
        "simulation": {"device": device, "dt": 2.0e-3, "steps": 1, "substeps": 1, "seed": 0},
        "grid": {"shape": [n, n, n], "cell_size": h},
        "particles": {"capacity": int(1.5 * particles) + 2048, "radius": PAPER_RADIUS},
        "scene": {"builder": "branch", "params": {
            "T_air": 268.15, "T_solid": 268.15, "rain_rate": 1.0e-4, "hold_air": False, "radius": R,
            "time_lapse": PAPER_TIME_LAPSE,
            "polylines": [[[cx, cy, 0.0], [cx, cy, L]]]}},
        "pipeline": [
            {"slot": "emit", "impl": "marshall_palmer",
             "params": {"emitter_min": [0.0, top - h, 0.0], "emitter_max": [L, top, L], "on_overflow": "drop"}},
            {"slot": "p2g", "impl": "flip", "params": {"open_walls": ["x-", "x+", "y-", "z-", "z+"]}},
            {"slot": "forces", "impl": "gravity_wind", "params": {}},
            {"slot": "exchange", "impl": "fourier", "params": {}},
            {"slot": "conduction", "impl": "crank_nicolson", "params": {"diffusivity": 1.9e-5}},
            {"slot": "projection", "impl": "pcg", "params": {}},
            {"slot": "g2p", "impl": "flip", "params": {}},
            {"slot": "advect", "impl": "rk", "params": {"max_speed": 12.0}},
            {"slot": "sticking", "impl": "paper", "params": {}},
            {"slot": "freeze", "impl": "heat_balance", "params": {"contact_distance": 2.0}},
        ],
        "observers": [],
    }
    return doc, (f"paper-sized branch scene: {n}³ cells of {h * 1e3:g} mm, a branch of "
                                      f"radius {R * 1e3:.1f} mm (~{int(0.6 * particles)} SOLID particles), "
                                      f"360 mm/h rain ×{PAPER_TIME_LAPSE:g} time-lapse at −5 °C, every stage on, "
                                      "dt 2 ms")


def bench_cases(lab) -> dict:
    """The bench group ``paper_branch`` (``lab``: ``glaze_lab.cases``, handed over by the hook)."""
    def paper_branch(opt, device):
        doc, description = paper_branch_document(opt.n, opt.paper_particles, device)
        return [lab.BenchScene("paper_branch", description, doc, targets=(
            lab.Target("paper-sized scene, plain ms per step", "ms_per_step_plain", 0.5, "ms"),))]

    return {"paper_branch": paper_branch}


def glaze_scene(n: int, device: str, *, dt: float = 2.0e-3, steps: int = 10, substeps: int = 1,
                T_air: float = 268.15, wind: float = 0.0, rain_rate: float = 1.0e-4, kappa_factor: float = 1.0,
                sticking: str = "paper", freeze: str = "heat_balance", particles: int | None = None,
                time_lapse: float | None = None) -> tuple[dict, dict]:
    """A small glaze scene with every stage on (``paper_branch`` at n³ cells), with the weather, dt, κ and
    laws set (``time_lapse`` None: real time, the scene's default); returns the document and the branch geometry
    (centre, radius)."""
    doc = paper_branch_document(n, particles if particles is not None else max(200, 4 * n * n), device)[0]
    doc["simulation"].update(dt=dt, steps=steps, substeps=substeps, check_every=max(1, steps))
    p = doc["scene"]["params"]
    p.update(T_air=T_air, T_solid=T_air, rain_rate=rain_rate, wind=[wind, 0.0, 0.0], time_lapse=time_lapse)
    for st in doc["pipeline"]:
        if st["slot"] == "forces":
            st["params"]["wind"] = [wind, 0.0, 0.0]
        if st["slot"] == "sticking":
            st["impl"] = sticking
            if sticking != "none":  # the law's preset κ (the paper's, Table 2) times the factor
                st["params"]["kappa_scale"] = kappa_factor
        if st["slot"] == "freeze":
            st["impl"] = freeze
        if st["slot"] == "advect":
            st["params"]["max_speed"] = max(12.0, 1.5 * wind + 12.0)
    return doc, {"centre": p["polylines"][0][0][:2], "radius": p["radius"]}


# ----------------------------------------------------------------------------- stability matrix


def _glaze_cell_document(params: dict, device: str) -> tuple[dict, dict]:
    kw = {k: v for k, v in params.items() if k not in ("n", "steps")}
    return glaze_scene(params["n"], device, steps=params["steps"], **kw)


def stability_scenes(lab, quick: bool) -> dict:
    """The ``glaze`` matrix (``lab``: ``glaze_lab.cases``, handed over by the hook)."""

    base = {"n": 12 if quick else 32, "steps": 8 if quick else 40}
    cells: list = []

    def glaze(axis, value, **kw):
        cells.append(lab.Cell(axis, value, "glaze", {**base, **kw}))

    for dt in ((1e-4, 1e-2, 1.0) if quick else (1e-4, 1e-3, 1e-2, 0.1, 1.0)):
        glaze("dt [s]", f"{dt:g}", dt=dt)
        if dt > 0.01:  # the same step with substeps of ≤ 10 ms, as the advection's refusal suggests
            sub = int(math.ceil(dt / 0.01 - 1e-9))
            glaze("dt [s] + substeps", f"{dt:g} / {sub}", dt=dt, substeps=sub, steps=2 if quick else 10)
    for T in ((-40, 0, 10) if quick else (-40, -20, -5, 0, 5, 10)):
        glaze("air [°C]", f"{T:+d}", T_air=kelvin(T))
    for V in ((0, 40) if quick else (0, 5, 10, 20, 40)):
        glaze("wind [m/s]", f"{V:g}", wind=float(V))
    for R in ((0, 200) if quick else (0, 1, 25, 100, 200)):
        glaze("rain [mm/h]", f"{R:g}", rain_rate=R / 3.6e6)
    for k in ((1, 100) if quick else (1, 10, 100)):
        glaze("κ [× paper]", f"{k:g}", kappa_factor=float(k))
    for g in ((8, 16) if quick else (8, 32, 64, 128, 256)):
        glaze("grid [n³] (glaze)", f"{g}", n=g)
    return {"glaze": lab.StabilityScene(cells, _glaze_cell_document)}


# ----------------------------------------------------------------------------- study problems


def cylinder_trials(lab, device: str, quick: bool) -> list:
    from .validation import jones_cylinder

    base = dict(time=4.0, length=0.05) if quick else dict(time=40.0, length=0.2)
    jones_cylinder(device=device, time=0.2, length=0.02)  # warm-up: module loads out of the timings
    plan: list[tuple[str, str, dict]] = []
    for dt in ((0.01, 0.04) if quick else (0.005, 0.01, 0.02, 0.04)):
        plan.append(("dt", f"{dt:g} s", {"dt": dt}))
    for r in ((5e-4, 1e-3) if quick else (2.5e-4, 5e-4, 1e-3)):
        # the helper's default capacity counts rain mass in particles of r_d, but a drop smaller than a particle
        # is one lighter particle: at r_d = 1 mm the store would overflow, so give it room
        plan.append(("particle radius", f"{r * 1e3:g} mm", {"particle_radius": r, "capacity": 200_000}))
    for h in ((5e-3, 1e-2) if quick else (2.5e-3, 5e-3, 1e-2)):
        plan.append(("cell size", f"{h * 1e3:g} mm", {"cell_size": h}))
    for f in ((0.5,) if quick else (0.25, 0.5, 2.0)):
        plan.append(("run length", f"{base['time'] * f:g} s simulated", {"time": base["time"] * f}))
    if not quick:
        plan.append(("wind", "5 m/s", {"wind": 5.0}))
    plan.append(("wind", "5 m/s, Marshall–Palmer sizes", {"wind": 5.0, "slope": None}))
    out = []
    for knob, setting, ch in plan:
        t = lab.Trial("cylinder", knob, setting, error_name="|ice mass / Jones 1998 − 1| [1]")
        try:
            kw = {**base, **ch}
            r = jones_cylinder(device=device, **kw)
            t.error = abs(r["ratio"] - 1.0)
            t.steps = int(round(kw["time"] / kw.get("dt", 0.02)))
            t.cost_s = float(r["wall_s"])
            t.ms_per_step = 1e3 * t.cost_s / t.steps
            t.metrics = {"ratio": r["ratio"], "captured_particles": r["captured_particles"],
                         "sampling_noise": 1.0 / math.sqrt(r["captured_particles"]) if r["captured_particles"] else None,
                         "ice_direction_deg": r["ice_direction_deg"], "flux_tilt_deg": r["flux_tilt_deg"],
                         "particles": r["particles"]}
        except Exception as exc:
            t.fail(exc)
        out.append(t)
    return out


def water_balance(sim) -> dict:
    """Water masses [kg] of a run: emitted = ice + liquid + removed, the residual and the ice fraction."""
    from .observers import mass_ledger

    m = mass_ledger(sim.state)
    emitted = m["emitted_kg"]
    return {**m, "relative_residual": abs(m["residual_kg"]) / emitted if emitted > 0 else None,
            "ice_fraction": m["ice_kg"] / emitted if emitted > 0 else None}


def laws_trials(lab, device: str, quick: bool) -> list:
    n, steps = (12, 60) if quick else (32, 400)
    out = []
    for sticking in ("paper", "smooth", "none"):
        for freeze in ("heat_balance", "threshold"):
            t = lab.Trial("laws", "sticking×freeze", f"{sticking} × {freeze}",
                      error_name="|emitted − (ice + liquid + removed)| / emitted [1]")
            try:
                doc, _ = glaze_scene(n, device, steps=steps, sticking=sticking, freeze=freeze)
                sim, summary = lab.timed_run(doc)
                t.metrics = water_balance(sim)
                t.error = t.metrics["relative_residual"]
                t.timed(summary)
                if t.error is None:
                    t.status, t.message = "no_data", "no rain reached the scene"
            except Exception as exc:
                t.fail(exc)
            out.append(t)
    return out

