"""``glaze mesh``, ``glaze export`` and ``glaze render`` over a run's saved snapshots."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from glaze_core.errors import GlazeError
from glaze_core.safe_files import check_folder, check_replace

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
    from glaze_core.output import read_snapshots

    _, snaps = read_snapshots(run)
    if not snaps:
        raise GlazeError(f"{str(run)!r}: the run has no snapshot (0 steps saved); nothing to export or render")
    return [snaps[-1].step if s == -1 else s for s in frames]


def default_out(run: Path, suffix: str) -> Path:
    return run.with_name(run.stem + suffix)


def _inputs(run: Path) -> tuple[Path, ...]:
    """What an export or render reads, and so never replaces: the run's index and its surface file."""
    return (run, run_paths(run)[1])


def export_run(run: Path, to: str, out: Path | None = None, frames: list[int] | None = None, device: str = "cpu",
               log=print, force: bool = False) -> Path:
    """Write a run's particles and surfaces in one format (``usd``, ``vtkhdf``, ``ply``, ``obj``), by glaze's
    file rule (``glaze_core.safe_files``): the target is checked before anything is meshed, each file
    replaces the earlier one only once complete, and a file glaze did not write is replaced only with
    ``force``; the run's own files never. The run's surface file is not written (``glaze mesh`` does)."""
    if to not in FORMATS:
        raise GlazeError(f"--to: unknown format {to!r}; choose one of {', '.join(FORMATS)}")
    rule = {"owner": str(run), "force": force, "protect": _inputs(run)}
    if to in ("usd", "vtkhdf"):
        target = out or default_out(run, ".usdc" if to == "usd" else ".vtkhdf")
        check_replace(target, to, **rule)
    else:
        target = check_folder(out or default_out(run, f"_{to}"), f"--out folder of the {to} files")
    config, fr = load_meshed(run, _resolve_last(run, frames), device=device, log=log)
    r = particle_radius_of(config)
    if to == "usd":
        from .usd import write_usd

        write_usd(target, fr, r, up_of(config.get("pipeline")), **rule)
        log(f"wrote {target} ({len(fr)} frames; USD validation: no errors)")
        return target
    if to == "vtkhdf":
        from .vtkhdf import write_vtkhdf

        write_vtkhdf(target, fr, **rule)
        log(f"wrote {target} ({len(fr)} time steps)")
        return target
    names = [f"{kind}_{f.step:06d}.{to}" for f in fr for kind in (("surfaces", "particles") if to == "ply"
                                                                   else ("surfaces",))]
    for name in names:  # every file checked before the first is written
        check_replace(target / name, to, **rule)
    for f in fr:
        if to == "ply":
            V, F, P = combined(f.surfaces)
            write_ply_mesh(target / f"surfaces_{f.step:06d}.ply", V, F, P, **rule)
            write_ply_particles(target / f"particles_{f.step:06d}.ply", f, **rule)
        else:
            write_obj(target / f"surfaces_{f.step:06d}.obj", f.surfaces, f"step {f.step}, t = {f.time} s", **rule)
    log(f"wrote {len(fr)} frames to {target}/")
    return target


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


def mesh_run(run: Path, device: str = "cpu", params: SurfaceParams | None = None, log=print,
             force: bool = False) -> Path:
    """Mesh every snapshot of a run into its surface file (``force``: even over a file glaze did not write
    there); report each phase's volume against its mass and how smooth it is (``quality.smoothness``), as a
    table of short rows (:data:`MESH_HEADER`)."""
    from .quality import smoothness

    t0 = time.perf_counter()
    _, fr = load_meshed(run, None, params=params, device=device, remesh=True, log=None, write=True, force=force)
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
               eye=None, target=None, log=print, *, sky: str = "overcast", view: str = "auto", denoise: bool = True,
               figure: bool = False, movie: bool = False, fps: float = 4.0, force: bool = False) -> list[Path]:
    """PNG per frame (and a GIF, a panel figure, an MP4 of them) of the run's surfaces: one camera, one ground
    and one exposure for the whole sequence, framed on the union of the frames' boxes.
    Files by glaze's file rule, like :func:`export_run`."""
    from .figure import time_label, time_lapse_of, write_figure
    from .movie import write_movie
    from .render import (VIEWS, Camera, check_sky, check_variant, choose_variant, denoiser_of, frame_camera, render_frame,
                         sky_exposure, write_animation, write_png)

    variant_given = variant is not None or bool(os.environ.get("GLAZE_MITSUBA_VARIANT"))
    if view not in VIEWS:  # the user's choices first, before any meshing
        raise GlazeError(f"--view: {view!r} is not one of {', '.join(VIEWS)}")
    variant = check_variant(variant or choose_variant(device))
    check_sky(sky, variant)
    folder = check_folder(out or default_out(run, "_render"), "--out folder of the renders")
    rule = {"owner": str(run), "force": force, "protect": _inputs(run)}
    config, fr = load_meshed(run, _resolve_last(run, frames), device=mesh_device(device), log=log)
    fr = [f for f in fr if any(len(s.faces) for s in f.surfaces.values())]
    if not fr:
        raise GlazeError(f"{run}: no frame has a surface to render")
    names = [f"render_{f.step:06d}.png" for f in fr] + (["render.gif"] if gif and len(fr) > 1 else [])
    kinds = {"gif": "gif", "mp4": "mp4"}
    for name in names + (["figure.png"] if figure else []) + (["render.mp4"] if movie else []):
        check_replace(folder / name, kinds.get(name.rsplit(".", 1)[1], "png"), **rule)
    log(f"Mitsuba variant {variant} ({'given' if variant_given else 'chosen for device ' + repr(device)}); "
        + (f"denoiser: {denoiser_of(variant)}" if denoise and denoiser_of(variant) else
           "denoiser: none" + ("" if not denoise else f" (the {variant} variant has none: OptiX is CUDA only)")))
    lo, hi = _union_bounds(fr)
    if eye is not None:
        cam = Camera(np.asarray(eye, float), np.asarray(target, float) if target is not None else 0.5 * (lo + hi),
                     np.array([0.0, 1.0, 0.0]), 30.0)
    else:
        cam = frame_camera(lo, hi, width, height, view=view)
    floor = float(lo[1] - max(hi[1] - lo[1], 0.25 * float(np.max(hi - lo))))  # one ground for the sequence
    exposure = sky_exposure(sky, variant)
    k = time_lapse_of(config)
    paths, images, labels = [], [], []
    for f in fr:
        t0 = time.perf_counter()
        img = render_frame(f.surfaces, width=width, height=height, spp=spp, camera=cam, variant=variant, sky=sky,
                           exposure=exposure, denoise=denoise, floor=floor)
        paths.append(write_png(folder / f"render_{f.step:06d}.png", img, **rule))
        images.append(img)
        labels.append(time_label(f.step, f.time, k))
        log(f"rendered step {f.step} ({variant}, {width}×{height}, {spp} spp) in {time.perf_counter() - t0:.2f} s "
            f"-> {paths[-1]}")
    if gif and len(images) > 1:
        paths.append(write_animation(folder / "render.gif", images, fps=fps, **rule))
        log(f"wrote {paths[-1]}")
    if figure:
        paths.append(write_figure(folder / "figure.png", images, labels, title=str(config.get("title") or ""), **rule))
        log(f"wrote {paths[-1]} ({len(images)} panels)")
    if movie:
        paths.append(write_movie(folder / "render.mp4", images, labels, fps=fps, **rule))
        log(f"wrote {paths[-1]} ({len(images)} frames at {fps:g} fps)")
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
