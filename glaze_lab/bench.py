"""``glaze bench``: named benchmark scenes, timed the way a user runs them.

Scenes come from the plugins, through the ``glaze_bench_cases`` hook (``glaze_lab.hookspecs``):
each plugin builds the documents of its own models, grouped by name (``--scenes``; default:
every group). The built-in ones: ``paper_branch`` (glaze_ice: the paper-sized glaze scene,
every stage on), ``dam_break``, ``dam_break_fused``, ``dam_break_jacobi``, ``scale_particles``, ``scale_grid``,
``particle_order``, ``falling_block``, ``falling_block_empty`` (glaze_flip: FLIP stages only);
see those plugins' ``lab.py``. ``--quick`` shrinks every one of them so that the whole set
runs on a CPU in seconds.

Each scene is assembled twice from the same document. The *synchronised* run has
``simulation.timing`` on: every stage is bracketed by device synchronisations; after
``warmup`` untimed steps (module load, first launches) the medians over ``steps`` steps
give ms per substep of each stage and ms per step. The *plain* run is what ``glaze run``
does (on CUDA the substep is captured once as a CUDA graph and replayed; on the CPU it is
launched eagerly); after the same warm-up each of ``steps`` steps is timed up to a device
synchronisation and the median is reported. Particles·steps/s = live particles × plain
steps per second.

Memory: ``allocated_bytes`` is the sum of ``nbytes`` of every state field and of every
Warp array a stage holds (scratch), split into particle arrays (a dimension equal to the
particle capacity) and grid arrays (the rest), given per particle slot and per cell;
``tracked_peak_bytes`` is the high-water mark of Warp's native allocation tracker
between the start of assembly and the end of the synchronised run (every device,
temporaries included); on CUDA also the memory pool's process-wide high-water mark.

Bandwidth: for every stage that reads or writes particle fields, the bytes of those
fields for the live particles (each field read counted once, each field written counted
once: the compulsory particle traffic, a lower bound of what the kernels move; the grid
side of the transfers is left out) divided by the stage's synchronised median, against
the device's copy bandwidth measured by ``wp.copy`` of a large array (read + write
counted). On CUDA also per kernel (``glaze_lab.kernels.kernel_profile``): device time, launches and the
particle fields each kernel was given, over a few eager substeps.

Peer: NVIDIA Warp's own APIC fluid example (``warp.examples.fem.example_apic_fluid``,
shipped in warp-lang) is run in a subprocess, headless (``stage_path=None``), with its
CUDA graph where it supports one, at the voxel size whose particle count is closest to
the glaze scene it is compared with; its steps are timed like the plain run.
"""

from __future__ import annotations

import copy
import gc
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
import traceback
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .cases import BenchOptions, BenchScene, Target, collect
from .kernels import kernel_profile


# ----------------------------------------------------------------------------- scenes


def scene_groups(registry=None) -> dict:
    """``group name -> make(options, device)`` of every plugin's ``glaze_bench_cases``, and ``default_scene``."""
    return {**collect("glaze_bench_cases", registry), **shipped_scene_group(registry)}


def shipped_scene_group(registry=None) -> dict:
    """``default_scene``: the shipped default scene (``glaze_scenes`` hook, name "default") exactly as shipped —
    its own grid, particles and pipeline (``--n`` does not apply), on the bench's device."""
    import tomllib

    path = collect("glaze_scenes", registry).get("default")
    if path is None:
        return {}

    def make(opt: BenchOptions, device: str, path=Path(path)) -> list[BenchScene]:
        doc = tomllib.loads(path.read_text())
        doc["simulation"]["device"] = device
        g = doc["grid"]["shape"]
        return [BenchScene("default_scene", f"the shipped default scene ({path.name}: {doc.get('title', '')}), "
                                            f"{'×'.join(map(str, g))} cells, as shipped", doc,
                           targets=(Target("default 3-D scene (film on a branch): plain ms per step",
                                           "ms_per_step_plain", None, "ms", "runs"),))]

    return {"default_scene": make}


def build_scenes(opt: BenchOptions, device: str, registry=None) -> list[BenchScene]:
    """The scenes of the selected groups (every group when ``opt.scenes`` is None), in the order asked."""
    groups = scene_groups(registry)
    names = opt.scenes if opt.scenes is not None else tuple(groups)
    bad = [s for s in names if s not in groups]
    if bad:
        from glaze_core.errors import GlazeError

        raise GlazeError(f"--scenes: unknown scene(s) {', '.join(bad)}; available: {', '.join(groups)}")
    return [sc for name in names for sc in groups[name](opt, device)]


# ----------------------------------------------------------------------------- measurement helpers


def _tracker():
    """Warp's native allocation tracker (``wp.ScopedMemoryTracker``'s counters), or None if absent."""
    try:
        from warp._src.context import runtime

        core = runtime.core
        for fn in ("wp_alloc_tracker_enable", "wp_alloc_tracker_reset", "wp_alloc_tracker_get_peak_bytes"):
            getattr(core, fn)
        return core
    except Exception:  # pragma: no cover - other Warp versions
        return None


def named_warp_arrays(obj, path: str = "", seen: set[int] | None = None, depth: int = 0) -> list[tuple[str, Any]]:
    """(attribute path, array) of every Warp array an object holds (dicts, lists, tuples and plain objects
    followed, ``ctx`` and ``params`` not), each array once."""
    import warp as wp

    seen = set() if seen is None else seen
    found: list[tuple[str, Any]] = []
    if depth > 6:  # stage → solver → preconditioner → levels → level → array is 5 deep
        return found
    if isinstance(obj, wp.array):
        if obj.ptr is not None and id(obj) not in seen:
            seen.add(id(obj))
            found.append((path, obj))
        return found
    if isinstance(obj, dict):
        items = [(f"{path}[{k!r}]", v) for k, v in obj.items()]
    elif isinstance(obj, (list, tuple)):
        items = [(f"{path}[{i}]", v) for i, v in enumerate(obj)]
    elif hasattr(obj, "__dict__") and not isinstance(obj, type):
        items = [(f"{path}.{k}" if path else k, v) for k, v in vars(obj).items() if k not in ("ctx", "params")]
    else:
        return found
    for p, v in items:
        if isinstance(v, (wp.array, dict, list, tuple)) or (hasattr(v, "__dict__") and not callable(v)
                                                             and type(v).__module__.split(".")[0] != "warp"):
            found.extend(named_warp_arrays(v, p, seen, depth + 1))
    return found


def warp_arrays(obj) -> list:
    """Every Warp array an object holds in its attributes, deduplicated."""
    return [a for _, a in named_warp_arrays(obj)]


def nbytes(a) -> int:
    """Bytes a Warp array owns (its allocation; views count as the array they view, deduplicated by pointer)."""
    cap = getattr(a, "capacity", None)
    return int(cap) if cap else int(a.size) * __import__("warp").types.type_size_in_bytes(a.dtype)


def allocated_bytes(sim, top: int = 10) -> dict:
    """Bytes of the state's fields and the stages' scratch arrays, split into particle and grid arrays,
    with the ``top`` largest arrays named (``field:<name>`` or ``<stage key>:<attribute>``).

    The shared scratch pool (``state.scratch``, ``glaze_core.scratch``) counts once, chunk by chunk (a chunk is a
    particle array when its largest loan has 1 or 2 × the capacity rows), the stages' views into it not again, nor
    a view inside another array a stage holds;
    ``scratch_pool_borrowed_bytes`` gives what each stage borrowed before sharing."""
    st = sim.state
    cap = st.capacity
    cells = st.grid.cell_count
    seen_ptr: set[int] = set()
    part = grid = 0
    fields_b = scratch_b = 0
    named: list[tuple[int, str, str]] = []

    def add(label, a, is_field: bool, location: str | None = None):
        nonlocal part, grid, fields_b, scratch_b
        if a.ptr in seen_ptr or a.size == 0:
            return
        seen_ptr.add(a.ptr)
        nb = nbytes(a)
        is_particle = (location == "particle") if location else (cap > 0 and cap in tuple(a.shape))
        if is_particle:
            part += nb
        else:
            grid += nb
        if is_field:
            fields_b += nb
        else:
            scratch_b += nb
        named.append((nb, label, "particle" if is_particle else "grid"))

    for name, arr in st.fields.items():
        add(f"field:{name}", arr, True, st.specs[name].location)
    add("field:particle_count", st.particle_count, True, "global")
    pool = getattr(st, "scratch", None)
    if pool is not None:  # the shared scratch: its chunks once each (the stages' views into them are not re-counted)
        for i, chunk in enumerate(pool.chunks):
            loans = [ln for ln in pool.loans() if ln.chunk == i]
            big = max(loans, key=lambda ln: ln.nbytes, default=None)
            particle = big is not None and cap > 0 and big.array.shape[0] in (cap, 2 * cap)  # 2×: sort pairs
            add(f"scratch_pool[{i}] (largest: {big.holder}:{big.name})" if big else f"scratch_pool[{i}]", chunk,
                False, "particle" if particle else "cell")
    held = [(f"{stage.key}:{path}", arr) for stage in sim.stages for path, arr in named_warp_arrays(stage)
            if pool is None or not pool.holds(arr)]
    counted: list[tuple[int, int]] = []  # [ptr, end) of what is counted: a view inside one of them is not again
    for label, arr in sorted(held, key=lambda t: -nbytes(t[1])):
        lo, hi = arr.ptr, arr.ptr + nbytes(arr)
        if not any(a <= lo and hi <= b for a, b in counted):
            add(label, arr, False)
            counted.append((lo, hi))
    named.sort(key=lambda t: -t[0])
    shared = {"scratch_pool_bytes": pool.nbytes, "scratch_pool_borrowed_bytes": pool.holder_bytes()} if pool else {}
    return {"allocated_bytes": part + grid, "field_bytes": fields_b, "scratch_bytes": scratch_b, **shared,
            "particle_array_bytes": part, "grid_array_bytes": grid,
            "bytes_per_particle": part / cap if cap else None, "bytes_per_cell": grid / cells,
            "largest_arrays": [{"array": lab, "bytes": nb, "kind": kind,
                                "bytes_per_unit": nb / (cap if kind == "particle" and cap else cells)}
                               for want in ("particle", "grid")
                               for nb, lab, kind in [t for t in named if t[2] == want][:top]]}


def particle_traffic_bytes(sim, stage, live: int) -> int:
    """Compulsory particle-field bytes of one substep of a stage: each particle field read once, written once."""
    import warp as wp

    specs = sim.state.specs
    total = 0
    for names in (stage.reads, stage.writes):
        for name in dict.fromkeys(names):
            spec = specs.get(name)
            if spec is not None and spec.location == "particle":
                total += live * wp.types.type_size_in_bytes(spec.dtype)
    return total


def measure_copy_bandwidth(device, mib: int, repeats: int = 10) -> dict:
    """Device copy bandwidth [B/s] of ``wp.copy`` between two arrays of ``mib`` MiB (read + write counted)."""
    import warp as wp

    n = mib * (1 << 20) // 4
    a = wp.ones(n, dtype=wp.float32, device=device)
    b = wp.empty(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    wp.copy(b, a)
    wp.synchronize_device(device)
    batch = max(1, min(100, int(0.005 / max(time.perf_counter() - t0, 1e-9))))  # ≥ ~5 ms per sample
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(batch):
            wp.copy(b, a)
        wp.synchronize_device(device)
        times.append((time.perf_counter() - t0) / batch)
    t = statistics.median(times)
    ok = bool(np.allclose(b.numpy()[:: max(1, n // 1000)], 1.0))
    del a, b
    return {"bytes": 4 * n, "copies_per_sample": batch, "median_s": t, "bandwidth_B_per_s": 2.0 * 4 * n / t,
            "verified": ok}


def _clear_timing(sim) -> None:
    for v in sim.stage_seconds.values():
        v.clear()
    sim.step_seconds.clear()


def _live(sim) -> int:
    return int(sim.state.particle_count.numpy()[0])


def _finite(sim) -> tuple[bool, str]:
    """(True, '') if the between-step checks pass (finite fields, no stage flagging a problem), else the message."""
    from glaze_core.errors import GlazeError

    try:
        if hasattr(sim, "check"):
            sim.check()  # every stage's own check (store overflow, solver failure), then NaN/inf
        else:  # pragma: no cover - an engine without stage checks
            sim.health.raise_if_bad("after the benchmark steps")
        return True, ""
    except GlazeError as exc:
        return False, str(exc)


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating,)):
        return _json_safe(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


COLD_TOLERANCE = 1.0e-6
"""Relative residual ‖r‖/‖b‖ of the benchmark's cold re-solves (issue 10's MGPCG criterion)."""


def solver_metrics(sim, repeats: int = 3) -> dict:
    """Per stage that solves with the core's CG (``stage.solver``): the preconditioner, unknowns, the last solve's
    iterations and residual, and a cold re-solve (x = 0, to ‖r‖/‖b‖ ≤ ``COLD_TOLERANCE``, no absolute stop; median
    of ``repeats`` runs, each synchronised; captured as a CUDA graph on CUDA) of the system the stages up to it
    build once more (its vectors are shared scratch that later stages overwrite): its iterations and ms. The
    stage's x and tolerances are restored after; the run's state has moved on by that partial substep."""
    import warp as wp

    from glaze_core.solvers import ConjugateGradient

    out = {}
    for k, stage in enumerate(sim.stages):
        sol = getattr(stage, "solver", None)
        if not isinstance(sol, ConjugateGradient):
            continue
        last = sol.stats()
        dev = sim.device
        # the solver's vectors are scratch (glaze_core.scratch): a later stage's step may have overwritten b, so the
        # stages up to this one run once more (the run is over; its state is not used after) and the system this
        # leaves is the one re-solved
        with wp.ScopedDevice(dev):
            for st in sim.stages[: k + 1]:
                st.step(sim.state)
        keep = wp.clone(sol.x)

        def cold(sol=sol):
            sol.x.zero_()
            sol.solve()

        # the cold re-solve is to the issue's criterion ‖r‖/‖b‖ ≤ COLD_TOLERANCE, whatever the stage's tolerance
        kept_tol = (sol.rel2, sol.abs2)
        sol.rel2, sol.abs2 = COLD_TOLERANCE**2, 0.0

        graph = None
        if dev.is_cuda:
            with wp.ScopedCapture(device=dev) as cap:
                cold()
            graph = cap.graph
        times = []
        for _ in range(repeats):
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            wp.capture_launch(graph) if graph is not None else cold()
            wp.synchronize_device(dev)
            times.append(time.perf_counter() - t0)
        st = sol.stats()
        sol.rel2, sol.abs2 = kept_tol
        wp.copy(sol.x, keep)
        out[stage.key] = {"preconditioner": "jacobi" if sol.pre is None else type(sol.pre).__name__.lower(),
                          "unknowns": int(sol.sys.count.numpy()[0]), "iterations_last": last["iterations"],
                          "relative_residual_last": last["relative_residual"], "cold_iterations": st["iterations"],
                          "cold_relative_residual": st["relative_residual"],
                          "cold_solve_ms": 1e3 * statistics.median(times), "cold_tolerance": COLD_TOLERANCE,
                          "cuda_graph": graph is not None}
    return out


def run_scene(scene: BenchScene, warmup: int, steps: int, copy_bw: float | None) -> dict:
    """Time one scene (synchronised per stage, then plain) and measure its memory and particle bandwidth."""
    import warp as wp

    from glaze_core.runner import simulate

    tracker = _tracker()
    row: dict[str, Any] = {"scene": scene.name, "description": scene.description, "series": scene.series,
                           "series_value": scene.series_value, "targets": [asdict(t) for t in scene.targets]}
    doc = copy.deepcopy(scene.doc)
    doc["simulation"].update(timing=True, steps=warmup + steps)
    if tracker is not None:
        tracker.wp_alloc_tracker_enable(1)
        tracker.wp_alloc_tracker_reset()
    t0 = time.perf_counter()
    sim = simulate(doc)
    if scene.prepare is not None:
        scene.prepare(sim)
    row["assemble_s"] = time.perf_counter() - t0
    dev = sim.device
    row["grid"] = list(sim.state.grid.shape)
    row["cells"] = int(sim.state.grid.cell_count)
    row["capacity"] = int(sim.state.capacity)
    row["particles_initial"] = _live(sim)
    row["stages_in_order"] = [st.key for st in sim.stages]
    t0 = time.perf_counter()
    for _ in range(warmup):
        sim.step()
    wp.synchronize_device(dev)
    row["warmup_s"] = time.perf_counter() - t0
    _clear_timing(sim)
    live_before = _live(sim)
    for _ in range(steps):
        sim.step()
    wp.synchronize_device(dev)
    live = _live(sim)
    row["particles"] = live
    row["particles_timed_mean"] = 0.5 * (live_before + live)
    row["stage_ms"] = sim.stage_timing_ms()
    row["ms_per_step_synchronised"] = 1e3 * statistics.median(sim.step_seconds) if sim.step_seconds else None
    row["finite"], row["finite_message"] = _finite(sim)
    mem = allocated_bytes(sim)
    if tracker is not None:
        mem["tracked_peak_bytes"] = int(tracker.wp_alloc_tracker_get_peak_bytes())
        tracker.wp_alloc_tracker_enable(0)
    if dev.is_cuda:
        try:
            mem["mempool_used_high_bytes_process"] = int(wp.get_mempool_used_mem_high(dev))
            mem["mempool_used_current_bytes"] = int(wp.get_mempool_used_mem_current(dev))
        except Exception as exc:  # memory pools unsupported
            mem["mempool_note"] = f"{type(exc).__name__}: {exc}"
    row["memory"] = mem
    bw = {}
    n_mean = int(row["particles_timed_mean"])
    for stage in sim.stages:
        ms = row["stage_ms"].get(stage.key)
        b = particle_traffic_bytes(sim, stage, n_mean)
        if not b or not ms:
            continue
        rate = b / (ms * 1e-3)
        bw[stage.key] = {"particle_bytes": b, "ms": ms, "bandwidth_B_per_s": rate,
                         "fraction_of_copy": rate / copy_bw if copy_bw else None}
    row["particle_bandwidth"] = bw
    diag = {}
    for stage in sim.stages:
        try:
            for k, v in stage.diagnostics(sim.state).items():
                if isinstance(v, (int, float, np.floating, np.integer)):
                    diag[f"{stage.key}.{k}"] = _json_safe(v)
        except Exception as exc:  # a stage's diagnostics failing is reported, not fatal
            diag[f"{stage.key}.diagnostics_error"] = f"{type(exc).__name__}: {exc}"
    row["diagnostics"] = diag
    row["solvers"] = solver_metrics(sim)
    try:
        row["kernels"] = kernel_profile(sim, copy_bw)
    except Exception as exc:  # the profile failing is reported, not fatal
        row["kernels_error"] = f"{type(exc).__name__}: {exc}"
    del sim
    gc.collect()

    # plain run: what `glaze run` does (CUDA graph on CUDA, eager on CPU)
    per, mode, live_plain, ok, msg, batched = _plain_run(scene, warmup, steps, graph=True)
    row["plain_mode"] = mode
    row["ms_per_step_plain"] = 1e3 * statistics.median(per)
    row["ms_per_step_plain_min"] = 1e3 * min(per)
    row["ms_per_step_plain_batched"] = 1e3 * batched
    row["finite"] = row["finite"] and ok
    row["finite_message"] = row["finite_message"] or msg
    row["particles_plain"] = live_plain
    row["particle_steps_per_s"] = live_plain * 1e3 / row["ms_per_step_plain"]
    row["substeps_per_step"] = int(scene.doc["simulation"].get("substeps", 1))
    if mode == "cuda_graph":  # what the graph saves: the same launches issued one by one, no synchronisation
        per, _, _, ok, msg, _ = _plain_run(scene, warmup, steps, graph=False)
        row["ms_per_step_eager"] = 1e3 * statistics.median(per)
        row["finite"] = row["finite"] and ok
        row["finite_message"] = row["finite_message"] or msg
    return row


def _plain_run(scene: BenchScene, warmup: int, steps: int, graph: bool):
    """Per-step wall times [s] of a run without stage timing (CUDA graph if ``graph`` and on CUDA)."""
    import warp as wp

    from glaze_core.runner import simulate

    doc = copy.deepcopy(scene.doc)
    doc["simulation"].update(timing=False, cuda_graph=graph, steps=warmup + steps)
    sim = simulate(doc)
    if scene.prepare is not None:
        scene.prepare(sim)
    mode = "cuda_graph" if sim._use_graph else "eager"
    for _ in range(warmup):
        sim.step()
    wp.synchronize_device(sim.device)
    per = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step()
        wp.synchronize_device(sim.device)
        per.append(time.perf_counter() - t0)
    live = _live(sim)  # at the end of the per-step timings (rain scenes grow)
    t0 = time.perf_counter()  # the same number of steps back to back, one synchronisation at the end
    for _ in range(steps):
        sim.step()
    wp.synchronize_device(sim.device)
    batched = (time.perf_counter() - t0) / steps
    ok, msg = _finite(sim)
    del sim
    gc.collect()
    return per, mode, live, ok, msg, batched


# ----------------------------------------------------------------------------- the peer


PEER_MODULE = "warp.examples.fem.example_apic_fluid"


def peer_voxel_size(particles: int) -> tuple[float, int]:
    """Voxel size of the APIC example giving the particle count closest to ``particles``, and that count.

    The example fills [−5, 5]³ with (2k + 1)³ particles for k = ⌊10 / voxel_size⌋."""
    k0 = max(1, int((particles ** (1.0 / 3.0) - 1.0) / 2.0))
    k = min((k0, k0 + 1), key=lambda j: abs(math.log((2 * j + 1) ** 3 / max(particles, 1))))
    vs = 10.0 / k
    if int(np.array(10.0 / vs, dtype=int)) != k:  # the example's own truncation
        vs = 10.0 / (k + 1e-6)
    return vs, (2 * k + 1) ** 3


PEER_SCRIPT = r"""
import json, statistics, sys, time, warnings
import warp as wp
wp.config.quiet = True
voxel, warmup, steps, device = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
wp.set_module_options({"enable_backward": False})
import warp.examples.fem.example_apic_fluid as m
with wp.ScopedDevice(device):
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ex = m.Example(quiet=True, stage_path=None, voxel_size=voxel)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(warmup):
        ex.step()
    wp.synchronize_device()
    warm = time.perf_counter() - t0
    per = []
    for _ in range(steps):
        t0 = time.perf_counter()
        ex.step()
        wp.synchronize_device()
        per.append(time.perf_counter() - t0)
    q = ex.state_0.particle_q.numpy()
    out = {"particles": int(q.shape[0]), "ms_per_step": 1e3 * statistics.median(per), "ms_per_step_min": 1e3 * min(per),
           "setup_s": setup, "warmup_s": warm, "cuda_graph": bool(getattr(ex, "_use_cuda_graph", False)),
           "finite": bool(__import__("numpy").isfinite(q).all()), "dt_s": ex.sim_dt,
           "warnings": [str(x.message) for x in w], "device": str(wp.get_device())}
print("PEER_JSON " + json.dumps(out))
"""


def run_peer(particles: int, device: str, warmup: int, steps: int, timeout_s: float) -> dict:
    """Time Warp's APIC fluid example at about ``particles`` particles in a subprocess; a note when it cannot run."""
    import importlib.util

    vs, expected = peer_voxel_size(particles)
    res: dict[str, Any] = {"module": PEER_MODULE, "voxel_size": vs, "particles_target": particles,
                           "particles_expected": expected,
                           "command": f"python -m {PEER_MODULE} --stage-path None --voxel-size {vs:.6g} "
                                      f"--device {device} --quiet"}
    if importlib.util.find_spec(PEER_MODULE) is None:
        res["skipped"] = f"{PEER_MODULE} is not installed with this warp-lang"
        return res
    try:
        proc = subprocess.run([sys.executable, "-c", PEER_SCRIPT, repr(vs), str(warmup), str(steps), device],
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        res["skipped"] = f"did not finish within {timeout_s:.0f} s"
        return res
    line = next((ln for ln in reversed(proc.stdout.splitlines()) if ln.startswith("PEER_JSON ")), None)
    if proc.returncode != 0 or line is None:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        res["skipped"] = f"could not run (exit {proc.returncode}): {' | '.join(tail)}"
        return res
    res.update(json.loads(line[len("PEER_JSON "):]))
    res["particle_steps_per_s"] = res["particles"] * 1e3 / res["ms_per_step"]
    return res


# ----------------------------------------------------------------------------- the whole run


def device_info(device) -> dict:
    import warp as wp

    info = {"device": str(device), "device_name": device.name, "warp": wp.__version__,
            "python": platform.python_version(), "platform": platform.platform(), "cpu": platform.processor() or
            platform.machine(), "cpu_count": os.cpu_count()}
    try:
        info["load_average_1_5_15min"] = [round(x, 2) for x in os.getloadavg()]  # other work sharing the host
    except OSError:  # pragma: no cover - not on every platform
        pass
    if device.is_cuda:
        try:
            v = int(wp.get_cuda_driver_version())  # e.g. 12040: the CUDA API version the driver supports
            info["cuda_driver_api"] = f"{v // 1000}.{(v % 1000) // 10}"
            info["device_memory_bytes"] = int(device.total_memory)
            info["mempool_enabled"] = bool(wp.is_mempool_enabled(device))
        except Exception:
            pass
        try:  # the NVIDIA driver's own version
            smi = subprocess.run(["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"],
                                 capture_output=True, text=True, timeout=20)
            if smi.returncode == 0 and smi.stdout.strip():
                info["driver"] = smi.stdout.strip().splitlines()[0]
        except (OSError, subprocess.SubprocessError):
            pass
    return info


def run_bench(opt: BenchOptions, out_dir: Path | None = None, log=print, command: str = "") -> dict:
    """Run every scene of ``opt`` and the peer; write ``bench.json`` and ``bench.md`` to ``out_dir``."""
    import warp as wp

    from glaze_core.devices import resolve_device

    dev = resolve_device(opt.device)
    result: dict[str, Any] = {"command": command, "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                              "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(opt).items()},
                              **device_info(dev)}
    result["copy_bandwidth"] = measure_copy_bandwidth(dev, opt.copy_mib)
    copy_bw = result["copy_bandwidth"]["bandwidth_B_per_s"]
    log(f"device {dev} ({dev.name}), Warp {wp.__version__}; copy bandwidth {copy_bw / 1e9:.1f} GB/s "
        f"({opt.copy_mib} MiB wp.copy, read+write)")
    rows = []
    result["scenes"] = rows
    for scene in build_scenes(opt, str(dev)):
        log(f"  {scene.name}: {scene.description}")
        try:
            row = run_scene(scene, opt.warmup, opt.steps, copy_bw)
        except Exception as exc:  # one failing scene must not lose the others
            row = {"scene": scene.name, "description": scene.description, "series": scene.series,
                   "series_value": scene.series_value, "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(limit=6)}
            log(f"    FAILED: {row['error']}")
        else:
            log(f"    {row['particles']} particles, {'x'.join(map(str, row['grid']))} cells: "
                f"{row['ms_per_step_plain']:.3f} ms/step plain ({row['plain_mode']}), "
                f"{row['ms_per_step_synchronised']:.3f} ms/step synchronised")
        rows.append(row)
        if out_dir is not None:
            write_outputs(result, out_dir)
    result["peer"] = []
    if opt.peer:
        targets = _peer_targets(rows, opt.quick_mode)
        for scene_name, n in targets:
            log(f"  peer {PEER_MODULE} at ~{n} particles (vs {scene_name})")
            p = run_peer(n, str(dev), max(1, opt.warmup), opt.steps, opt.peer_timeout_s)
            p["compared_with"] = scene_name
            glaze = next(r for r in rows if r["scene"] == scene_name)
            if "ms_per_step" in p:
                p["glaze_ms_per_step_plain"] = glaze["ms_per_step_plain"]
                p["ratio_ms_glaze_over_peer"] = glaze["ms_per_step_plain"] / p["ms_per_step"]
                p["ratio_throughput_glaze_over_peer"] = glaze["particle_steps_per_s"] / p["particle_steps_per_s"]
                log(f"    {p['particles']} particles: {p['ms_per_step']:.3f} ms/step; glaze/peer ms ratio "
                    f"{p['ratio_ms_glaze_over_peer']:.3f}")
            else:
                log(f"    skipped: {p['skipped']}")
            result["peer"].append(p)
    else:
        result["peer_note"] = "peer not run (--no-peer)"
    result["targets"] = check_targets(rows, result["peer"])
    result["finished_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    if out_dir is not None:
        write_outputs(result, out_dir)
    return result


MEMORY_BUDGET = (100.0, 64.0)
"""Issue 10's memory budget: bytes per particle slot and per cell (``memory.tracked_peak_over_budget``)."""


def _where(r: dict) -> str:
    return f"{r['scene']}, {'x'.join(map(str, r['grid']))} cells, {r['particles']} particles"


def _peer_ratio(r: dict, peers) -> tuple | None:
    p = next((p for p in peers if p.get("compared_with") == r["scene"] and "ms_per_step" in p), None)
    if p is None:
        return None
    return (p["ratio_throughput_glaze_over_peer"],
            f"particles·steps/s; the peer at {p['particles']} particles, {p['ms_per_step']:.3g} ms/step", {})


def _tracked_peak(r: dict, peers) -> tuple | None:
    m = r["memory"]
    if m.get("tracked_peak_bytes") is None:
        return None
    budget = MEMORY_BUDGET[0] * r["capacity"] + MEMORY_BUDGET[1] * r["cells"]
    return m["tracked_peak_bytes"] / budget, r["scene"], {}


def _bandwidth(slot: str):
    def metric(r: dict, peers) -> tuple | None:
        key, bw = next(((k, b) for k, b in r["particle_bandwidth"].items() if k.split("/")[0] == slot), (None, None))
        if bw is None or bw.get("fraction_of_copy") is None:
            return None
        return bw["fraction_of_copy"], f"{r['scene']}, {key}", {}
    return metric


def _solve(key: str):
    def metric(r: dict, peers) -> tuple | None:
        proj = next((v for k, v in r.get("solvers", {}).items() if k.startswith("projection/")), None)
        if proj is None:
            return None
        return proj[key], f"{r['scene']}, cold solve, {proj['preconditioner']}, {proj['unknowns']} unknowns", proj
    return metric


METRICS = {
    "ms_per_step_plain": lambda r, peers: (r["ms_per_step_plain"], _where(r), {}),
    "peer.throughput_ratio": _peer_ratio,
    "memory.bytes_per_particle": lambda r, peers: (r["memory"]["bytes_per_particle"], r["scene"], {}),
    "memory.bytes_per_cell": lambda r, peers: (r["memory"]["bytes_per_cell"], r["scene"], {}),
    "memory.tracked_peak_over_budget": _tracked_peak,
    **{f"bandwidth.{slot}": _bandwidth(slot) for slot in ("p2g", "g2p", "advect")},
    "solver.cold_iterations": _solve("cold_iterations"),
    "solver.cold_solve_ms": _solve("cold_solve_ms"),
}
"""What a :class:`glaze_lab.cases.Target` can name: ``metric(row, peer runs) -> (value, where it came from,
fields for the target's name)``, or None where the row lacks it (no peer ran, no tracker, no solver)."""


def check_targets(rows: list[dict], peers: list[dict] | tuple = ()) -> list[dict]:
    """The targets each row's scene declared (``BenchScene.targets``, kept in the row), each with the value
    measured in these rows and peer runs, then those of the scaling series (every ×8 step of the grid series,
    10 M particles). A target whose scene was not run, or whose metric the row lacks, is left out."""
    ok = {r["scene"]: r for r in rows if "error" not in r}
    out = []

    def add(name, value, limit, unit, note, bound="max"):
        met = None
        if bound == "runs":
            met = value is not None
        elif value is not None:
            met = value <= limit if bound == "max" else value >= limit
        out.append({"target": name, "value": value, "limit": limit, "unit": unit, "bound": bound, "met": met,
                    "from": note})

    for r in ok.values():
        for t in r.get("targets", []):
            if t["metric"] not in METRICS:
                raise KeyError(f"bench scene {r['scene']!r}: target {t['name']!r} names an unknown metric "
                               f"{t['metric']!r}; known: {', '.join(METRICS)}")
            got = METRICS[t["metric"]](r, peers)
            if got is not None:
                value, note, fields = got
                add(t["name"].format(**fields), value, t["limit"], t["unit"], note, t["bound"])
    grid = sorted((r for r in ok.values() if r["series"] == "grid"), key=lambda r: r["cells"])
    pairs = [(a, b) for a in grid for b in grid if b["cells"] == 8 * a["cells"]]
    for a, b in pairs:  # every ×8 step of the series (issue 10's is 128³ → 256³)
        add(f"empty domain ×8 at the same liquid, added time ({b['grid'][0]}³ vs {a['grid'][0]}³)",
            b["ms_per_step_plain"] / a["ms_per_step_plain"] - 1.0, 0.10, "", f"{b['scene']} vs {a['scene']}")
    big = [(a, b) for a in grid for b in grid if a["grid"] == [128] * 3 and b["grid"] == [512] * 3]
    if big:
        a, b = big[0]
        add("512³ / 128³ at the same liquid, ms per step", b["ms_per_step_plain"] / a["ms_per_step_plain"], 2.0, "×",
            f"{b['scene']} vs {a['scene']}")
    for r in ok.values():
        if r["series"] == "particles" and r["particles"] >= 10_000_000 and r["finite"]:
            add("10 M particles on 256³ cells fit and run: plain ms per step", r["ms_per_step_plain"], None, "ms",
                _where(r), bound="runs")
    return out


def _limit(t: dict) -> str:
    if t.get("bound") == "runs":
        return "runs"
    return f"{'≥' if t.get('bound') == 'min' else '≤'} {t['limit']:g} {t['unit']}"


def _peer_targets(rows: list[dict], quick: bool) -> list[tuple[str, int]]:
    """The FLIP-only scenes the peer is compared with: the dam break (not with --quick) and the smallest point
    of the particle series (the paper's ~20,000 particles at full size)."""
    ok = [r for r in rows if "error" not in r]
    picks = [r for r in ok if r["scene"] == "dam_break" and not quick]
    series = [r for r in ok if r["series"] == "particles"]
    if series:
        picks.append(min(series, key=lambda r: r["particles"]))
    elif quick:
        picks += [r for r in ok if r["scene"] == "dam_break"]
    return [(r["scene"], int(r["particles"])) for r in picks]


# ----------------------------------------------------------------------------- reports


def _fmt(v, spec=".3f", none="–"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return format(v, spec)


def _mb(b):
    return _fmt(None if b is None else b / 2**20, ".1f")


def _driver(result: dict) -> str:
    parts = [f"driver {result['driver']}"] if result.get("driver") else []
    if result.get("cuda_driver_api"):
        parts.append(f"CUDA {result['cuda_driver_api']}")
    return ", " + ", ".join(parts) if parts else ""


def markdown(result: dict) -> str:
    load = result.get("load_average_1_5_15min")
    lines = [f"# glaze bench — {result['device']} ({result['device_name']})", "",
             f"Warp {result['warp']}, Python {result['python']}, {result['platform']}, {result.get('cpu_count')} CPUs"
             f"{_driver(result)}"
             f"{f', load average {load[0]} / {load[1]} / {load[2]} at the start' if load else ''}; started "
             f"{result['started_utc']}.", ""]
    if result.get("command"):
        lines += [f"Command: `{result['command']}`", ""]
    cb = result["copy_bandwidth"]
    lines += [f"Copy bandwidth (`wp.copy` of {cb['bytes'] / 2**20:.0f} MiB, read + write counted, median of 10): "
              f"**{cb['bandwidth_B_per_s'] / 1e9:.1f} GB/s**.", "",
              f"Each scene: {result['options']['warmup']} warm-up steps, then the median of "
              f"{result['options']['steps']} steps. *plain* = as `glaze run` (CUDA graph on CUDA, eager on CPU), "
              "each step timed to a device synchronisation; *sync* = every stage between device "
              "synchronisations (`simulation.timing`).", "",
              "| scene | cells | particles | plain ms/step | sync ms/step | particles·steps/s | B/particle | B/cell "
              "| allocated MiB | tracked peak MiB | checks pass |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["scenes"]:
        if "error" in r:
            lines.append(f"| {r['scene']} | – | – | **failed**: {r['error'][:120]} | | | | | | | |")
            continue
        m = r["memory"]
        lines.append(f"| {r['scene']} | {'×'.join(map(str, r['grid']))} | {r['particles']} | "
                     f"{_fmt(r['ms_per_step_plain'])} ({r['plain_mode']}"
                     f"{'; eager ' + _fmt(r['ms_per_step_eager']) if 'ms_per_step_eager' in r else ''}) | "
                     f"{_fmt(r['ms_per_step_synchronised'])} | "
                     f"{_fmt(r['particle_steps_per_s'], '.3g')} | {_fmt(m['bytes_per_particle'], '.1f')} | "
                     f"{_fmt(m['bytes_per_cell'], '.1f')} | {_mb(m['allocated_bytes'])} | "
                     f"{_mb(m.get('tracked_peak_bytes'))} | {'yes' if r['finite'] else 'NO'} |")
    if result.get("targets"):
        lines += ["", "## the issue's targets (one H100)", "", "| target | measured | limit | met | from |",
                  "|---|---|---|---|---|"]
        for t in result["targets"]:
            lines.append(f"| {t['target']} | {_fmt(t['value'], '.4g')} {t['unit']} | {_limit(t)} | "
                         f"{'yes' if t['met'] else 'no' if t['met'] is not None else '–'} | {t['from']} |")
        if result["device"] == "cpu":
            lines += ["", "On the CPU the speed targets are not expected to hold; they are the GPU's."]
    lines += ["", "## ms per substep of each stage (synchronised medians)", ""]
    for r in result["scenes"]:
        if "error" in r:
            continue
        lines.append(f"- **{r['scene']}**: " + ", ".join(f"{k} {v:.3f}" for k, v in r["stage_ms"].items()))
    lines += ["", "## linear solves", "",
              "Per CG-solving stage after the timed steps: the last substep's solve, then a cold re-solve of the same "
              f"system from x = 0 to ‖r‖/‖b‖ ≤ {COLD_TOLERANCE:g} (synchronised median of 3; a CUDA graph on CUDA).",
              "",
              "| scene | stage | preconditioner | unknowns | iterations (last) | cold iterations | cold ‖r‖/‖b‖ "
              "| cold solve ms |", "|---|---|---|---|---|---|---|---|"]
    for r in result["scenes"]:
        for k, v in r.get("solvers", {}).items():
            lines.append(f"| {r['scene']} | {k} | {v['preconditioner']} | {v['unknowns']} | {v['iterations_last']} | "
                         f"{v['cold_iterations']} | {v['cold_relative_residual']:.2e} | {v['cold_solve_ms']:.3f} |")
    lines += ["", "## particle-kernel bandwidth", "",
              "Compulsory particle-field bytes (live particles × bytes of each particle field the stage reads, plus "
              "each it writes) per synchronised stage median; a lower bound of the traffic (the grid side of the "
              "transfers is not counted).", "",
              "| scene | stage | MB per substep | ms | GB/s | of copy bandwidth |", "|---|---|---|---|---|---|"]
    for r in result["scenes"]:
        for k, b in r.get("particle_bandwidth", {}).items():
            lines.append(f"| {r['scene']} | {k} | {b['particle_bytes'] / 1e6:.3f} | {b['ms']:.3f} | "
                         f"{b['bandwidth_B_per_s'] / 1e9:.2f} | {_fmt(b['fraction_of_copy'], '.1%')} |")
    profiled = [r for r in result["scenes"] if r.get("kernels")]
    if profiled:
        lines += ["", "## kernels (CUDA)", "",
                  "Device time of every kernel over 3 eager substeps after the timed steps (`wp.timing_begin`, CUDA "
                  "events; no graph), the 12 slowest per scene. Particle MB: live particles × item size of each "
                  "particle field the kernel was given, once per launch (a lower bound of its particle traffic; "
                  "grid arrays not counted); GB/s and the fraction of the copy bandwidth follow from it "
                  "(`glaze_lab/kernels.py`).", "",
                  "| scene | stage | kernel | launches | µs per substep | particle MB | GB/s | of copy |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in profiled:
            for k in r["kernels"][:12]:
                rate = k["bandwidth_B_per_s"]
                lines.append(f"| {r['scene']} | {k['stage'] or '(Warp)'} | `{k['kernel']}` | "
                             f"{k['launches_per_substep']:.3g} | {k['us_per_substep']:.1f} | "
                             f"{_fmt(k['particle_bytes_per_substep'] / 1e6 if k['particle_bytes_per_substep'] else None)} | "
                             f"{_fmt(rate / 1e9 if rate else None, '.1f')} | {_fmt(k['fraction_of_copy'], '.1%')} |")
    lines += ["", "## peer: Warp's APIC fluid example", ""]
    if result.get("peer"):
        lines += ["| compared with | glaze particles | glaze ms/step | peer particles | peer ms/step | ratio glaze/peer "
                  "(ms) | ratio (particles·steps/s) | peer CUDA graph |", "|---|---|---|---|---|---|---|---|"]
        for p in result["peer"]:
            g = next((r for r in result["scenes"] if r["scene"] == p["compared_with"]), {})
            if "ms_per_step" in p:
                lines.append(f"| {p['compared_with']} | {g.get('particles')} | {_fmt(p['glaze_ms_per_step_plain'])} | "
                             f"{p['particles']} | {_fmt(p['ms_per_step'])} | {_fmt(p['ratio_ms_glaze_over_peer'])} | "
                             f"{_fmt(p['ratio_throughput_glaze_over_peer'])} | {p['cuda_graph']} |")
            else:
                lines.append(f"| {p['compared_with']} | {g.get('particles')} | – | ~{p['particles_expected']} | "
                             f"skipped: {p['skipped'][:150]} | | | |")
        lines += ["", "Peer command equivalent: " + "; ".join(f"`{p['command']}`" for p in result["peer"])]
    else:
        lines.append(result.get("peer_note", "no peer run"))
    lines += ["", "## memory", "",
              "| scene | state fields MiB | stage scratch MiB | particle arrays MiB | grid arrays MiB | capacity | "
              "cells | CUDA mempool high (process) MiB |", "|---|---|---|---|---|---|---|---|"]
    for r in result["scenes"]:
        if "error" in r:
            continue
        m = r["memory"]
        lines.append(f"| {r['scene']} | {_mb(m['field_bytes'])} | {_mb(m['scratch_bytes'])} | "
                     f"{_mb(m['particle_array_bytes'])} | {_mb(m['grid_array_bytes'])} | {r['capacity']} | "
                     f"{r['cells']} | {_mb(m.get('mempool_used_high_bytes_process'))} |")
    big = next((r for r in result["scenes"] if r["scene"] == "dam_break" and "error" not in r), None) or \
        next((r for r in result["scenes"] if "error" not in r), None)
    if big is not None:
        lines += ["", f"Largest arrays of {big['scene']} (bytes per particle slot or per cell):", ""]
        lines += [f"- {a['kind']}: `{a['array']}` {a['bytes_per_unit']:.1f} B" for a in big["memory"]["largest_arrays"]]
    return "\n".join(lines) + "\n"


def short_table(result: dict) -> str:
    head = f"{'scene':26s} {'cells':>13s} {'particles':>10s} {'plain ms':>10s} {'sync ms':>10s} {'Mpart·st/s':>10s} " \
           f"{'B/part':>7s} {'B/cell':>7s}"
    lines = [f"glaze bench on {result['device']} ({result['device_name']}), Warp {result['warp']}{_driver(result)}",
             *([f"command: {result['command']}"] if result.get("command") else []), head,
             "-" * len(head)]
    for r in result["scenes"]:
        if "error" in r:
            lines.append(f"{r['scene']:26s} FAILED: {r['error'][:80]}")
            continue
        m = r["memory"]
        lines.append(f"{r['scene']:26s} {'x'.join(map(str, r['grid'])):>13s} {r['particles']:>10d} "
                     f"{r['ms_per_step_plain']:10.3f} {_fmt(r['ms_per_step_synchronised'], '10.3f')} "
                     f"{r['particle_steps_per_s'] / 1e6:10.3f} {_fmt(m['bytes_per_particle'], '7.1f')} "
                     f"{m['bytes_per_cell']:7.1f}")
    for t in result.get("targets", []):
        met = "met" if t["met"] else "NOT met" if t["met"] is not None else "-"
        lines.append(f"target: {t['target']}: {_fmt(t['value'], '.4g')} {t['unit']} ({_limit(t)}) {met}")
    for p in result.get("peer", []):
        if "ms_per_step" in p:
            lines.append(f"peer APIC example {p['particles']:>10d} particles: {p['ms_per_step']:.3f} ms/step; "
                         f"glaze {p['compared_with']} / peer = {p['ratio_ms_glaze_over_peer']:.3f} (ms), "
                         f"{p['ratio_throughput_glaze_over_peer']:.3f} (throughput)")
        else:
            lines.append(f"peer APIC example skipped: {p['skipped'][:100]}")
    return "\n".join(lines)


def clean_json(v):
    """A copy of ``v`` that strict JSON accepts: NaN and infinity become null, numpy scalars plain numbers."""
    if isinstance(v, dict):
        return {str(k): clean_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [clean_json(x) for x in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, Path):
        return str(v)
    return v


def write_outputs(result: dict, out_dir: Path) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench.json").write_text(json.dumps(clean_json(result), indent=2, default=_json_default,
                                                   allow_nan=False))
    (out_dir / "bench.md").write_text(markdown(result))


def _json_default(v):
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, Path):
        return str(v)
    return str(v)


def _int_list(text: str | None, what: str) -> tuple[int, ...] | None:
    from glaze_core.errors import GlazeError

    if text is None:
        return None
    try:
        vals = tuple(int(float(v)) for v in text.replace(" ", "").split(",") if v)
    except ValueError:
        raise GlazeError(f"{what}: expected a comma list of integers, got {text!r}") from None
    if not vals or any(v < 1 for v in vals):
        raise GlazeError(f"{what}: expected positive integers, got {text!r}")
    return vals


def cli_main(out: Path, quick: bool = False, device: str = "auto", scenes: str | None = None,
             sizes: str | None = None, particles: str | None = None, n: int | None = None,
             steps: int | None = None, warmup: int | None = None, peer: bool = True, log=print,
             command: str | None = None) -> dict:
    """``glaze bench``: options as the command line gives them; writes ``out/bench.{json,md}``, prints a table."""
    from glaze_core.errors import GlazeError

    kw: dict[str, Any] = {"device": device, "peer": peer}
    if scenes:
        names = tuple(s for s in scenes.replace(" ", "").split(",") if s)
        known = tuple(scene_groups())
        bad = [s for s in names if s not in known]
        if bad:
            raise GlazeError(f"--scenes: unknown scene(s) {', '.join(bad)}; available: {', '.join(known)}")
        kw["scenes"] = names
    if (v := _int_list(sizes, "--sizes")) is not None:
        kw["grid_series"] = v
    if (v := _int_list(particles, "--particles")) is not None:
        kw["particle_series"] = v
    for name, val in (("n", n), ("steps", steps), ("warmup", warmup)):
        if val is not None:
            if val < (0 if name == "warmup" else 1):
                raise GlazeError(f"--{name}: must be {'≥ 0' if name == 'warmup' else '≥ 1'}, got {val}")
            kw[name] = val
    if not quick and n is None and sizes is None and particles is None:
        from glaze_core.devices import resolve_device

        if not resolve_device(device).is_cuda:
            raise GlazeError("the full-size benchmark (128³ cells, 4 M particles) is meant for a CUDA device and "
                             "would take hours on the CPU: use --quick, or choose the sizes (--n, --sizes, "
                             "--particles)")
    opt = BenchOptions.quick(**kw) if quick else BenchOptions(**kw)
    if command is None:
        command = "glaze bench " + " ".join(sys.argv[2:]) if len(sys.argv) > 1 and sys.argv[1] == "bench" else ""
    result = run_bench(opt, Path(out), log=log, command=command or f"glaze bench --out {out}" + (" --quick" if quick else ""))
    log(f"wrote {Path(out) / 'bench.json'} and {Path(out) / 'bench.md'}")
    log(short_table(result))
    return result
