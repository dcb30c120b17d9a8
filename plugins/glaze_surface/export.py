"""``glaze mesh``, ``glaze export`` and ``glaze render`` over a run's saved snapshots."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from glaze_core.errors import GlazeError

from .meshing import Frame, SurfaceParams, load_meshed, particle_radius_of, run_paths, up_of
from .writers import combined, write_obj, write_ply_mesh, write_ply_particles

FORMATS = ("usd", "vtkhdf", "ply", "obj")


def parse_frames(text: str | None) -> list[int] | None:
    """``"0,1500,last"`` -> steps (``last`` is resolved by the caller), ``None`` = every frame."""
    if not text:
        return None
    out = []
    for tok in text.split(","):
        tok = tok.strip()
        if tok == "last":
            out.append(-1)
            continue
        try:
            out.append(int(tok))
        except ValueError:
            raise GlazeError(f"--frames: {tok!r} is not a step number (give e.g. 0,1500,last)") from None
    return out


def _resolve_last(run: Path, frames: list[int] | None) -> list[int] | None:
    if frames is None or -1 not in frames:
        return frames
    import h5py

    from .meshing import read_run

    read_run(run, [])  # checks the file
    with h5py.File(run, "r") as f:
        last = int(f["steps"][()][-1])
    return [last if s == -1 else s for s in frames]


def default_out(run: Path, suffix: str) -> Path:
    return run.with_name(run.stem + suffix)


def export_run(run: Path, to: str, out: Path | None = None, frames: list[int] | None = None, device: str = "cpu",
               log=print) -> Path:
    """Write a run's particles and surfaces in one format (``usd``, ``vtkhdf``, ``ply``, ``obj``)."""
    if to not in FORMATS:
        raise GlazeError(f"--to: unknown format {to!r}; choose one of {', '.join(FORMATS)}")
    config, fr = load_meshed(run, _resolve_last(run, frames), device=device, log=log)
    r = particle_radius_of(config)
    if to == "usd":
        from .usd import validation_errors, write_usd

        path = write_usd(out or default_out(run, ".usdc"), fr, r, up_of(config.get("pipeline")))
        errors = validation_errors(path)
        if errors:
            raise GlazeError(f"{path}: USD validation failed: " + "; ".join(errors))
        log(f"wrote {path} ({len(fr)} frames; USD validation: no errors)")
        return path
    if to == "vtkhdf":
        from .vtkhdf import write_vtkhdf

        path = write_vtkhdf(out or default_out(run, ".vtkhdf"), fr)
        log(f"wrote {path} ({len(fr)} time steps)")
        return path
    folder = out or default_out(run, f"_{to}")
    for f in fr:
        if to == "ply":
            V, F, P = combined(f.surfaces)
            write_ply_mesh(folder / f"surfaces_{f.step:06d}.ply", V, F, P)
            write_ply_particles(folder / f"particles_{f.step:06d}.ply", f)
        else:
            write_obj(folder / f"surfaces_{f.step:06d}.obj", f.surfaces, f"step {f.step}, t = {f.time} s")
    log(f"wrote {len(fr)} frames to {folder}/")
    return folder


MESH_HEADER = (f"{'step':>8}  {'surface':<8} {'triangles':>9}  {'V/particles':>11}  {'level set':>9}  {'pieces':>6}  "
               f"{'largest':>7}  {'|H| [1/mm]':>10}  {'A/V [1/mm]':>10}")
"""The columns ``glaze mesh`` prints, one row per surface and snapshot: the surface's volume against its
particles' (and the level set's, before smoothing), its connected pieces and the largest one's share of V,
the mean |mean curvature| and the area per volume."""


def mesh_row(step: int, name: str, s, q: dict) -> str:
    """One row of :data:`MESH_HEADER` for surface ``s`` (``q``: its ``quality.smoothness``)."""
    return (f"{step:>8}  {name:<8} {len(s.faces):>9}  {s.volume / s.target_volume:>11.4f}  "
            f"{s.level_set_volume / s.target_volume:>9.4f}  {q['components']:>6}  {q['largest_share']:>7.3f}  "
            f"{q['mean_abs_curvature'] * 1e-3:>10.3f}  {q['area_per_volume'] * 1e-3:>10.3f}")


def mesh_run(run: Path, device: str = "cpu", params: SurfaceParams | None = None, log=print) -> Path:
    """Mesh every snapshot of a run into its surface file; report each phase's volume against its mass
    and how smooth it is (``quality.smoothness``), as a table of short rows (:data:`MESH_HEADER`)."""
    from .quality import smoothness

    t0 = time.perf_counter()
    _, fr = load_meshed(run, None, params=params, device=device, remesh=True, log=None)
    log(MESH_HEADER)
    for f in fr:
        rows = [mesh_row(f.step, k, s, smoothness(s)) for k, s in f.surfaces.items() if s.particles]
        for row in rows or [f"{f.step:>8}  (no particles)"]:
            log(row)
    path = run_paths(run)[1]
    log(f"wrote {path} ({len(fr)} frames, {time.perf_counter() - t0:.2f} s)")
    return path


def render_run(run: Path, out: Path | None = None, frames: list[int] | None = None, width: int = 640,
               height: int = 400, spp: int = 64, gif: bool = True, device: str = "auto", variant: str | None = None,
               eye=None, target=None, log=print) -> list[Path]:
    """PNG per frame (and a GIF of them) of the run's surfaces; the camera is framed once on the last frame."""
    from .render import Camera, check_variant, choose_variant, frame_camera, render_frame, write_animation, write_png

    variant_given = variant is not None or bool(os.environ.get("GLAZE_MITSUBA_VARIANT"))

    config, fr = load_meshed(run, _resolve_last(run, frames), device=mesh_device(device), log=log)
    fr = [f for f in fr if any(len(s.faces) for s in f.surfaces.values())]
    if not fr:
        raise GlazeError(f"{run}: no frame has a surface to render")
    variant = check_variant(variant or choose_variant(device))
    log(f"Mitsuba variant {variant} ({'given' if variant_given else 'chosen for device ' + repr(device)})")
    lo, hi = _union_bounds(fr)
    if eye is not None:
        cam = Camera(np.asarray(eye, float), np.asarray(target, float) if target is not None else 0.5 * (lo + hi),
                     np.array([0.0, 1.0, 0.0]), 30.0)
    else:
        cam = frame_camera(lo, hi, width, height)
    folder = out or default_out(run, "_render")
    paths, images = [], []
    for f in fr:
        t0 = time.perf_counter()
        img = render_frame(f.surfaces, width=width, height=height, spp=spp, camera=cam, variant=variant)
        paths.append(write_png(folder / f"render_{f.step:06d}.png", img))
        images.append(img)
        log(f"rendered step {f.step} ({variant}, {width}×{height}, {spp} spp) in {time.perf_counter() - t0:.2f} s "
            f"-> {paths[-1]}")
    if gif and len(images) > 1:
        paths.append(write_animation(folder / "render.gif", images))
        log(f"wrote {paths[-1]}")
    return paths


def mesh_device(device: str) -> str:
    """The Warp device to mesh on for a ``--device`` of auto, cpu or cuda[:N]."""
    import warp as wp

    from glaze_core.devices import init

    init()  # Warp started by the core: without the no-driver line on a CPU-only machine
    if device == "cpu" or not wp.is_cuda_available():
        return "cpu"
    return "cuda:0" if device in ("auto", "cuda") else device


def _union_bounds(frames: list[Frame]):
    from .render import bounds

    b = [bounds(f.surfaces) for f in frames]
    return np.min([x[0] for x in b], axis=0), np.max([x[1] for x in b], axis=0)
