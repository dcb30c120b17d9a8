"""``glaze study``: the speed/accuracy trade on problems with known answers, and the stability matrix.

Problems come from the plugins, through the ``glaze_study_problems`` hook
(``glaze_lab.hookspecs``): each is a sweep of the knobs a user trades with, one knob at a time
around a baseline; every trial reports its cost and its error against the known answer. The
built-in ones: ``disc`` (glaze_disc: the paper's disc heat validation against the exact
Bessel-series solution), ``dam_break`` (glaze_flip: the 2-D dam break against Martin & Moyce
1952), ``cylinder`` (glaze_ice: rain freezing on a cylinder against Jones 1998) and ``laws``
(glaze_ice: sticking × freezing law; known answer: water is conserved); see those plugins'
``lab.py`` for their knobs and errors.

Cost = synchronised median ms per step × steps to the problem's end time (the time to
solution; module compilation excluded), or the run's wall time where a helper only
returns that (cylinder, after a warm-up run). The Pareto front (no other trial both
cheaper and more accurate) is marked in the table and drawn in ``pareto_<problem>.png``.

``--extremes`` runs the stability matrix instead: the plugins' ``glaze_stability_scenes``
give its scenes and axes (glaze_ice: dt, air temperature, wind, rain rate, κ around a small
glaze scene; glaze_flip: grid size, particle count of FLIP scenes); every cell reports ``completed``, ``clean_error`` (a ``GlazeError``, with
its message) or ``failure`` (NaN/inf, a crash, a particle inside the solid or outside
the domain).
"""

from __future__ import annotations

import copy
import json
import math
import statistics
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import numpy as np

from glaze_core.phases import SUPERCOOLED, WATER

from .cases import Cell, StabilityScene, Trial, collect
from .engine import Job, run_jobs, worker_device

def study_problems(registry=None) -> dict[str, Callable[[str, bool], list[Trial]]]:
    """``problem name -> trials(device, quick)`` of every plugin's ``glaze_study_problems``."""
    return collect("glaze_study_problems", registry)


def stability_scenes(quick: bool, registry=None) -> dict[str, StabilityScene]:
    """``scene name -> StabilityScene`` of every plugin's ``glaze_stability_scenes``."""
    return collect("glaze_stability_scenes", registry, quick=quick)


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


def extremes_cells(quick: bool) -> list[Cell]:
    """The matrix: every plugin's cells, one axis at a time around its scene."""
    return [c for sc in stability_scenes(quick).values() for c in copy.deepcopy(sc.cells)]


def run_cell(cell: Cell, device: str) -> Cell:
    """Run one matrix cell in this process and classify the outcome."""
    import warp as wp

    from glaze_core.errors import GlazeError, SimulationError
    from glaze_core.runner import simulate

    p = cell.params
    cell.steps = int(p["steps"])
    geo = None
    try:
        doc, geo = stability_scenes(quick=False)[cell.scene].make(p, device)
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
        liq = np.isin(ph, (SUPERCOOLED, WATER))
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
                 max_particles: int | None = None, done: list[Cell] | None = None, client=None) -> list[Cell]:
    """Every cell of the matrix in turn (``on_cell(cells_so_far)`` after each, e.g. to save partial results);
    cells beyond ``max_grid`` cells per axis or ``max_particles`` particles are left out (a CPU run); cells
    in ``done`` (an earlier, interrupted run of the same matrix) are kept and not run again. With a Dask
    ``client`` the cells run in parallel, each in its own process (``isolate`` is implied)."""
    cells = []
    previous = {(c.axis, c.value, c.scene): c for c in (done or [])}
    order, todo = {}, []
    for c in extremes_cells(quick):
        if (max_grid is not None and c.params.get("n", 0) > max_grid) or \
                (max_particles is not None and c.params.get("particles", 0) > max_particles):
            continue
        key = (c.axis, c.value, c.scene)
        order[key] = len(order)
        if key in previous and previous[key].params == c.params and previous[key].status:
            cells.append(previous[key])
            continue
        if client is not None:
            todo.append(c)
            continue
        c = run_cell_isolated(c, device, timeout_s) if isolate else run_cell(c, device)
        _log_cell(c, log)
        cells.append(c)
        if on_cell is not None:
            on_cell(cells)
    if todo:  # on Dask: every cell in its own process, as many at once as there are workers
        def finished(job: Job, res: dict) -> None:
            c = Cell(**(res["cell"] if "cell" in res else job.payload["cell"]))
            if "cell" not in res:
                c.status, c.message = "failure", f"job: {res.get('error', '')}"[:600]
            _log_cell(c, log)
            cells.append(c)
            cells.sort(key=lambda x: order.get((x.axis, x.value, x.scene), len(order)))
            if on_cell is not None:
                on_cell(cells)

        run_jobs(client, _cell_job, [Job(f"cell-{order[(c.axis, c.value, c.scene)]:03d}",
                                         {"cell": dict(c.__dict__), "device": device,
                                          "timeout_s": timeout_s}) for c in todo], finished, log=log)
    return cells


def _log_cell(c: Cell, log) -> None:
    ms = f"{c.ms_per_step:.2f} ms/step" if c.ms_per_step is not None else ""
    log(f"  {c.axis:18s} {c.value:>8s} ({c.scene}): {c.status} {ms} {c.message[:140]}")


def _cell_job(payload: dict) -> dict:
    """A matrix cell as a Dask job (glaze_lab.engine): in its own process, on this worker's device."""
    c = run_cell_isolated(Cell(**payload["cell"]), worker_device(payload["device"]), payload["timeout_s"])
    return {"status": "ok", "cell": c.__dict__}


def _problem_job(payload: dict) -> dict:
    """A study problem as a Dask job: all its trials, on this worker's device."""
    try:
        ts = study_problems()[payload["name"]](worker_device(payload["device"]), payload["quick"])
    except Exception as exc:  # the problem could not be set up: reported as its one failed trial
        t = Trial(payload["name"], "setup", "-")
        t.fail(exc)
        ts = [t]
    return {"status": "ok", "trials": [dict(t.__dict__) for t in ts]}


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
              max_grid: int | None = None, max_particles: int | None = None, resume: bool = False,
              client=None) -> dict:
    """Run the sweeps (or, with ``extremes``, the stability matrix) and write JSON, Markdown and PNGs.

    With a Dask ``client`` (``glaze study --workers N`` or ``--scheduler``) the problems, or the
    matrix cells, run in parallel on its workers (glaze_lab.engine); timings taken while jobs
    share a device include that contention: one worker per GPU keeps them apart.
    """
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
                             max_particles=max_particles, done=done, client=client)
        md = save(cells)
        log(f"wrote {out_dir / 'extremes.json'} and {out_dir / 'extremes.md'}")
        log(md.split("\n")[2])
        return result
    available = study_problems()
    names = problems or tuple(available)
    bad = [p for p in names if p not in available]
    if bad:
        raise GlazeError(f"--problems: unknown problem(s) {', '.join(bad)}; available: {', '.join(available)}")
    trials: list[Trial] = []
    ran: dict[str, list[Trial]] = {}
    if client is not None:  # every problem as a job on the cluster; reported below in the usual order
        def finished(job: Job, res: dict) -> None:
            ran[job.payload["name"]] = [Trial(**d) for d in res.get("trials", [])] or \
                [Trial(job.payload["name"], "setup", "-", status="failure", message=f"job: {res.get('error')}")]

        run_jobs(client, _problem_job, [Job(f"problem-{n}", {"name": n, "device": str(dev), "quick": quick})
                                        for n in names], finished, log=log)
    for name in names:
        log(f"  {name} ...")
        t0 = time.perf_counter()
        try:
            ts = ran[name] if name in ran else available[name](str(dev), quick)
        except Exception as exc:  # the problem itself could not be set up (a missing stage...)
            t = Trial(name, "setup", "-")
            t.fail(exc)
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
             max_grid: int | None = None, max_particles: int | None = None, resume: bool = False,
             workers: int | None = None, scheduler: str | None = None) -> dict:
    names = tuple(p for p in problems.replace(" ", "").split(",") if p) if problems else None
    if command is None:
        command = "glaze " + " ".join(sys.argv[1:]) if len(sys.argv) > 1 and sys.argv[1] == "study" else ""
    kw = dict(device=device, quick=quick, problems=names, extremes=extremes, isolate=isolate, log=log,
              command=command, max_grid=max_grid, max_particles=max_particles, resume=resume)
    if not scheduler and (workers or 1) <= 1:
        return run_study(out, **kw)
    from .engine import dask_client

    with dask_client(scheduler, workers, device, log=log) as client:
        return run_study(out, **kw, client=client)
