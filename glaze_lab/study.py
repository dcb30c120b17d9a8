"""``glaze study``: the speed/accuracy trade on problems with known answers, and the stability matrix.

Problems (each a sweep of the knobs a user trades with, one knob at a time around a
baseline; every trial reports its cost and its error against the known answer):

- ``disc``: the paper's disc heat validation against the exact Bessel-series solution
  (``examples/disc/validate.py``: ``refined`` scenes, RMSE at τ = 0.1). Knobs: grid
  resolution, conduction scheme × dt, CG tolerance, grid-only vs particles + grid.
  Error: RMSE [K] over the disc's cells (grid method) or its particles.
- ``dam_break``: the 2-D dam break against Martin & Moyce (1952)
  (``examples/dam_break/plot_front.py``: ``vary``, ``front_series``, ``deviation``).
  Knobs: cells across the column, particles per cell, FLIP ratio / PIC / APIC,
  projection (PCG tolerance, Jacobi sweeps). Error: mean |relative deviation| of the
  surge front; also the RMS divergence left by the last projection and the volume error
  (liquid cells × h³ against the particles' volume).
- ``cylinder``: rain freezing on a horizontal cylinder against Jones (1998)
  (``glaze_ice.validation.jones_cylinder``). Knobs: dt, particle radius, cell size,
  run length (sampling). Error: |ice mass / Jones − 1|.
- ``laws``: sticking law × freezing law on a small glaze branch scene (every stage on).
  Known answer: water is conserved, rain emitted = ice + liquid + removed; error: the
  relative residual of that balance. The ice fraction is reported beside it.

Cost = synchronised median ms per step × steps to the problem's end time (the time to
solution; module compilation excluded), or the run's wall time where a helper only
returns that (cylinder, after a warm-up run). The Pareto front (no other trial both
cheaper and more accurate) is marked in the table and drawn in ``pareto_<problem>.png``.

``--extremes`` runs the stability matrix instead: one axis at a time around a small
glaze scene (dt, air temperature, wind, rain rate, κ) and FLIP scenes (grid size,
particle count); every cell reports ``completed``, ``clean_error`` (a ``GlazeError``, with
its message) or ``failure`` (NaN/inf, a crash, a particle inside the solid or outside
the domain).
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import statistics
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _load_example(rel: str, name: str):
    path = EXAMPLES / rel
    if not path.is_file():
        raise FileNotFoundError(f"{path} (the study reuses the shipped examples; run from a source checkout)")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@dataclass
class Trial:
    """One point of a sweep: which knob, its setting, what it cost and how far from the answer it is."""

    problem: str
    knob: str
    setting: str
    error: float | None = None
    error_name: str = ""
    cost_s: float | None = None
    ms_per_step: float | None = None
    steps: int | None = None
    metrics: dict = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    pareto: bool = False


def _timed_run(doc: dict):
    """Run a scene document with per-stage timing on; return (simulation, summary)."""
    from glaze_core.runner import simulate

    doc = copy.deepcopy(doc)
    doc["simulation"]["timing"] = True
    doc.pop("output", None)
    sim = simulate(doc)
    summary = sim.run(progress=False)
    return sim, summary


# ----------------------------------------------------------------------------- disc


def disc_trials(device: str, quick: bool) -> list[Trial]:
    from glaze_core.config import read_document

    val = _load_example("disc/validate.py", "glaze_disc_validate")
    docs = {"grid": read_document(EXAMPLES / "disc" / "grid.toml"),
            "particles": read_document(EXAMPLES / "disc" / "particles.toml")}
    base_n = 25 if quick else 50
    plan: list[tuple[str, str, str, int, dict]] = []  # knob, setting, method, n, changes
    for n in ((12, 25) if quick else (25, 50, 100, 200)):
        plan.append(("resolution", f"{n}² cells", "grid", n, {}))
    for n in ((12, 25) if quick else (25, 50, 100)):
        plan.append(("particles+grid", f"{n}² cells", "particles", n, {}))
    for scheme in ("crank_nicolson", "backward_euler", "explicit_euler"):
        for f in ((1.0, 4.0) if quick else (0.25, 1.0, 4.0)):
            ch = {"impl": scheme, "dt_factor": f}
            label = f"{scheme}, dt×{f:g}"
            if scheme == "explicit_euler":  # it supports only the staircase (cell-centre) held boundary
                ch["held_boundary"] = "cell"
                label += " (cell boundary)"
            plan.append(("scheme×dt", label, "grid", base_n, ch))
    for tol in ((1e-2, 1e-6) if quick else (1e-2, 1e-3, 1e-4, 1e-6, 1e-8)):
        plan.append(("cg tolerance", f"{tol:g}", "grid", base_n, {"tolerance": tol, "absolute_tolerance": 0.0}))
    plan.append(("held boundary", "cell (staircase)", "grid", base_n, {"held_boundary": "cell"}))
    out = []
    for knob, setting, method, n, ch in plan:
        t = Trial("disc", knob, setting, error_name="RMSE at τ = 0.1 [K]")
        try:
            doc = val.refined(docs[method], n)
            doc["simulation"]["device"] = device
            f = ch.get("dt_factor", 1.0)
            if f != 1.0:
                doc["simulation"]["dt"] *= f
                doc["simulation"]["steps"] = int(round(val.T_REFINE / doc["simulation"]["dt"]))
            for st in doc["pipeline"]:
                if st["slot"] == "conduction":
                    if "impl" in ch:
                        st["impl"] = ch["impl"]
                        if ch["impl"] == "explicit_euler":
                            st["params"] = {k: v for k, v in st["params"].items()
                                            if k in ("diffusivity", "walls", "wall_temperature", "held_boundary")}
                        if ch["impl"] == "backward_euler":
                            st["params"].pop("rannacher_steps", None)
                    for k in ("tolerance", "absolute_tolerance", "held_boundary"):
                        if k in ch:
                            st["params"][k] = ch[k]
            summary, table = val.run(doc, device)
            col = 1 if method == "grid" else 2
            t.error = float(table[-1, col])
            t.steps = int(summary["steps"])
            t.ms_per_step = float(summary["ms_per_step_median"])
            t.cost_s = t.ms_per_step * t.steps / 1e3
            t.metrics = {"cells": n * n, "dt_s": doc["simulation"]["dt"], "wall_s": summary["wall_s"],
                         **{k: v for k, v in summary.items() if k.startswith("conduction/")
                            and isinstance(v, (int, float))}}
        except Exception as exc:
            _fail(t, exc)
        out.append(t)
    return out


def _fail(t: Trial, exc: BaseException) -> None:
    from glaze_core.errors import GlazeError

    t.status = "clean_error" if isinstance(exc, GlazeError) else "failure"
    t.message = f"{type(exc).__name__}: {exc}"[:600]


# ----------------------------------------------------------------------------- dam break


def dam_break_trials(device: str, quick: bool) -> list[Trial]:
    from glaze_core.config import read_document

    pf = _load_example("dam_break/plot_front.py", "glaze_dam_break_plot_front")
    base_doc = read_document(EXAMPLES / "dam_break" / "dam_break.toml")
    T_exp, Z_exp = pf.load_experiment(2.25)
    base_cpa = 8 if quick else 16
    plan: list[tuple[str, str, dict]] = []
    for cpa in ((6, 8) if quick else (8, 16, 24, 32)):
        plan.append(("resolution", f"h = a/{cpa}", {"cpa": cpa}))
    for ppa in ((1, 3) if quick else (1, 2, 3, 4)):
        plan.append(("particles per cell", f"{ppa}² per cell", {"ppa": ppa}))
    for name, ch in (("PIC (flip_ratio 0)", {"flip_ratio": 0.0}), ("FLIP 0.95", {"flip_ratio": 0.95}),
                     ("FLIP 1.0", {"flip_ratio": 1.0}), ("APIC", {"transfer": "apic"})):
        if quick and name == "FLIP 0.95":
            continue
        plan.append(("transfer", name, ch))
    for tol in ((1e-2,) if quick else (1e-2, 1e-3, 1e-5, 1e-7)):
        plan.append(("projection", f"pcg tol {tol:g}", {"projection": "pcg", "pparams": {"tolerance": tol}}))
    for it in ((10,) if quick else (10, 40, 160)):
        plan.append(("projection", f"jacobi {it} sweeps", {"projection": "jacobi", "pparams": {"iterations": it}}))
    out = []
    fronts: dict[int, tuple] = {}
    for knob, setting, ch in plan:
        t = Trial("dam_break", knob, setting, error_name="mean |front deviation| vs Martin & Moyce [1]")
        try:
            doc = pf.vary(copy.deepcopy(base_doc), cells_per_a=ch.get("cpa", base_cpa), transfer=ch.get("transfer"),
                          projection=ch.get("projection"), flip_ratio=ch.get("flip_ratio"))
            cpa = ch.get("cpa", base_cpa)
            ppa = ch.get("ppa", doc["scene"]["params"].get("particles_per_axis", 2))
            doc["scene"]["params"]["particles_per_axis"] = ppa
            doc["particles"]["capacity"] = (cpa * ppa) * (2 * cpa * ppa)
            doc["particles"]["radius"] = doc["grid"]["cell_size"] / (2 * ppa)
            for st in doc["pipeline"]:
                if st["slot"] == "projection" and "pparams" in ch:
                    st["params"].update(ch["pparams"])
            doc["simulation"]["device"] = device
            for ob in doc.get("observers", []):
                if ob["name"] == "flip_monitor":
                    ob["params"]["csv"] = None
            sim, summary = _timed_run(doc)
            mon = next(o for o in sim.observers if o.name == "flip_monitor")
            liquid = doc["scene"]["params"]["liquid"][0]
            a = liquid[1][0] - liquid[0][0]
            T, Z = pf.front_series(mon.rows, a, doc["grid"]["cell_size"] / (2 * ppa))
            dev = pf.deviation(T, Z, T_exp, Z_exp, z_max=5.0)
            t.error = dev["mean_abs_relative"]
            t.steps = int(summary["steps"])
            t.ms_per_step = float(summary["ms_per_step_median"])
            t.cost_s = t.ms_per_step * t.steps / 1e3
            last = mon.rows[-1]
            first = mon.rows[0]
            proj = next(s for s in sim.stages if s.slot == "projection")
            d = proj.diagnostics(sim.state)
            t.metrics = {"particles": last["particles"], "cells": int(np.prod(doc["grid"]["shape"])),
                         "front_max_abs_relative": dev["max_abs_relative"],
                         "divergence_rms_per_s": d.get("divergence_rms_per_s"),
                         "divergence_relative": d.get("divergence_relative"),
                         "volume_error_cells_vs_particles": (last["volume_cells_m3"] / last["volume_particles_m3"] - 1.0)
                         if last["volume_particles_m3"] else None,
                         "particle_loss": 1.0 - last["liquid_particles"] / first["liquid_particles"]
                         if first["liquid_particles"] else None}
            fronts[id(t)] = (T, Z)
        except Exception as exc:
            _fail(t, exc)
        out.append(t)
    # self-convergence: the front against the finest resolution's front (the experiment has a gate-release delay the
    # model lacks, so the deviation from it need not shrink with h; this one must)
    finest = max((t for t in out if t.knob == "resolution" and id(t) in fronts),
                 key=lambda t: int(t.setting.split("/")[-1]), default=None)
    if finest is not None:
        T_ref, Z_ref = fronts[id(finest)]
        for t in out:
            if id(t) in fronts and t is not finest:
                T, Z = fronts[id(t)]
                sel = (T_ref > 0) & (T_ref <= T.max()) & (Z_ref <= 5.0)
                t.metrics["front_vs_finest"] = float(np.mean(np.abs(np.interp(T_ref[sel], T, Z) - Z_ref[sel])
                                                             / Z_ref[sel])) if sel.any() else None
    return out


# ----------------------------------------------------------------------------- cylinder (Jones 1998)


def cylinder_trials(device: str, quick: bool) -> list[Trial]:
    from glaze_ice.validation import jones_cylinder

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
        t = Trial("cylinder", knob, setting, error_name="|ice mass / Jones 1998 − 1| [1]")
        try:
            kw = {**base, **ch}
            r = jones_cylinder(device=device, **kw)
            t.error = abs(r["ratio"] - 1.0)
            dt = kw.get("dt", 0.02)
            t.steps = int(round(kw["time"] / dt))
            t.cost_s = float(r["wall_s"])
            t.ms_per_step = 1e3 * t.cost_s / t.steps
            t.metrics = {"ratio": r["ratio"], "captured_particles": r["captured_particles"],
                         "sampling_noise": 1.0 / math.sqrt(r["captured_particles"]) if r["captured_particles"] else None,
                         "ice_direction_deg": r["ice_direction_deg"], "flux_tilt_deg": r["flux_tilt_deg"],
                         "particles": r["particles"]}
        except Exception as exc:
            _fail(t, exc)
        out.append(t)
    return out


# ----------------------------------------------------------------------------- sticking × freezing laws


def glaze_scene(n: int, device: str, *, dt: float = 2.0e-3, steps: int = 10, substeps: int = 1,
                T_air: float = 268.15,
                wind: float = 0.0, rain_rate: float = 1.0e-4, kappa_factor: float = 1.0, sticking: str = "paper",
                freeze: str = "heat_balance", particles: int | None = None,
                time_lapse: float = 1.0) -> tuple[dict, dict]:
    """A small glaze scene with every stage on (the bench's ``paper_branch`` at n³ cells), with the
    weather, dt, κ and laws set; returns the document and the branch geometry (centre, radius)."""
    from glaze_lab.bench import paper_branch_scene

    sc = paper_branch_scene(n, particles if particles is not None else max(200, 4 * n * n), device)
    doc = sc.doc
    doc["simulation"].update(dt=dt, steps=steps, substeps=substeps, check_every=max(1, steps))
    p = doc["scene"]["params"]
    p.update(T_air=T_air, T_solid=T_air, rain_rate=rain_rate, wind=[wind, 0.0, 0.0], time_lapse=time_lapse)
    for st in doc["pipeline"]:
        if st["slot"] == "forces":
            st["params"]["wind"] = [wind, 0.0, 0.0]
        if st["slot"] == "sticking":
            st["impl"] = sticking
            if sticking != "none":
                st["params"].update(kappa_liquid=0.5 * kappa_factor, kappa_solid=2.0 * kappa_factor)
        if st["slot"] == "freeze":
            st["impl"] = freeze
        if st["slot"] == "advect":
            st["params"]["max_speed"] = max(12.0, 1.5 * wind + 12.0)
    geo = {"centre": p["polylines"][0][0][:2], "radius": p["radius"]}
    return doc, geo


def _water_balance(sim) -> dict:
    st = sim.state
    ph = st.live_particles("particle_phase")
    m = st.live_particles("particle_mass").astype(np.float64)
    emitted = float(st.rain_mass_emitted.numpy()[0]) if st.has("rain_mass_emitted") else 0.0
    removed = float(st.particles_removed_mass.numpy()[0]) if st.has("particles_removed_mass") else 0.0
    ice = float(m[ph == 2].sum())
    liquid = float(m[ph <= 1].sum())
    resid = emitted - (ice + liquid + removed)
    return {"emitted_kg": emitted, "ice_kg": ice, "liquid_kg": liquid, "removed_kg": removed,
            "residual_kg": resid, "relative_residual": abs(resid) / emitted if emitted > 0 else None,
            "ice_fraction": ice / emitted if emitted > 0 else None}


def laws_trials(device: str, quick: bool) -> list[Trial]:
    n, steps = (12, 60) if quick else (32, 400)
    out = []
    for sticking in ("paper", "smooth", "none"):
        for freeze in ("heat_balance", "threshold"):
            t = Trial("laws", "sticking×freeze", f"{sticking} × {freeze}",
                      error_name="|emitted − (ice + liquid + removed)| / emitted [1]")
            try:
                doc, _ = glaze_scene(n, device, steps=steps, sticking=sticking, freeze=freeze)
                sim, summary = _timed_run(doc)
                bal = _water_balance(sim)
                t.error = bal["relative_residual"]
                t.steps = int(summary["steps"])
                t.ms_per_step = float(summary["ms_per_step_median"])
                t.cost_s = t.ms_per_step * t.steps / 1e3
                t.metrics = bal
                if t.error is None:
                    t.status, t.message = "no_data", "no rain reached the scene"
            except Exception as exc:
                _fail(t, exc)
            out.append(t)
    return out


PROBLEMS: dict[str, Callable[[str, bool], list[Trial]]] = {
    "disc": disc_trials, "dam_break": dam_break_trials, "cylinder": cylinder_trials, "laws": laws_trials}


def mark_pareto(trials: list[Trial]) -> None:
    ok = [t for t in trials if t.status == "ok" and t.cost_s is not None and t.error is not None
          and math.isfinite(t.cost_s) and math.isfinite(t.error)]
    for t in ok:
        t.pareto = not any((o.cost_s <= t.cost_s and o.error <= t.error and (o.cost_s < t.cost_s or o.error < t.error))
                           for o in ok)


def pareto_plot(problem: str, trials: list[Trial], path: Path, device_label: str) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [t for t in trials if t.status == "ok" and t.cost_s and t.error is not None and t.error > 0]
    if not ok:
        return False
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=120)
    knobs = list(dict.fromkeys(t.knob for t in ok))
    for i, k in enumerate(knobs):
        pts = [t for t in ok if t.knob == k]
        ax.scatter([t.cost_s for t in pts], [t.error for t in pts], label=k, color=f"C{i}", s=28, zorder=3)
        for t in pts:
            ax.annotate(t.setting, (t.cost_s, t.error), fontsize=6, xytext=(3, 2), textcoords="offset points")
    front = sorted((t for t in ok if t.pareto), key=lambda t: t.cost_s)
    if front:
        ax.step([t.cost_s for t in front], [t.error for t in front], where="post", color="k", lw=1, alpha=0.6,
                label="Pareto front", zorder=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("cost: time to solution [s] (synchronised stage medians × steps)")
    ax.set_ylabel(ok[0].error_name)
    ax.set_title(f"{problem}: cost vs error on {device_label}", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return True


# ----------------------------------------------------------------------------- the stability matrix


@dataclass
class Cell:
    axis: str
    value: str
    scene: str
    params: dict
    status: str = ""
    message: str = ""
    steps_done: int = 0
    steps: int = 0
    ms_per_step: float | None = None
    particles: int | None = None
    checks: dict = field(default_factory=dict)


def extremes_cells(quick: bool) -> list[Cell]:
    """The matrix: one axis at a time around a small glaze scene (weather, dt, κ) and FLIP scenes (grid, particles)."""
    n = 12 if quick else 32
    steps = 8 if quick else 40
    base = {"n": n, "steps": steps}
    cells: list[Cell] = []

    def glaze(axis, value, **kw):
        cells.append(Cell(axis, value, "glaze", {**base, **kw}))

    for dt in ((1e-4, 1e-2, 1.0) if quick else (1e-4, 1e-3, 1e-2, 0.1, 1.0)):
        glaze("dt [s]", f"{dt:g}", dt=dt)
        if dt > 0.01:  # the same step with substeps of ≤ 10 ms, as the advection's refusal suggests
            sub = int(math.ceil(dt / 0.01 - 1e-9))
            glaze("dt [s] + substeps", f"{dt:g} / {sub}", dt=dt, substeps=sub, steps=2 if quick else 10)
    for T in ((-40, 0, 10) if quick else (-40, -20, -5, 0, 5, 10)):
        glaze("air [°C]", f"{T:+d}", T_air=273.15 + T)
    for V in ((0, 40) if quick else (0, 5, 10, 20, 40)):
        glaze("wind [m/s]", f"{V:g}", wind=float(V))
    for R in ((0, 200) if quick else (0, 1, 25, 100, 200)):
        glaze("rain [mm/h]", f"{R:g}", rain_rate=R / 3.6e6)
    for k in ((1, 100) if quick else (1, 10, 100)):
        glaze("κ [× paper]", f"{k:g}", kappa_factor=float(k))
    for g in ((8, 16) if quick else (8, 32, 64, 128, 256)):
        cells.append(Cell("grid [n³]", f"{g}", "flip_cube", {"n": g, "particles": 4000 if quick else 20_000,
                                                               "steps": steps}))
        cells.append(Cell("grid [n³] (glaze)", f"{g}", "glaze", {**base, "n": g}))
    for N in ((0, 1, 1000) if quick else (0, 1, 1000, 100_000, 1_000_000, 4_000_000)):
        cells.append(Cell("particles", f"{N}", "flip_cube", {"n": 16 if quick else 128, "particles": N,
                                                             "steps": steps}))
    return cells


def _cube_doc(n: int, particles: int, steps: int, device: str) -> dict:
    from glaze_lab.bench import cube_scene

    if particles == 0:
        from glaze_flip.presets import flip_document

        doc = flip_document(shape=(n, n, n), cell_size=1.0 / n, dt=2e-3, steps=steps, device=device, liquid=[],
                            advect_params={"max_speed": 5.0})
    elif particles == 1:
        from glaze_flip.presets import flip_document

        doc = flip_document(shape=(n, n, n), cell_size=1.0 / n, dt=2e-3, steps=steps, device=device,
                            drops=[(0.5, 0.5, 0.5)], advect_params={"max_speed": 5.0})
    else:
        doc = cube_scene(n, particles, device).doc
    doc["simulation"].update(steps=steps, check_every=max(1, steps))
    return doc


def run_cell(cell: Cell, device: str) -> Cell:
    """Run one matrix cell in this process and classify the outcome."""
    import warp as wp

    from glaze_core.errors import GlazeError, SimulationError
    from glaze_core.runner import simulate

    p = cell.params
    cell.steps = int(p["steps"])
    geo = None
    try:
        if cell.scene == "glaze":
            kw = {k: v for k, v in p.items() if k not in ("n", "steps")}
            doc, geo = glaze_scene(p["n"], device, steps=p["steps"], **kw)
        else:
            doc = _cube_doc(p["n"], p["particles"], p["steps"], device)
        sim = simulate(doc)
        per = []
        for k in range(cell.steps):
            t0 = time.perf_counter()
            sim.step()
            wp.synchronize_device(sim.device)
            per.append(time.perf_counter() - t0)
            cell.steps_done = k + 1
        _check(sim)
        cell.ms_per_step = 1e3 * statistics.median(per[1:] if len(per) > 1 else per) if per else None
        cell.particles = int(sim.state.particle_count.numpy()[0])
        bad = _geometry_checks(sim, geo, cell)
        cell.status = "failure" if bad else "completed"
        cell.message = bad
    except SimulationError as exc:
        msg = str(exc)
        cell.status = "failure" if "non-finite" in msg else "clean_error"
        cell.message = msg[:600]
    except GlazeError as exc:
        cell.status, cell.message = "clean_error", str(exc)[:600]
    except Exception as exc:  # a crash: any other exception
        cell.status = "failure"
        cell.message = f"crash: {type(exc).__name__}: {exc}"[:600] + " | " + \
            traceback.format_exc(limit=3).splitlines()[-2].strip()[:200]
    return cell


def _check(sim) -> None:
    """The scheduler's between-step checks: every stage's own ``check`` and NaN/inf in the fields."""
    if hasattr(sim, "check"):
        sim.check()
    else:  # pragma: no cover - an engine without stage checks
        sim.health.raise_if_bad(f"after step {sim.step_index}")


def _geometry_checks(sim, geo, cell: Cell) -> str:
    """'' if every live particle is inside the domain and no liquid particle is inside the branch, else why."""
    st = sim.state
    n = int(st.particle_count.numpy()[0])
    if n == 0:
        return ""
    x = st.live_particles("particle_x").astype(np.float64)
    lo = np.asarray(st.grid.origin)
    hi = lo + np.asarray(st.grid.extent)
    tol = 1e-3 * st.grid.cell_size
    out = np.any((x < lo - tol) | (x > hi + tol), axis=1)
    cell.checks["outside_domain"] = int(out.sum())
    msgs = []
    if out.any():
        msgs.append(f"{int(out.sum())} particle(s) outside the domain (e.g. {x[out][0].round(5).tolist()})")
    if geo is not None and st.has("particle_phase"):
        ph = st.live_particles("particle_phase")
        liq = ph <= 1
        r_d = sim.plan.context.particle_radius
        r = np.hypot(x[:, 0] - geo["centre"][0], x[:, 1] - geo["centre"][1])
        # depth below the centres of the branch's outer sample layer (radius R − r_d); a liquid particle resting
        # on the branch has its centre at about R + r_d, so depth > r_d means it sits inside the solid
        depth = geo["radius"] - r_d - r
        touching = liq & (depth > 0.0)
        inside = liq & (depth > r_d)
        cell.checks["liquid_overlapping_outer_layer"] = int(touching.sum())
        cell.checks["liquid_inside_solid"] = int(inside.sum())
        cell.checks["liquid_particles"] = int(liq.sum())
        if inside.any():
            msgs.append(f"particle in solid: {int(inside.sum())} liquid particle(s) inside the branch, the deepest "
                        f"{1e3 * float(depth[inside].max()):.2f} mm below the centres of its outer sample layer "
                        f"(branch radius {1e3 * geo['radius']:.2f} mm, r_d {1e3 * r_d:g} mm)")
    return "; ".join(msgs)


CELL_SCRIPT = r"""
import json, sys
from glaze_lab.study import Cell, run_cell
c = Cell(**json.loads(sys.argv[1]))
run_cell(c, sys.argv[2])
print("CELL_JSON " + json.dumps(c.__dict__, default=str))
"""


def run_cell_isolated(cell: Cell, device: str, timeout_s: float) -> Cell:
    """Run a cell in a subprocess: a segfault or a hang is reported as a failure, not lost with the study."""
    try:
        proc = subprocess.run([sys.executable, "-c", CELL_SCRIPT, json.dumps(cell.__dict__), device],
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        cell.status, cell.message = "failure", f"timeout: not finished within {timeout_s:.0f} s"
        return cell
    line = next((ln for ln in reversed(proc.stdout.splitlines()) if ln.startswith("CELL_JSON ")), None)
    if line is None:
        tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
        cell.status, cell.message = "failure", f"crash: exit {proc.returncode}: {tail}"[:600]
        return cell
    return Cell(**json.loads(line[len("CELL_JSON "):]))


def run_extremes(device: str, quick: bool, isolate: bool, timeout_s: float = 600.0, log=print,
                 on_cell: Callable[[list[Cell]], None] | None = None, max_grid: int | None = None,
                 max_particles: int | None = None, done: list[Cell] | None = None) -> list[Cell]:
    """Every cell of the matrix in turn (``on_cell(cells_so_far)`` after each, e.g. to save partial results);
    cells beyond ``max_grid`` cells per axis or ``max_particles`` particles are left out (a CPU run); cells
    in ``done`` (an earlier, interrupted run of the same matrix) are kept and not run again."""
    cells = []
    previous = {(c.axis, c.value, c.scene): c for c in (done or [])}
    for c in extremes_cells(quick):
        if (max_grid is not None and c.params.get("n", 0) > max_grid) or \
                (max_particles is not None and c.params.get("particles", 0) > max_particles):
            continue
        key = (c.axis, c.value, c.scene)
        if key in previous and previous[key].params == c.params and previous[key].status:
            cells.append(previous[key])
            continue
        c = run_cell_isolated(c, device, timeout_s) if isolate else run_cell(c, device)
        ms = f"{c.ms_per_step:.2f} ms/step" if c.ms_per_step is not None else ""
        log(f"  {c.axis:18s} {c.value:>8s} ({c.scene}): {c.status} {ms} {c.message[:140]}")
        cells.append(c)
        if on_cell is not None:
            on_cell(cells)
    return cells


def extremes_markdown(cells: list[Cell], header: str) -> str:
    counts = {s: sum(c.status == s for c in cells) for s in ("completed", "clean_error", "failure")}
    lines = [f"# glaze study --extremes — {header}", "",
             f"{counts['completed']} completed, {counts['clean_error']} clean errors, {counts['failure']} failures "
             f"of {len(cells)} cells.", "",
             "| axis | value | scene | status | steps | ms/step | particles | message |", "|---|---|---|---|---|---|---|---|"]
    for c in cells:
        ms = f"{c.ms_per_step:.2f}" if c.ms_per_step is not None else "–"
        msg = c.message.replace("|", "/").replace("\n", " ")[:300]
        lines.append(f"| {c.axis} | {c.value} | {c.scene} | **{c.status}** | {c.steps_done}/{c.steps} | {ms} | "
                     f"{c.particles if c.particles is not None else '–'} | {msg} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- reports and the command


def study_markdown(trials: list[Trial], header: str) -> str:
    lines = [f"# glaze study — {header}", "",
             "Cost = synchronised median ms/step × steps to the problem's end (time to solution); ★ = on the Pareto "
             "front (no other trial is both cheaper and more accurate).", ""]
    for prob in dict.fromkeys(t.problem for t in trials):
        ts = [t for t in trials if t.problem == prob]
        lines += [f"## {prob}", "", f"Error: {ts[0].error_name}. Plot: `pareto_{prob}.png`.", "",
                  "| knob | setting | steps | ms/step | cost [s] | error | ★ | notes |", "|---|---|---|---|---|---|---|---|"]
        for t in ts:
            notes = t.message[:200] if t.status != "ok" else ", ".join(
                f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in t.metrics.items()
                if v is not None and k in _NOTE_KEYS)
            lines.append(f"| {t.knob} | {t.setting} | {t.steps or '–'} | {_f(t.ms_per_step)} | {_f(t.cost_s)} | "
                         f"{_f(t.error, '.3g')} | {'★' if t.pareto else ''} | "
                         f"{'**' + t.status + '** ' if t.status != 'ok' else ''}{notes} |")
        lines.append("")
    return "\n".join(lines)


_NOTE_KEYS = ("cells", "particles", "dt_s", "conduction/crank_nicolson.cg_iterations_last",
              "conduction/backward_euler.cg_iterations_last", "conduction/explicit_euler.substeps",
              "divergence_rms_per_s", "volume_error_cells_vs_particles", "ratio", "captured_particles",
              "sampling_noise", "ice_fraction", "emitted_kg", "front_vs_finest")


def _f(v, spec=".4g"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, spec)


def run_study(out_dir: Path, device: str = "auto", quick: bool = False, problems: tuple[str, ...] | None = None,
              extremes: bool = False, isolate: bool | None = None, log=print, command: str = "",
              max_grid: int | None = None, max_particles: int | None = None, resume: bool = False) -> dict:
    """Run the sweeps (or, with ``extremes``, the stability matrix) and write JSON, Markdown and PNGs."""
    import warp as wp

    from glaze_lab.bench import clean_json, device_info
    from glaze_core.devices import resolve_device
    from glaze_core.errors import GlazeError

    dev = resolve_device(device)
    info = device_info(dev)
    header = f"{info['device']} ({info['device_name']}), Warp {info['warp']}, " + \
             time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()) + (f"; `{command}`" if command else "")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"command": command, "quick": quick, **info}
    if extremes:
        if not quick and not dev.is_cuda and max_grid is None and max_particles is None:
            raise GlazeError("the full stability matrix (256³ cells, 4 M particles) is meant for a CUDA device: on "
                             "the CPU use --quick, or bound it with --max-grid and --max-particles")
        iso = (not quick) if isolate is None else isolate
        result["isolated"] = iso

        def save(cells: list[Cell]) -> str:
            result["cells"] = [c.__dict__ for c in cells]
            (out_dir / "extremes.json").write_text(json.dumps(clean_json(result), indent=2, default=str))
            md = extremes_markdown(cells, header)
            (out_dir / "extremes.md").write_text(md)
            return md

        result["max_grid"], result["max_particles"] = max_grid, max_particles
        done = None
        if resume and (out_dir / "extremes.json").is_file():
            try:
                old = json.loads((out_dir / "extremes.json").read_text())
                if old.get("device") == result["device"] and old.get("quick") == quick:
                    done = [Cell(**c) for c in old.get("cells", [])]
                    log(f"  resuming: {len(done)} cells of {out_dir / 'extremes.json'} kept")
            except (ValueError, TypeError) as exc:
                log(f"  not resuming ({exc})")
        cells = run_extremes(str(dev), quick, iso, log=log, on_cell=save, max_grid=max_grid,
                             max_particles=max_particles, done=done)
        md = save(cells)
        log(f"wrote {out_dir / 'extremes.json'} and {out_dir / 'extremes.md'}")
        log(md.split("\n")[2])
        return result
    names = problems or tuple(PROBLEMS)
    bad = [p for p in names if p not in PROBLEMS]
    if bad:
        raise GlazeError(f"--problems: unknown problem(s) {', '.join(bad)}; available: {', '.join(PROBLEMS)}")
    trials: list[Trial] = []
    for name in names:
        log(f"  {name} ...")
        t0 = time.perf_counter()
        try:
            ts = PROBLEMS[name](str(dev), quick)
        except Exception as exc:  # the problem itself could not be set up (a missing example, a missing stage)
            t = Trial(name, "setup", "-")
            _fail(t, exc)
            ts = [t]
        mark_pareto(ts)
        for t in ts:
            log(f"    {t.knob:20s} {t.setting:28s} cost {_f(t.cost_s):>8s} s  error {_f(t.error, '.3g'):>9s}"
                f"{' *' if t.pareto else ''}{'  ' + t.status + ': ' + t.message[:100] if t.status != 'ok' else ''}")
        try:
            if pareto_plot(name, ts, out_dir / f"pareto_{name}.png", f"{info['device']} ({info['device_name']})"):
                log(f"    wrote {out_dir / f'pareto_{name}.png'} ({time.perf_counter() - t0:.1f} s)")
        except ImportError as exc:  # matplotlib missing: the table still stands
            log(f"    no plot: {exc}")
        trials.extend(ts)
        result["trials"] = [t.__dict__ for t in trials]
        (out_dir / "study.json").write_text(json.dumps(clean_json(result), indent=2, default=str))
        (out_dir / "study.md").write_text(study_markdown(trials, header))
    log(f"wrote {out_dir / 'study.json'} and {out_dir / 'study.md'}")
    return result


def cli_main(out: Path, quick: bool = False, device: str = "auto", problems: str | None = None,
             extremes: bool = False, isolate: bool | None = None, log=print, command: str | None = None,
             max_grid: int | None = None, max_particles: int | None = None, resume: bool = False) -> dict:
    names = tuple(p for p in problems.replace(" ", "").split(",") if p) if problems else None
    if command is None:
        command = "glaze " + " ".join(sys.argv[1:]) if len(sys.argv) > 1 and sys.argv[1] == "study" else ""
    return run_study(out, device=device, quick=quick, problems=names, extremes=extremes, isolate=isolate, log=log,
                     command=command, max_grid=max_grid, max_particles=max_particles, resume=resume)


def main(argv=None) -> int:
    """``python -m glaze_lab.study``: the same as ``glaze study`` without typer (for bare GPU machines)."""
    import argparse

    from glaze_core.errors import GlazeError

    ap = argparse.ArgumentParser(prog="python -m glaze_lab.study", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("glaze-study"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--problems", default=None)
    ap.add_argument("--extremes", action="store_true")
    ap.add_argument("--isolate", action=argparse.BooleanOptionalAction, default=None)
    ap.add_argument("--max-grid", type=int, default=None)
    ap.add_argument("--max-particles", type=int, default=None)
    ap.add_argument("--resume", action="store_true")
    a = ap.parse_args(argv)
    try:
        cli_main(a.out, quick=a.quick, device=a.device, problems=a.problems, extremes=a.extremes, isolate=a.isolate,
                 max_grid=a.max_grid, max_particles=a.max_particles, resume=a.resume,
                 command="python -m glaze_lab.study " + " ".join(sys.argv[1:] if argv is None else argv))
    except GlazeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
