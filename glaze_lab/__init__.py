"""glaze_lab: the tools above the engine and its plugins — ``glaze bench``, ``glaze study``, ``glaze sweep``.

The core knows nothing of this package: it is a plugin (entry point ``lab``) that adds its
hook specs (``glaze_lab.hookspecs``: benchmark scenes, study problems, stability-matrix scenes)
through ``glaze_addhooks`` and its subcommands through ``glaze_commands``. It knows no plugin
either: every scene and problem it runs is one a plugin contributed through those hooks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from glaze_core import hookimpl


@hookimpl
def glaze_addhooks(pluginmanager) -> None:
    """Add the tools' hook specs (``glaze_bench_cases``, ``glaze_study_problems``, ``glaze_stability_scenes``)."""
    from . import hookspecs

    pluginmanager.add_hookspecs(hookspecs)


@hookimpl
def glaze_commands(app: typer.Typer) -> None:
    """Add ``bench``, ``study`` and ``sweep`` to the ``glaze`` command line."""
    from glaze_core.cli import user_errors

    @app.command()
    def bench(out: Path = typer.Option(Path("glaze-bench"), "--out", help="folder for bench.json and bench.md"),
              quick: bool = typer.Option(False, "--quick", help="tiny sizes: the whole set in seconds on a CPU"),
              device: str = typer.Option("auto", help="auto (CUDA when present), cpu, cuda:0"),
              scenes: Optional[str] = typer.Option(None, help="comma list of scene groups the plugins provide "
                                                              "(default: all; an unknown name lists them)"),
              sizes: Optional[str] = typer.Option(None, help="comma list of grid sizes n (n³ cells) of the grid series"),
              particles: Optional[str] = typer.Option(None, help="comma list of particle counts of the particle series"),
              n: Optional[int] = typer.Option(None, help="cells per axis of the named scenes (default 128, quick 16)"),
              steps: Optional[int] = typer.Option(None, help="timed steps per scene (median reported)"),
              warmup: Optional[int] = typer.Option(None, help="untimed steps first"),
              no_peer: bool = typer.Option(False, "--no-peer", help="do not time Warp's APIC fluid example")) -> None:
        """Time the benchmark scenes: ms per step and per stage, throughput, memory, bandwidth, a peer."""
        from . import bench as bench_mod

        with user_errors():
            bench_mod.cli_main(out, quick=quick, device=device, scenes=scenes, sizes=sizes, particles=particles, n=n,
                               steps=steps, warmup=warmup, peer=not no_peer, log=print)


    @app.command()
    def study(out: Path = typer.Option(Path("glaze-study"), "--out", help="folder for study/extremes JSON, Markdown, PNGs"),
              quick: bool = typer.Option(False, "--quick", help="tiny versions (a few minutes on a CPU)"),
              device: str = typer.Option("auto", help="auto (CUDA when present), cpu, cuda:0"),
              problems: Optional[str] = typer.Option(None, help="comma list of problems the plugins provide "
                                                                "(default: all; an unknown name lists them)"),
              extremes: bool = typer.Option(False, "--extremes", help="run the stability matrix instead of the sweeps"),
              isolate: Optional[bool] = typer.Option(None, "--isolate/--no-isolate",
                                                     help="run each matrix cell in its own process "
                                                          "(default: on, off with --quick)"),
              max_grid: Optional[int] = typer.Option(None, help="matrix: leave out cells of more cells per axis"),
              max_particles: Optional[int] = typer.Option(None, help="matrix: leave out cells of more particles"),
              resume: bool = typer.Option(False, "--resume", help="matrix: keep the cells an interrupted run saved"),
              workers: Optional[int] = typer.Option(None, help="run the problems (or matrix cells) in parallel on a "
                                                               "Dask LocalCluster of N workers (one per GPU)"),
              scheduler: Optional[str] = typer.Option(None, help="... or on the existing Dask cluster at this "
                                                                 "address (tcp://HOST:8786)")) -> None:
        """Sweep the speed/accuracy knobs on problems with known answers (or --extremes: the stability matrix)."""
        from . import study as study_mod

        with user_errors():
            study_mod.cli_main(out, quick=quick, device=device, problems=problems, extremes=extremes, isolate=isolate,
                               max_grid=max_grid, max_particles=max_particles, resume=resume, workers=workers,
                               scheduler=scheduler)

    @app.command()
    def sweep(sweep_file: Path = typer.Argument(..., help="sweep file (.toml/.json), see glaze_lab/sweep.py"),
              scheduler: Optional[str] = typer.Option(None, help="address of an existing Dask scheduler "
                                                                 "(tcp://HOST:8786); default: a LocalCluster"),
              workers: Optional[int] = typer.Option(None, help="LocalCluster workers, at least 1 (default: one per "
                                                               "GPU, else one per CPU core)"),
              steps: Optional[int] = typer.Option(None, help="override the sweep's steps (a quick look first)"),
              trials: Optional[int] = typer.Option(None, "--trials", metavar="N",
                                                   help="run only the first N trials"),
              sequential: bool = typer.Option(False, "--sequential",
                                              help="run the trials one after another, without Dask"),
              dry_run: bool = typer.Option(False, "--dry-run", help="validate every trial and print the count; "
                                                                    "run nothing, write nothing")) -> None:
        """Run a scene many times with parameters varied (product, zip, random) on Dask; table, plots, Pareto."""
        from . import sweep as sweep_mod

        with user_errors():
            if dry_run:
                _, planned, out = sweep_mod.prepare(sweep_file, steps, trials, workers)
                print(f"{sweep_file}: ok, {len(planned)} trials -> {out}")
                return
            rows = sweep_mod.run_sweep(sweep_file, scheduler=scheduler, workers=workers, sequential=sequential,
                                       steps=steps, limit=trials)
        if any(r["status"] != "ok" for r in rows):
            raise typer.Exit(1)
