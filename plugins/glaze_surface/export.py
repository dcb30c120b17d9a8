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


def mesh_run(run: Path, device: str = "cpu", params: SurfaceParams | None = None, log=print) -> Path:
    """Mesh every snapshot of a run into its surface file; report each phase's volume against its mass
    and how smooth it is (``quality.smoothness``)."""
    from .quality import smoothness

    t0 = time.perf_counter()
    _, fr = load_meshed(run, None, params=params, device=device, remesh=True, log=None)
    for f in fr:
        parts = []
        for k, s in f.surfaces.items():
            if not s.particles:
                continue
            q = smoothness(s)
            parts.append(f"{k} {len(s.faces)} tris, V = {s.volume:.4g} m³ ({s.volume / s.target_volume:.4f} × the "
                         f"particles'; the level set before smoothing {s.level_set_volume / s.target_volume:.4f}), "
                         f"{q['components']} piece(s), largest {q['largest_share']:.3f} of V, "
                         f"mean |H| {q['mean_abs_curvature'] * 1e-3:.3f}/mm, A/V {q['area_per_volume'] * 1e-3:.3f}/mm")
        log(f"step {f.step}: " + ("; ".join(parts) or "no particles"))
    path = run_paths(run)[1]
    log(f"wrote {path} ({len(fr)} frames, {time.perf_counter() - t0:.2f} s)")
    return path


def render_run(run: Path, out: Path | None = None, frames: list[int] | None = None, width: int = 640,
               height: int = 400, spp: int = 64, gif: bool = True, device: str = "auto", variant: str | None = None,
               eye=None, target=None, log=print, *, sky: str = "overcast", view: str = "auto", denoise: bool = True,
               figure: bool = False, movie: bool = False, fps: float = 4.0) -> list[Path]:
    """PNG per frame (and a GIF, a panel figure, an MP4 of them) of the run's surfaces: one camera, one ground
    and one exposure for the whole sequence, framed on the union of the frames' boxes."""
    from .figure import time_label, time_lapse_of, write_figure
    from .movie import write_movie
    from .render import (VIEWS, Camera, check_sky, check_variant, choose_variant, denoiser_of, frame_camera, render_frame,
                         sky_exposure, write_animation, write_png)

    variant_given = variant is not None or bool(os.environ.get("GLAZE_MITSUBA_VARIANT"))
    if view not in VIEWS:  # the user's choices first, before any meshing
        raise GlazeError(f"--view: {view!r} is not one of {', '.join(VIEWS)}")
    variant = check_variant(variant or choose_variant(device))
    check_sky(sky, variant)

    config, fr = load_meshed(run, _resolve_last(run, frames), device=mesh_device(device), log=log)
    fr = [f for f in fr if any(len(s.faces) for s in f.surfaces.values())]
    if not fr:
        raise GlazeError(f"{run}: no frame has a surface to render")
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
    folder = out or default_out(run, "_render")
    k = time_lapse_of(config)
    paths, images, labels = [], [], []
    for f in fr:
        t0 = time.perf_counter()
        img = render_frame(f.surfaces, width=width, height=height, spp=spp, camera=cam, variant=variant, sky=sky,
                           exposure=exposure, denoise=denoise, floor=floor)
        paths.append(write_png(folder / f"render_{f.step:06d}.png", img))
        images.append(img)
        labels.append(time_label(f.step, f.time, k))
        log(f"rendered step {f.step} ({variant}, {width}×{height}, {spp} spp) in {time.perf_counter() - t0:.2f} s "
            f"-> {paths[-1]}")
    if gif and len(images) > 1:
        paths.append(write_animation(folder / "render.gif", images, fps=fps))
        log(f"wrote {paths[-1]}")
    if figure:
        paths.append(write_figure(folder / "figure.png", images, labels, title=str(config.get("title") or "")))
        log(f"wrote {paths[-1]} ({len(images)} panels)")
    if movie:
        paths.append(write_movie(folder / "render.mp4", images, labels, fps=fps))
        log(f"wrote {paths[-1]} ({len(images)} frames at {fps:g} fps)")
    return paths


def mesh_device(device: str) -> str:
    """The Warp device to mesh on for a ``--device`` of auto, cpu or cuda[:N]."""
    import warp as wp

    if device == "cpu" or not wp.is_cuda_available():
        return "cpu"
    return "cuda:0" if device in ("auto", "cuda") else device


def _union_bounds(frames: list[Frame]):
    from .render import bounds

    b = [bounds(f.surfaces) for f in frames]
    return np.min([x[0] for x in b], axis=0), np.max([x[1] for x in b], axis=0)
