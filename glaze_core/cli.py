"""The ``glaze`` command line: run, validate, schema, plugins (plugins add more: ``glaze_commands``).

User errors (bad config, unknown plugin, failing plugin import) print one message per
problem, naming the file and field or the plugin, and exit with status 2; nothing is
written in that case.
"""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from .config import parse_document, read_document
from .errors import GlazeError
from .pipeline import plan
from .plugins import default_registry

app = typer.Typer(add_completion=False, no_args_is_help=False, help=__doc__.splitlines()[0])
err = Console(stderr=True, highlight=False)
out = Console(highlight=False, width=None if sys.stdout.isatty() else 160)  # pipes get full-width tables


@contextmanager
def user_errors():
    try:
        yield
    except GlazeError as exc:
        err.print(f"[bold red]error[/]: {exc}", markup=True, soft_wrap=True)
        raise typer.Exit(2) from None


def _plan(scene: Optional[str], overrides: dict, skip_observers=()):
    from .runner import resolve_scene_path

    reg = default_registry()
    path = resolve_scene_path(scene, reg)
    doc = read_document(path)
    if skip_observers and isinstance(doc.get("observers"), list):
        doc["observers"] = [o for o in doc["observers"] if not (isinstance(o, dict) and o.get("name") in skip_observers)]
    for (section, key), value in overrides.items():
        if value is not None:
            doc.setdefault(section, {})
            if isinstance(doc[section], dict):
                doc[section][key] = value
    cfg = parse_document(doc, str(path))
    return plan(cfg, reg, source=str(path))


@app.command()
def run(scene: Optional[str] = typer.Argument(None, help="scene file (.toml/.json) or shipped scene name; "
                                                          "default: the built-in default scene"),
        steps: Optional[int] = typer.Option(None, help="override simulation.steps"),
        device: Optional[str] = typer.Option(None, help="override simulation.device (auto, cpu, cuda:0)"),
        output: Optional[str] = typer.Option(None, help="override output.path"),
        timing: bool = typer.Option(False, "--timing", help="time every stage (device-synchronised)"),
        skip: list[str] = typer.Option([], "--skip-observer",
                                       help="leave out the scene's observers of this name (repeatable; e.g. "
                                            "surface: no meshes, no rendered still)"),
        as_json: bool = typer.Option(False, "--json", help="print the run summary as JSON")) -> None:
    """Run a scene and write its output."""
    from .runner import simulation_from_plan

    with user_errors():
        p = _plan(scene, {("simulation", "steps"): steps, ("simulation", "device"): device,
                          ("simulation", "timing"): True if timing else None,
                          ("output", "path"): output}, skip_observers=skip)
        sim = simulation_from_plan(p)
        summary = sim.run()
    if as_json:
        out.print_json(json.dumps(summary, default=str))
        return
    table = Table(title=f"glaze run: {p.source}", show_header=False)
    for k, v in summary.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                table.add_row(f"{k}.{kk}", f"{vv:.4g}" if isinstance(vv, float) else str(vv))
        else:
            table.add_row(k, f"{v:.6g}" if isinstance(v, float) else str(v))
    out.print(table)


@app.command()
def validate(scene: str = typer.Argument(..., help="scene file to check")) -> None:
    """Check a scene file against the installed plugins without running it."""
    with user_errors():
        p = _plan(scene, {})
    out.print(f"{p.source}: ok — builder {p.builder.name!r}, {len(p.stages)} stages "
              f"({', '.join(s.key for s in p.stages)}), fields: {', '.join(p.fields)}")


@app.command()
def schema(out_dir: Path = typer.Option(Path("schemas"), "--out", help="folder to write the schemas to"),
           check: bool = typer.Option(False, "--check", help="exit 1 if the files there are stale")) -> None:
    """Write (or check) the JSON Schemas of the config files."""
    from . import schema as schema_mod

    with user_errors():
        reg = default_registry()
        files = schema_mod.render(reg)
    if check:
        stale = [n for n, text in files.items() if not (out_dir / n).is_file() or (out_dir / n).read_text() != text]
        if stale:
            err.print(f"stale schemas in {out_dir}: {', '.join(stale)} (run `glaze schema`)")
            raise typer.Exit(1)
        out.print(f"schemas in {out_dir} are up to date")
        return
    for path in schema_mod.write(reg, out_dir):
        out.print(f"wrote {path}")


@app.command()
def plugins() -> None:
    """List every plugin, its distribution and version, and what it provides."""
    with user_errors():
        reg = default_registry()
    table = Table(title="glaze plugins")
    for col in ("plugin", "distribution", "version", "provides"):
        table.add_column(col)
    for name, info in sorted(reg.plugins.items()):
        provides = [*(f"stage {s}" for s in info.stages), *(f"builder {b}" for b in info.builders),
                    *(f"observer {o}" for o in info.observers), *(f"scene {s}" for s in info.scenes)]
        table.add_row(name, info.distribution, info.version, "\n".join(provides) or "-")
    out.print(table)


def add_plugin_commands(registry=None) -> None:
    """Let every plugin add its subcommands (``glaze_commands`` hook), once per process."""
    if getattr(app, "_glaze_plugin_commands", False):
        return
    reg = registry or default_registry()
    reg.pm.hook.glaze_commands(app=app)
    app._glaze_plugin_commands = True


def main() -> None:
    try:
        add_plugin_commands()
        app()
    except GlazeError as exc:  # raised outside a command (registry load in a callback)
        err.print(f"error: {exc}")
        sys.exit(2)


if __name__ == "__main__":
    main()
