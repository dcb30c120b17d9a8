"""The FLIP plugin's contributions to ``glaze bench`` and ``glaze study`` (``glaze_lab`` hooks).

Bench groups (``n`` = cells per axis of the options, h = 1/n m, dt = 2 ms, FLIP stages only):

- ``dam_break``: a liquid column of ½ × ½ × 1 of an n³ box, 2³ particles per cell
  (4.19 M particles at n = 128), FLIP + PCG (preconditioner ``auto``: the multigrid at n = 128; the solver's
  vectors sized to 3/8 of the cells, ``DAM_BREAK_LIQUID_BOUND``);
  ``dam_break_jacobi_pcg`` / ``dam_break_multigrid_pcg``: the same with the Jacobi- / multigrid-
  preconditioned CG forced; ``dam_break_jacobi``: the same with Jacobi sweeps.
- ``scale_particles``: a liquid cube on the floor of an n³ box, of about N particles for each
  N of the particle series.
- ``scale_grid``: the same ~``grid_series_particles`` cube (cells of h = 1/max(series) m) in
  boxes of m³ cells for each m of the grid series: the cost of the empty domain.
- ``particle_order``: the dam break with its particle slots shuffled, sorted by cell, and shuffled then sorted
  on the device every 1 and 10 steps (``particles.sort_every``).
- ``falling_block``: a liquid block of ~``paper_particles`` particles falling onto a solid bar
  (2 × 2 cells × the box's z length) in an n³ box; ``falling_block_empty``: the same liquid
  and bar (same cells) in a (2n)³ box, the empty domain grown ×8.

Study problem ``dam_break``: the 2-D dam break (shipped scene ``dam_break``) against Martin &
Moyce (1952). Stability scene ``flip_cube``: grid size and particle count axes.
"""

from __future__ import annotations

import copy
from functools import partial

import numpy as np

from .presets import flip_document, fuse_g2p

ADVECT = {"max_speed": 5.0}  # [m/s], fast enough for a 1 m box under gravity


def _doc(n_box: int, h: float, device: str, transfer: str = "flip", projection: str = "pcg", **kw) -> dict:
    return flip_document(shape=(n_box, n_box, n_box), cell_size=h, dt=2.0e-3, steps=1, device=device,
                         particles_per_axis=2, transfer=transfer, projection=projection,
                         advect_params=dict(ADVECT), **kw)


DAM_BREAK_LIQUID_BOUND = 3 / 8
"""The dam break's ``max_liquid_cells`` as a fraction of the box's cells: its liquid starts in 1/4 of them, and over
1.2 s (600 steps, the surge across the floor and up the far wall, 32³ on the CPU) the liquid cells never exceeded
0.265 of the box; 3/8 leaves 40 % more. A run that needed more stops with an error naming the parameter."""


def dam_break_targets(lab) -> tuple:
    """Issue 10's targets (one H100) held by the dam break: ms per step, throughput against Warp's APIC example,
    memory per particle and cell, the particle kernels' share of the copy bandwidth, the pressure solve."""
    T = lab.Target
    return (T("dam break, plain ms per step", "ms_per_step_plain", 4.0, "ms"),
            T("dam break, throughput / Warp's APIC example's", "peer.throughput_ratio", 12.0, "×", "min"),
            T("bytes per particle (allocated)", "memory.bytes_per_particle", 100.0, "B"),
            T("bytes per cell (allocated)", "memory.bytes_per_cell", 64.0, "B"),
            T("tracked peak / (100 B·capacity + 64 B·cells)", "memory.tracked_peak_over_budget", 1.0),
            *(T(f"{slot} particle traffic / copy bandwidth", f"bandwidth.{slot}", 0.5, "", "min")
              for slot in ("p2g", "g2p", "advect")),
            T("pressure solve, iterations to ‖r‖/‖b‖ ≤ {cold_tolerance:g}", "solver.cold_iterations", 15),
            T("pressure solve, ms", "solver.cold_solve_ms", 2.0, "ms"))


def dam_break_scene(lab, n: int, device: str, transfer: str = "flip", projection: str = "pcg",
                    preconditioner: str | None = None):
    """The dam break as a ``lab.BenchScene`` (``lab``: ``glaze_lab.cases``, handed over by the hook);
    ``preconditioner`` overrides the PCG's (default: the stage's, multigrid). The projection's
    vectors hold ``DAM_BREAK_LIQUID_BOUND`` of the cells (``max_liquid_cells``)."""
    h = 1.0 / n
    L = n * h
    pparams = {"max_liquid_cells": int(DAM_BREAK_LIQUID_BOUND * n**3)}
    if preconditioner:
        pparams["preconditioner"] = preconditioner
    doc = _doc(n, h, device, transfer, projection, liquid=[((0.0, 0.0, 0.0), (0.5 * L, 0.5 * L, L))],
               projection_params=pparams)
    name = "dam_break" if projection == "pcg" else f"dam_break_{projection}"
    name += f"_{preconditioner}_pcg" if preconditioner else ""
    return lab.BenchScene(name,
                      f"dam break, column ½×½×1 of a {n}³ box, 8 particles per liquid cell, "
                      f"{transfer.upper()} + {projection.upper()}"
                      f"{f' ({preconditioner} preconditioner)' if preconditioner else ''}, dt 2 ms", doc,
                          targets=dam_break_targets(lab) if name == "dam_break" else ())


def fused_scene(scene):
    """``scene`` with G2P fused into the advection (``presets.fuse_g2p``), named ``<name>_fused``."""
    from dataclasses import replace

    return replace(scene, name=f"{scene.name}_fused", doc=fuse_g2p(scene.doc), targets=(),
                   description=f"{scene.description}; G2P fused into advect/rk (gather = 'flip')")


def cube_scene(lab, n: int, particles: int, device: str, h: float | None = None, name: str = "cube",
               series: str = "", value: float = 0.0):
    """A liquid cube of k³ cells (8 particles per cell, k³·8 ≈ ``particles``) on the floor of an n³ box."""
    h = h if h is not None else 1.0 / n
    k = max(1, min(n, round((particles / 8.0) ** (1.0 / 3.0))))
    c = 0.5 * n * h
    lo = tuple(round(v / h) * h for v in (c - 0.5 * k * h, 0.0, c - 0.5 * k * h))  # on cell faces: k³ cells
    doc = _doc(n, h, device, liquid=[(lo, (lo[0] + k * h, lo[1] + k * h, lo[2] + k * h))])
    return lab.BenchScene(name, f"liquid cube {k}³ cells ({8 * k**3} particles) in a {n}³ box, h = {h:.4g} m, "
                            "FLIP + PCG, dt 2 ms", doc, series, value)


def falling_block_scene(lab, n: int, particles: int, device: str, empty: bool = False):
    """A liquid block of ~``particles`` falling onto a solid bar; ``empty``: the same cells in a (2n)³ box."""
    h = 1.0 / n
    L = n * h
    cells = max(1, particles // 8)
    side = max(1, round(cells ** (1.0 / 3.0)))
    depth = max(1, round(cells / side**2))
    c = 0.5 * L
    lo = (c - 0.5 * side * h, 0.55 * L, c - 0.5 * depth * h)
    liquid = [(lo, (lo[0] + side * h, lo[1] + side * h, lo[2] + depth * h))]
    solid = [((c - h, 0.4 * L, 0.0), (c + h, 0.4 * L + 2 * h, L))]
    n_box = 2 * n if empty else n
    doc = _doc(n_box, h, device, liquid=liquid, solid=solid)
    return lab.BenchScene("falling_block_empty" if empty else "falling_block",
                      f"liquid block of {8 * side * side * depth} particles falling onto a 2×2-cell bar, "
                      f"{n_box}³ box of h = {h:.4g} m, FLIP + PCG, dt 2 ms", doc)


def reorder_particles(sim, order: str, seed: int = 0) -> None:
    """Permute the live particle slots (host, before timing): ``shuffled`` (random) or ``sorted`` by flat cell index.

    Every particle field is permuted alike, so the physics is unchanged; only the memory order differs."""
    st = sim.state
    n = int(st.particle_count.numpy()[0])
    if n < 2:
        return
    if order == "shuffled":
        perm = np.random.default_rng(seed).permutation(n)
    else:
        g = st.grid
        x = st.fields["particle_x"].numpy()[:n]
        c = np.clip(np.floor((x - np.asarray(g.origin)) / g.cell_size).astype(np.int64), 0, np.asarray(g.shape) - 1)
        perm = np.argsort((c[:, 0] * g.shape[1] + c[:, 1]) * g.shape[2] + c[:, 2], kind="stable")
    for name, arr in st.fields.items():
        if st.specs[name].location == "particle":
            host = arr.numpy()
            host[:n] = host[:n][perm]
            arr.assign(host)


SORT_INTERVALS = (1, 10)
"""``particles.sort_every`` of the bench's ``dam_break_sort_every_k`` scenes: every step (the device sort's cost
is the difference to ``dam_break_sorted``), and every 10 steps (that cost spread)."""


def particle_order_scenes(lab, opt, device: str) -> list:
    """The dam break with its particles shuffled in memory, sorted by cell (once, on the host), and shuffled then
    sorted on the device every k steps (``particles.sort_every``): does sorting pay, and what does the sort cost?"""
    out = []
    for order in ("shuffled", "sorted", *(f"sort_every_{k}" for k in SORT_INTERVALS)):
        sc = dam_break_scene(lab, opt.n, device)
        sc.name, sc.targets = f"dam_break_{order}", ()
        if order.startswith("sort_every_"):
            k = int(order.rsplit("_", 1)[1])
            sc.doc["particles"]["sort_every"] = k
            sc.description += f"; particle slots shuffled at random, then sorted by cell on the device every {k} steps"
            sc.series, sc.series_value = "order", 1.0 + k
            sc.prepare = (lambda sim: reorder_particles(sim, "shuffled"))
        else:
            sc.description += f"; particle slots {order}" + (" by cell index" if order == "sorted" else " at random")
            sc.series, sc.series_value = "order", 0.0 if order == "shuffled" else 1.0
            sc.prepare = (lambda sim, o=order: reorder_particles(sim, o))
        out.append(sc)
    return out


def bench_cases(lab) -> dict:
    """The bench groups (``lab``: ``glaze_lab.cases``, handed over by the hook)."""
    def scale_grid(opt, device):
        h = 1.0 / max(opt.grid_series)  # the cube's cells are the same in every box
        return [cube_scene(lab, m, opt.grid_series_particles, device, h=h, name=f"scale_grid_{m}", series="grid", value=m)
                for m in opt.grid_series]

    return {
        "dam_break": lambda opt, device: [dam_break_scene(lab, opt.n, device)],
        "dam_break_fused": lambda opt, device: [fused_scene(dam_break_scene(lab, opt.n, device))],
        "dam_break_jacobi": lambda opt, device: [dam_break_scene(lab, opt.n, device, projection="jacobi")],
        "dam_break_jacobi_pcg": lambda opt, device: [dam_break_scene(lab, opt.n, device, preconditioner="jacobi")],
        "dam_break_multigrid_pcg": lambda opt, device: [dam_break_scene(lab, opt.n, device, preconditioner="multigrid")],
        "scale_particles": lambda opt, device: [
            cube_scene(lab, opt.n, N, device, name=f"scale_particles_{N}", series="particles", value=N)
            for N in opt.particle_series],
        "scale_grid": scale_grid,
        "particle_order": partial(particle_order_scenes, lab),
        "falling_block": lambda opt, device: [falling_block_scene(lab, opt.n, opt.paper_particles, device)],
        "falling_block_empty": lambda opt, device: [falling_block_scene(lab, opt.n, opt.paper_particles, device, True)],
    }


# ----------------------------------------------------------------------------- stability matrix


def cube_document(lab, params: dict, device: str) -> tuple[dict, None]:
    """A matrix cell's FLIP scene: an empty box (0 particles), one drop (1) or a liquid cube of N particles."""
    n, particles, steps = params["n"], params["particles"], params["steps"]
    if particles <= 1:
        doc = flip_document(shape=(n, n, n), cell_size=1.0 / n, dt=2e-3, steps=steps, device=device, liquid=[],
                            drops=[(0.5, 0.5, 0.5)] if particles else [], advect_params=dict(ADVECT))
    else:
        doc = cube_scene(lab, n, particles, device).doc
    doc["simulation"].update(steps=steps, check_every=max(1, steps))
    return doc, None


def stability_scenes(lab, quick: bool) -> dict:
    """The ``flip_cube`` matrix (``lab``: ``glaze_lab.cases``, handed over by the hook)."""
    Cell = lab.Cell

    steps = 8 if quick else 40
    cells = [Cell("grid [n³]", f"{g}", "flip_cube", {"n": g, "particles": 4000 if quick else 20_000, "steps": steps})
             for g in ((8, 16) if quick else (8, 32, 64, 128, 256))]
    cells += [Cell("particles", f"{N}", "flip_cube", {"n": 16 if quick else 128, "particles": N, "steps": steps})
              for N in ((0, 1, 1000) if quick else (0, 1, 1000, 100_000, 1_000_000, 4_000_000))]
    return {"flip_cube": lab.StabilityScene(cells, partial(cube_document, lab))}


# ----------------------------------------------------------------------------- study: dam break


def dam_break_trials(lab, device: str, quick: bool, settings: tuple[str, ...] | None = None) -> list:
    """Knobs: cells across the column, particles per cell, FLIP ratio / PIC / APIC, projection (PCG tolerance, the same
    with the Jacobi and the multigrid preconditioner forced, Jacobi sweeps). Error: mean |relative deviation| of the surge front from Martin & Moyce's; also the RMS
    divergence left by the last projection, the volume error (liquid cells × h³ against the particles' volume)
    and the front against the finest resolution's (self-convergence). ``settings``: run only the trials of these
    setting names (e.g. ``("pcg tol 1e-05", "jacobi-pcg tol 1e-05")``)."""
    from glaze_core.config import read_document
    from .dam_break import SCENE, deviation, front_series, load_experiment, vary

    base_doc = read_document(SCENE)
    T_exp, Z_exp = load_experiment(2.25)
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
    for tol in (() if quick else (1e-3, 1e-5, 1e-7)):  # the multigrid's cost and iterations against Jacobi-PCG's
        for pre in ("jacobi", "multigrid"):
            plan.append(("projection", f"{pre}-pcg tol {tol:g}",
                         {"projection": "pcg", "pparams": {"tolerance": tol, "preconditioner": pre}}))
    for it in ((10,) if quick else (10, 40, 160)):
        plan.append(("projection", f"jacobi {it} sweeps", {"projection": "jacobi", "pparams": {"iterations": it}}))
    if settings is not None:
        plan = [row for row in plan if row[1] in settings]
    out = []
    fronts: dict[int, tuple] = {}
    for knob, setting, ch in plan:
        t = lab.Trial("dam_break", knob, setting, error_name="mean |front deviation| vs Martin & Moyce [1]")
        try:
            doc = vary(copy.deepcopy(base_doc), cells_per_a=ch.get("cpa", base_cpa), transfer=ch.get("transfer"),
                       projection=ch.get("projection"), flip_ratio=ch.get("flip_ratio"))
            cpa = ch.get("cpa", base_cpa)
            ppa = ch.get("ppa", doc["scene"]["params"].get("particles_per_axis", 2))
            doc["scene"]["params"]["particles_per_axis"] = ppa
            doc["particles"]["capacity"] = (cpa * ppa) * (2 * cpa * ppa)
            doc["particles"]["radius"] = doc["grid"]["cell_size"] / (2 * ppa)
            for st in doc["pipeline"]:
                if st["slot"] == "projection" and "pparams" in ch:
                    st["params"].update(ch["pparams"])
                if st["slot"] == "advect" and st["impl"] == "rk":  # no rain here: every particle is the fluid's
                    st.setdefault("params", {})["rain"] = "fluid"
            doc["simulation"]["device"] = device
            for ob in doc.get("observers", []):
                if ob["name"] == "flip_monitor":
                    ob["params"]["csv"] = None
            sim, summary = lab.timed_run(doc)
            mon = next(o for o in sim.observers if o.name == "flip_monitor")
            liquid = doc["scene"]["params"]["liquid"][0]
            a = liquid[1][0] - liquid[0][0]
            T, Z = front_series(mon.rows, a, doc["grid"]["cell_size"] / (2 * ppa))
            dev = deviation(T, Z, T_exp, Z_exp, z_max=5.0)
            t.error = dev["mean_abs_relative"]
            t.timed(summary)
            last, first = mon.rows[-1], mon.rows[0]
            d = {k.split(".", 1)[1]: v for k, v in summary.items() if k.startswith("projection/")}
            t.metrics = {"particles": last["particles"], "cells": int(np.prod(doc["grid"]["shape"])),
                         "front_max_abs_relative": dev["max_abs_relative"],
                         "divergence_rms_per_s": d.get("divergence_rms_per_s"),
                         "divergence_relative": d.get("divergence_relative"),
                         "cg_iterations_last": d.get("cg_iterations_last"),
                         "volume_error_cells_vs_particles": (last["volume_cells_m3"] / last["volume_particles_m3"] - 1.0)
                         if last["volume_particles_m3"] else None,
                         "particle_loss": 1.0 - last["liquid_particles"] / first["liquid_particles"]
                         if first["liquid_particles"] else None}
            fronts[id(t)] = (T, Z)
        except Exception as exc:
            t.fail(exc)
        out.append(t)
    # self-convergence: the front against the finest resolution's (the experiment has a gate-release delay the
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
