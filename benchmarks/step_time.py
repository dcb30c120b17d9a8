"""Time per step of whole shipped scenes as plain runs, every step of them, on one device.

    python3 benchmarks/step_time.py --device cuda:0 --out results/step_time       # default + particle-only
    python3 benchmarks/step_time.py default examples/branch/branch3d_particles.toml --device cpu --steps 300

A *plain run* is what ``glaze run`` does per step: no stage timing, a CUDA graph on CUDA (eager on the CPU),
the scene's own grid, particles and pipeline. The bench's ``default_scene`` row times a 20-step window
near the start; a rain scene grows as it runs, so this script times the whole run instead (all
``simulation.steps`` steps, or ``--steps``): the first step alone (it compiles and captures), then the
rest back to back with one synchronisation at the end (their mean is the time per step), and a synchronised
sample every ``--sample-every`` steps (median, and how it grows with the particle count). Observers
(snapshots, previews, the render) and the finite checks are not run; ``glaze run``'s ``wall_s`` includes
them. Writes ``step_time.json`` and ``step_time.md`` under ``--out`` and prints the table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_SCENES = ("default", "examples/branch/branch3d_particles.toml")


def time_scene(scene: str, device: str, steps: int | None, sample_every: int) -> dict:
    """One scene's plain run on ``device``: first-step, mean and sampled per-step wall times [ms]."""
    import tomllib

    import warp as wp

    from glaze_core.runner import resolve_scene_path, simulate

    path = resolve_scene_path(scene)
    doc = tomllib.loads(path.read_text())
    doc["simulation"].update(device=device, timing=False)
    if steps is not None:
        doc["simulation"]["steps"] = steps
    total = int(doc["simulation"].get("steps", 1))
    t0 = time.perf_counter()
    sim = simulate(doc, base_dir=path.parent)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.step()
    wp.synchronize_device(sim.device)
    first_s = time.perf_counter() - t0
    samples, particles = [], []
    t_rest = time.perf_counter()
    for k in range(2, total + 1):
        if k % sample_every == 0:
            wp.synchronize_device(sim.device)
            t0 = time.perf_counter()
            sim.step()
            wp.synchronize_device(sim.device)
            samples.append(time.perf_counter() - t0)
            particles.append(int(sim.state.particle_count.numpy()[0]))  # live particles [1]
        else:
            sim.step()
    wp.synchronize_device(sim.device)
    rest_s = time.perf_counter() - t_rest
    return {"scene": scene, "file": str(path), "title": doc.get("title", ""), "device": str(sim.device),
            "device_name": sim.device.name, "plain_mode": "cuda_graph" if sim._use_graph else "eager",
            "steps": total, "substeps_per_step": int(sim.substeps), "build_s": build_s,
            "first_step_s": first_s, "ms_per_step_mean": 1e3 * rest_s / max(total - 1, 1),
            "ms_per_step_sampled_median": 1e3 * statistics.median(samples) if samples else None,
            "ms_per_step_sampled_last": 1e3 * samples[-1] if samples else None,
            "particles_sampled_last": particles[-1] if particles else None,
            "samples_ms": [1e3 * s for s in samples], "samples_particles": particles}


def table(rows: list[dict]) -> str:
    """The Markdown table of the rows."""
    out = ["| scene | device | mode | steps | ms/step (mean of steps 2..N) | sampled median | last sample "
           "(particles) | first step [s] |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        med, last = r["ms_per_step_sampled_median"], r["ms_per_step_sampled_last"]
        med_s = "" if med is None else f"{med:.3f}"
        last_s = "" if last is None else f"{last:.3f} ({r['particles_sampled_last']})"
        out.append(f"| {r['scene']} | {r['device']} {r['device_name']} | {r['plain_mode']} | {r['steps']} | "
                   f"{r['ms_per_step_mean']:.3f} | {med_s} | {last_s} | {r['first_step_s']:.1f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    import warp as wp

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=list(DEFAULT_SCENES), help="shipped scene names or scene files")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=None, help="override simulation.steps")
    ap.add_argument("--sample-every", type=int, default=100, help="a synchronised sample every N steps")
    ap.add_argument("--out", type=Path, default=Path("results/step_time"))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    command = "python3 benchmarks/step_time.py " + " ".join(sys.argv[1:] if argv is None else argv)
    rows = []
    for scene in a.scenes:
        rows.append(time_scene(scene, a.device, a.steps, a.sample_every))
        result = {"command": command, "warp": wp.config.version, "rows": rows}
        (a.out / "step_time.json").write_text(json.dumps(result, indent=1))  # after every scene
        (a.out / "step_time.md").write_text(f"`{command}` (Warp {wp.config.version})\n\n{table(rows)}\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
