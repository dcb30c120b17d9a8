"""``glaze bench``: named benchmark scenes, timed the way a user runs them.

Scenes (``n`` = cells per axis; ``--quick`` shrinks every one of them so that the whole
set runs on a CPU in seconds):

- ``paper_branch``: the paper-sized glaze scene, every stage on (rain emission, P2G,
  forces, particle↔cell exchange, Crank–Nicolson conduction, PCG projection, G2P, RK
  advection, sticking, heat-balance freezing): a filled branch of SOLID particles along z
  in an n³ box of h = 2.5 mm cells, its radius chosen so that the branch holds about
  ``paper_particles`` (20,000) particles, in 360 mm/h supercooled rain at −5 °C.
- ``dam_break``: a liquid column of ½ × ½ × 1 of an n³ box (h = 1/n m), 2³ particles per
  cell: 4.19 M particles at n = 128; FLIP stages only.
- ``scale_particles``: a liquid cube on the floor of an n³ box, of about N particles for
  each N of the series (FLIP stages).
- ``scale_grid``: the same ~20,000-particle cube (same cells of h = 1/128 m) in boxes of
  n³ cells for each n of ``--sizes``: the cost of the empty domain.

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
counted).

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

PAPER_H = 2.5e-3  # [m] cell size of the paper-sized branch scene
PAPER_RADIUS = 1.0e-3  # [m] particle radius r_d (the paper's)
PAPER_TIME_LAPSE = 50.0  # storm time-lapse of the paper-sized scene (scene.params.time_lapse)
FLIP_STAGES = ("p2g", "forces", "projection", "g2p", "advect")


# ----------------------------------------------------------------------------- scenes


@dataclass
class BenchScene:
    """A named benchmark case: a scene document and what it is."""

    name: str
    description: str
    doc: dict
    series: str = ""  # "particles" / "grid" for the scaling series, "" for the named scenes
    series_value: float = 0.0
    prepare: Any = None  # optional host function(sim) applied to the built state before timing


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
        flat = (c[:, 0] * g.shape[1] + c[:, 1]) * g.shape[2] + c[:, 2]
        perm = np.argsort(flat, kind="stable")
    for name, arr in st.fields.items():
        if st.specs[name].location == "particle":
            host = arr.numpy()
            host[:n] = host[:n][perm]
            arr.assign(host)


def particle_order_scenes(n: int, device: str) -> list[BenchScene]:
    """The dam break with its particles shuffled in memory, and sorted by cell: does sorting pay?"""
    out = []
    for order in ("shuffled", "sorted"):
        sc = dam_break_scene(n, device)
        sc.name = f"dam_break_{order}"
        sc.description += f"; particle slots {order}" + (" by cell index" if order == "sorted" else " at random")
        sc.series, sc.series_value = "order", 0.0 if order == "shuffled" else 1.0
        sc.prepare = (lambda sim, o=order: reorder_particles(sim, o))
        out.append(sc)
    return out


def _flip_pipeline(transfer: str = "flip") -> list[dict]:
    from glaze_flip.presets import flip_pipeline

    return flip_pipeline(transfer, "pcg", advect_params={"max_speed": 5.0})


def _flip_doc(n: int, h: float, liquid: list, dt: float, device: str, transfer: str = "flip") -> dict:
    from glaze_flip.presets import flip_document

    return flip_document(shape=(n, n, n), cell_size=h, dt=dt, steps=1, device=device, liquid=liquid,
                         particles_per_axis=2, transfer=transfer, projection="pcg",
                         advect_params={"max_speed": 5.0})


def dam_break_scene(n: int, device: str, transfer: str = "flip") -> BenchScene:
    h = 1.0 / n
    L = n * h
    liquid = [((0.0, 0.0, 0.0), (0.5 * L, 0.5 * L, L))]
    doc = _flip_doc(n, h, liquid, 2.0e-3, device, transfer)
    return BenchScene("dam_break", f"dam break, column ½×½×1 of a {n}³ box, 8 particles per liquid cell, "
                                   f"{transfer.upper()} + PCG, dt 2 ms", doc)


def cube_scene(n: int, particles: int, device: str, h: float | None = None, name: str = "cube",
               series: str = "", value: float = 0.0) -> BenchScene:
    """A liquid cube of k³ cells (8 particles per cell, k³·8 ≈ ``particles``) on the floor of an n³ box."""
    h = h if h is not None else 1.0 / n
    k = max(1, min(n, round((particles / 8.0) ** (1.0 / 3.0))))
    c = 0.5 * n * h
    lo = (c - 0.5 * k * h, 0.0, c - 0.5 * k * h)
    # snap to cell faces so the block is exactly k³ cells
    lo = tuple(round(v / h) * h for v in lo)
    liquid = [(lo, (lo[0] + k * h, lo[1] + k * h, lo[2] + k * h))]
    doc = _flip_doc(n, h, liquid, 2.0e-3, device)
    return BenchScene(name, f"liquid cube {k}³ cells ({8 * k**3} particles) in a {n}³ box, h = {h:.4g} m, "
                            "FLIP + PCG, dt 2 ms", doc, series, value)


def branch_radius_for(particles: int, length: float, r: float = PAPER_RADIUS, spacing: float = 2.0) -> float:
    """Radius [m] of a filled tube of ``length`` whose samples (spacing·r apart) number about ``particles``."""
    return math.sqrt(particles * (spacing * r) ** 3 / (math.pi * length))


def paper_branch_scene(n: int, particles: int, device: str) -> BenchScene:
    """The paper-sized scene: n³ cells of 2.5 mm, a branch of ~``particles`` SOLID particles, rain, every stage."""
    h = PAPER_H
    L = n * h
    # ~60 % of the particles in the branch, the rest rain: a time-lapse rain (×50 denser than 360 mm/h) that
    # falls through the box in ~20 steps keeps a few thousand drops in flight at 128³
    R = min(branch_radius_for(int(0.6 * particles), L), 0.2 * L)
    cx, cy = 0.5 * L, 0.45 * L
    capacity = int(1.5 * particles) + 2048
    top = L - 2 * h
    doc = {
        "title": "paper-sized branch scene",
        "simulation": {"device": device, "dt": 2.0e-3, "steps": 1, "substeps": 1, "seed": 0},
        "grid": {"shape": [n, n, n], "cell_size": h},
        "particles": {"capacity": capacity, "radius": PAPER_RADIUS},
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
    return BenchScene("paper_branch", f"paper-sized branch scene: {n}³ cells of {h * 1e3:g} mm, a branch of "
                                      f"radius {R * 1e3:.1f} mm (~{int(0.6 * particles)} SOLID particles), "
                                      f"360 mm/h rain ×{PAPER_TIME_LAPSE:g} time-lapse at −5 °C, every stage on, "
                                      "dt 2 ms", doc)


@dataclass
class BenchOptions:
    """What ``glaze bench`` runs; ``quick()`` gives the CPU-sized set."""

    device: str = "auto"
    scenes: tuple[str, ...] = ("paper_branch", "dam_break", "scale_particles", "scale_grid", "particle_order")
    n: int = 128  # grid of the named scenes
    paper_particles: int = 20_000
    particle_series: tuple[int, ...] = (20_000, 250_000, 1_000_000, 4_000_000)
    grid_series: tuple[int, ...] = (32, 64, 128, 256)
    grid_series_particles: int = 20_000
    warmup: int = 5
    steps: int = 20
    peer: bool = True
    peer_timeout_s: float = 300.0
    copy_mib: int = 256
    quick_mode: bool = False

    @classmethod
    def quick(cls, **kw) -> BenchOptions:
        base = dict(n=16, paper_particles=1000, particle_series=(500, 2000, 8000), grid_series=(8, 16, 24),
                    grid_series_particles=500, warmup=2, steps=3, copy_mib=32, quick_mode=True)
        base.update(kw)
        return cls(**base)


SCENE_GROUPS = ("paper_branch", "dam_break", "scale_particles", "scale_grid", "particle_order")


def build_scenes(opt: BenchOptions, device: str) -> list[BenchScene]:
    out: list[BenchScene] = []
    for name in opt.scenes:
        if name == "paper_branch":
            out.append(paper_branch_scene(opt.n, opt.paper_particles, device))
        elif name == "dam_break":
            out.append(dam_break_scene(opt.n, device))
        elif name == "scale_particles":
            for N in opt.particle_series:
                sc = cube_scene(opt.n, N, device, name=f"scale_particles_{N}", series="particles", value=N)
                out.append(sc)
        elif name == "particle_order":
            out.extend(particle_order_scenes(opt.n, device))
        elif name == "scale_grid":
            h = 1.0 / max(opt.grid_series)  # the cube's cells are the same in every box
            for m in opt.grid_series:
                out.append(cube_scene(m, opt.grid_series_particles, device, h=h, name=f"scale_grid_{m}",
                                      series="grid", value=m))
        else:
            raise ValueError(f"unknown bench scene {name!r}; available: {', '.join(SCENE_GROUPS)}")
    return out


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
    if depth > 4:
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
    with the ``top`` largest arrays named (``field:<name>`` or ``<stage key>:<attribute>``)."""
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
    for stage in sim.stages:
        for path, arr in named_warp_arrays(stage):
            add(f"{stage.key}:{path}", arr, False)
    named.sort(key=lambda t: -t[0])
    return {"allocated_bytes": part + grid, "field_bytes": fields_b, "scratch_bytes": scratch_b,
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


def run_scene(scene: BenchScene, warmup: int, steps: int, copy_bw: float | None) -> dict:
    """Time one scene (synchronised per stage, then plain) and measure its memory and particle bandwidth."""
    import warp as wp

    from glaze_core.runner import simulate

    tracker = _tracker()
    row: dict[str, Any] = {"scene": scene.name, "description": scene.description, "series": scene.series,
                           "series_value": scene.series_value}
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
            info["driver"] = wp.context.runtime.driver_version
            info["device_memory_bytes"] = int(device.total_memory)
            info["mempool_enabled"] = bool(wp.is_mempool_enabled(device))
        except Exception:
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
    result["targets"] = check_targets(rows)
    result["finished_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    if out_dir is not None:
        write_outputs(result, out_dir)
    return result


def check_targets(rows: list[dict]) -> list[dict]:
    """The issue's speed and memory targets (for one H100), each with the measured value from these rows."""
    ok = {r["scene"]: r for r in rows if "error" not in r}
    out = []

    def add(name, value, limit, unit, note):
        out.append({"target": name, "value": value, "limit": limit, "unit": unit,
                    "met": (value <= limit) if value is not None else None, "from": note})

    if "paper_branch" in ok:
        r = ok["paper_branch"]
        add("paper-sized scene, plain ms per step", r["ms_per_step_plain"], 0.5, "ms",
            f"paper_branch, {'x'.join(map(str, r['grid']))} cells, {r['particles']} particles")
    if "dam_break" in ok:
        r = ok["dam_break"]
        add("dam break, plain ms per substep", r["ms_per_step_plain"] / r["substeps_per_step"], 5.0, "ms",
            f"dam_break, {'x'.join(map(str, r['grid']))} cells, {r['particles']} particles")
        m = r["memory"]
        add("bytes per particle (allocated)", m["bytes_per_particle"], 100.0, "B", "dam_break")
        add("bytes per cell (allocated)", m["bytes_per_cell"], 64.0, "B", "dam_break")
        if m.get("tracked_peak_bytes") is not None:
            budget = 100.0 * r["capacity"] + 64.0 * r["cells"]
            add("tracked peak / (100 B·capacity + 64 B·cells)", m["tracked_peak_bytes"] / budget, 1.0, "", "dam_break")
    grid = sorted((r for r in ok.values() if r["series"] == "grid"), key=lambda r: r["cells"])
    pairs = [(a, b) for a in grid for b in grid if b["cells"] == 8 * a["cells"]]
    if pairs:
        a, b = pairs[-1]
        add("empty domain ×8 at the same liquid, added time", b["ms_per_step_plain"] / a["ms_per_step_plain"] - 1.0,
            0.10, "", f"{b['scene']} vs {a['scene']}")
    return out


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


def markdown(result: dict) -> str:
    load = result.get("load_average_1_5_15min")
    lines = [f"# glaze bench — {result['device']} ({result['device_name']})", "",
             f"Warp {result['warp']}, Python {result['python']}, {result['platform']}, {result.get('cpu_count')} CPUs"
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
            lines.append(f"| {t['target']} | {_fmt(t['value'], '.4g')} {t['unit']} | {t['limit']:g} {t['unit']} | "
                         f"{'yes' if t['met'] else 'no' if t['met'] is not None else '–'} | {t['from']} |")
        if result["device"] == "cpu":
            lines += ["", "On the CPU the speed targets are not expected to hold; they are the GPU's."]
    lines += ["", "## ms per substep of each stage (synchronised medians)", ""]
    for r in result["scenes"]:
        if "error" in r:
            continue
        lines.append(f"- **{r['scene']}**: " + ", ".join(f"{k} {v:.3f}" for k, v in r["stage_ms"].items()))
    lines += ["", "## particle-kernel bandwidth", "",
              "Compulsory particle-field bytes (live particles × bytes of each particle field the stage reads, plus "
              "each it writes) per synchronised stage median; a lower bound of the traffic (the grid side of the "
              "transfers is not counted).", "",
              "| scene | stage | MB per substep | ms | GB/s | of copy bandwidth |", "|---|---|---|---|---|---|"]
    for r in result["scenes"]:
        for k, b in r.get("particle_bandwidth", {}).items():
            lines.append(f"| {r['scene']} | {k} | {b['particle_bytes'] / 1e6:.3f} | {b['ms']:.3f} | "
                         f"{b['bandwidth_B_per_s'] / 1e9:.2f} | {_fmt(b['fraction_of_copy'], '.1%')} |")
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
    lines = [f"glaze bench on {result['device']} ({result['device_name']}), Warp {result['warp']}", head,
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
        lines.append(f"target: {t['target']}: {_fmt(t['value'], '.4g')} {t['unit']} (limit {t['limit']:g}) {met}")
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
        known = SCENE_GROUPS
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


def main(argv=None) -> int:
    """``python -m glaze_lab.bench``: the same as ``glaze bench`` without typer (for bare GPU machines)."""
    import argparse

    from glaze_core.errors import GlazeError

    ap = argparse.ArgumentParser(prog="python -m glaze_lab.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("glaze-bench"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--scenes", default=None)
    ap.add_argument("--sizes", default=None)
    ap.add_argument("--particles", default=None)
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=None)
    ap.add_argument("--no-peer", action="store_true")
    a = ap.parse_args(argv)
    try:
        cli_main(a.out, quick=a.quick, device=a.device, scenes=a.scenes, sizes=a.sizes, particles=a.particles, n=a.n,
                 steps=a.steps, warmup=a.warmup, peer=not a.no_peer,
                 command="python -m glaze_lab.bench " + " ".join(sys.argv[1:] if argv is None else argv))
    except GlazeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
