"""glaze_surface: see the ice — surfaces from particles, exports, and physically based renders.

A plugin (entry point ``surface``) with an observer (``surface``: meshes every N steps of
a run and renders its last frame) and three subcommands added through ``glaze_commands``:

- ``glaze mesh RUN.h5``: one closed surface per phase (ice, liquid, solid) for every
  snapshot, anisotropic kernels (Yu & Turk 2013) + Warp's marching cubes (``reconstruct``),
  into ``RUN.surface.h5`` (``meshing``);
- ``glaze export RUN.h5 --to usd|vtkhdf|ply|obj`` (``usd``, ``vtkhdf``, ``writers``);
- ``glaze render RUN.h5``: PNG frames and a GIF with Mitsuba 3 (``render``), with ``--figure`` a panel
  figure of them (``figure``), with ``--movie`` an MP4 (``movie``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from glaze_core import hookimpl

from .observer import SurfaceObserver

FORCE_HELP = "replace files glaze did not write at the output paths (never the run's own files; docs/files.md)"


def _vec(text: Optional[str], what: str):
    if text is None:
        return None
    from glaze_core.errors import GlazeError

    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3:
        raise GlazeError(f"--{what}: give three numbers x,y,z in metres, not {text!r}")
    return v


@hookimpl
def glaze_observers():
    return [SurfaceObserver]


@hookimpl
def glaze_commands(app: typer.Typer) -> None:
    """Add ``mesh``, ``export`` and ``render`` to the ``glaze`` command line."""
    from glaze_core.cli import user_errors
    from glaze_core.devices import init as init_warp  # drops Warp's no-CUDA-driver line on a CPU machine

    @app.command()
    def mesh(run: Path = typer.Argument(..., help="a run's index file (e.g. glaze-out/default.h5)"),
             device: str = typer.Option("cpu", help="cpu, cuda, cuda:N, or auto"),
             compact: float = typer.Option(1.0, min=0.0, max=1.0, help="fill at which the ice on the branch counts "
                                                                       "as solid (0: not pressed onto the bark)"),
             smooth: int = typer.Option(10, min=0, max=1000, help="Taubin smoothing passes (0: none)"),
             force: bool = typer.Option(False, "--force", help=FORCE_HELP)) -> None:
        """Mesh every snapshot of a run: one closed surface per phase, into RUN.surface.h5."""
        from .export import mesh_device, mesh_run
        from .meshing import SurfaceParams

        init_warp()
        with user_errors():
            mesh_run(run, device=mesh_device(device), params=SurfaceParams(compact=compact, smooth=smooth),
                     force=force)

    @app.command()
    def export(run: Path = typer.Argument(..., help="a run's index file (e.g. glaze-out/default.h5)"),
               to: str = typer.Option(..., "--to", help="usd, vtkhdf, ply or obj"),
               out: Optional[Path] = typer.Option(None, "--out", help="file (usd, vtkhdf) or folder (ply, obj); "
                                                                      "default beside the run"),
               frames: Optional[str] = typer.Option(None, help="comma list of steps, 'last' allowed (default: all)"),
               device: str = typer.Option("cpu", help="where to mesh: cpu, cuda, cuda:N, or auto"),
               force: bool = typer.Option(False, "--force", help=FORCE_HELP)) -> None:
        """Write a run's particles and surfaces as USD, VTKHDF, PLY or OBJ."""
        from .export import export_run, mesh_device, parse_frames

        init_warp()
        with user_errors():
            export_run(run, to, out, parse_frames(frames), device=mesh_device(device), force=force)

    @app.command()
    def render(run: Path = typer.Argument(..., help="a run's index file (e.g. glaze-out/default.h5)"),
               frames: Optional[str] = typer.Option(None, help="comma list of steps, 'last' allowed; '' = all "
                                                               "(default: last; every snapshot with --movie)"),
               out: Optional[Path] = typer.Option(None, "--out", help="folder of the PNGs (default RUN_render/)"),
               width: int = typer.Option(640, min=16, max=8192), height: int = typer.Option(400, min=16, max=8192),
               spp: int = typer.Option(64, min=1, max=65536, help="samples per pixel"),
               gif: bool = typer.Option(True, "--gif/--no-gif", help="also an animated GIF of several frames"),
               device: str = typer.Option("auto", help="auto (CUDA variant on a GPU), cpu, cuda"),
               variant: Optional[str] = typer.Option(None, help="force a Mitsuba variant (e.g. scalar_rgb)"),
               eye: Optional[str] = typer.Option(None, help="camera position x,y,z [m] (default: framed "
                                                            "automatically)"),
               target: Optional[str] = typer.Option(None, help="camera target x,y,z [m]"),
               view: str = typer.Option("auto", help="camera preset: auto, paper (side-on, the paper's figures) "
                                                     "or end (along the branch)"),
               sky: str = typer.Option("overcast", help="overcast (CIE overcast sky and a weak sun) or sunsky "
                                                        "(Mitsuba's sun and clear sky)"),
               denoise: bool = typer.Option(True, "--denoise/--no-denoise", help="OptiX denoiser (CUDA variants)"),
               figure: bool = typer.Option(False, "--figure", help="also figure.png: the frames in a row with "
                                                                   "their times (the paper's Fig. 8)"),
               movie: bool = typer.Option(False, "--movie", help="also render.mp4 of the frames (every snapshot "
                                                                 "unless --frames is given)"),
               fps: float = typer.Option(4.0, min=0.1, max=120.0, help="frames a second of the movie and GIF"),
               force: bool = typer.Option(False, "--force", help=FORCE_HELP)) -> None:
        """Render a run's surfaces physically based (Mitsuba 3): clear ice on the branch, PNG per frame."""
        from .export import parse_frames, render_run

        if frames is None:
            frames = "" if movie else "last"
        init_warp()
        with user_errors():
            render_run(run, out, parse_frames(frames), width, height, spp, gif,
                       device, variant, _vec(eye, "eye"), _vec(target, "target"), sky=sky, view=view,
                       denoise=denoise, figure=figure, movie=movie, fps=fps, force=force)
