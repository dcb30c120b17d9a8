"""The ``glaze`` command line: run, validate, schema, plugins (plugins add more: ``glaze_commands``).

User errors (bad config, unknown plugin, failing plugin import, an output path that
cannot be written) print one message per problem, naming the file and field or the
plugin, and exit with status 2; nothing is written in that case. A run that starts and
then fails (a stage raises, a NaN) names the stage and exits with status 3, keeping the
snapshots written so far. Every user string is printed as plain text: rich markup in
it is not interpreted and control characters are shown escaped.
"""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from .config import parse_document, read_document
from .errors import GlazeError, visible
from .interrupts import INTERRUPTED, Interrupted, finish, install
from .pipeline import plan
from .plugins import default_registry

app = typer.Typer(add_completion=False, no_args_is_help=False,
                  help="Glaze-ice simulator: run, validate, scenes, schema, plugins (plugins add more commands).")
err = Console(stderr=True, highlight=False)
out = Console(highlight=False, width=None if sys.stdout.isatty() else 160)  # pipes get full-width tables


def plain(value) -> Text:
    """A user-supplied value as inert text: no markup, control characters escaped."""
    return Text(visible(str(value)))


def report(exc: GlazeError) -> None:
    """Print an error, one ``error:`` line per problem, as plain text (messages are data)."""
    for line in str(exc).split("\n"):  # ConfigError's lines; each problem's own text is escaped
        err.print(Text.assemble(("error", "bold red"), ": ", visible(line)), soft_wrap=True)


@contextmanager
def user_errors():
    try:
        yield
    except GlazeError as exc:
        report(exc)
        raise typer.Exit(exc.exit_code) from None


def _plan(scene: Optional[str], overrides: dict, skip_observers=(), force: bool = False, refine: int = 1):
    from .refine import refine_document
    from .runner import resolve_scene_path
    from .safe_files import name_problem

    output = overrides.get(("output", "path"))
    if output is not None and (why := name_problem(output)) is not None:  # before it meets JSON
        raise GlazeError(f"--output: {why}")
    reg = default_registry()
    path = resolve_scene_path(scene, reg)
    doc = read_document(path)
    if skip_observers and isinstance(doc.get("observers"), list):
        doc["observers"] = [o for o in doc["observers"] if not (isinstance(o, dict) and o.get("name") in skip_observers)]
    doc = refine_document(doc, refine, reg)  # before the overrides: an --output given is kept as given
    for (section, key), value in overrides.items():
        if value is not None:
            doc.setdefault(section, {})
            if isinstance(doc[section], dict):  # else validation names the section
                doc[section][key] = value
    cfg = parse_document(doc, str(path))
    return plan(cfg, reg, source=str(path), force=force)


@app.command()
def run(scene: Optional[str] = typer.Argument(None, help="shipped scene name (glaze scenes) or scene file "
                                                          "(.toml/.json); default: the shipped 'default'"),
        steps: Optional[int] = typer.Option(None, help="override simulation.steps"),
        device: Optional[str] = typer.Option(None, help="override simulation.device (auto, cpu, cuda:0)"),
        output: Optional[str] = typer.Option(None, help="override output.path (.h5); its folder holds the "
                                                                "whole run"),
        timing: bool = typer.Option(False, "--timing", help="time every stage (device-synchronised)"),
        skip: list[str] = typer.Option([], "--skip-observer",
                                       help="leave out the scene's observers of this name (repeatable; e.g. "
                                            "surface: no meshes, no rendered still)"),
        as_json: bool = typer.Option(False, "--json", help="print the run summary as JSON"),
        resume: Optional[str] = typer.Option(None, "--resume", metavar="OUT",
                                             help="continue the run with output index OUT (or checkpoint folder or "
                                                  "file OUT) from its newest checkpoint (verified by its SHA-256)"),
        checkpoint_every: Optional[int] = typer.Option(None, "--checkpoint-every", metavar="N",
                                                       help="write a checkpoint every N steps (checkpoint.every)"),
        force: bool = typer.Option(False, "--force", help="replace files glaze did not write at the run's paths "
                                                          "(docs/files.md)"),
        fallback: bool = typer.Option(False, "--fallback",
                                      help="with --resume: if the newest checkpoint is damaged, resume from the "
                                           "newest intact older one"),
        refine: int = typer.Option(1, "--refine", metavar="K",
                                   help="K times finer cells and particles per axis, same box, rain and dt "
                                        "(1 to 8; glaze_core.refine)")
        ) -> None:
    """Run a scene and write its output (or resume it from a checkpoint)."""
    from .runner import resume as resume_run
    from .runner import simulation_from_plan

    if resume and output is None and resume.endswith(".h5") and not Path(resume).name.startswith("ckpt_"):
        output = resume  # --resume OUT: the run's output index
    with user_errors():
        p = _plan(scene, {("simulation", "steps"): steps, ("simulation", "device"): device,
                          ("simulation", "timing"): True if timing else None,
                          ("output", "path"): output, ("checkpoint", "every"): checkpoint_every},
                  skip_observers=skip, force=force, refine=refine)
        if fallback and not resume:
            raise GlazeError("--fallback: only with --resume (resume from an older checkpoint)")
        sim = (resume_run(p, resume, fallback=fallback, log=lambda line: err.print(Text(f"warning: {visible(line)}"), soft_wrap=True))
               if resume else simulation_from_plan(p))
        try:
            summary = sim.run()
        except Interrupted:
            err.print(Text(f"interrupted at step {sim.step_index}; the snapshots written so far are kept"))
            raise typer.Exit(INTERRUPTED) from None
    if as_json:
        out.print_json(json.dumps(summary, default=str))
        return
    table = Table(title=plain(f"glaze run: {p.source}"), show_header=False)
    for k, v in summary.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                table.add_row(plain(f"{k}.{kk}"), plain(f"{vv:.4g}" if isinstance(vv, float) else vv))
        else:
            table.add_row(plain(k), plain(f"{v:.6g}" if isinstance(v, float) else v))
    out.print(table)


@app.command()
def validate(scene: str = typer.Argument(..., help="scene file to check")) -> None:
    """Check a scene file against the installed plugins without running it."""
    with user_errors():
        p = _plan(scene, {})
    out.print(plain(f"{p.source}: ok — builder {p.builder.name!r}, {len(p.stages)} stage{'s' if len(p.stages) != 1 else ''} "
                    f"({', '.join(s.key for s in p.stages)}), fields: {', '.join(p.fields)}"), soft_wrap=True)


def scene_grid(doc: dict) -> str:
    """``48×44×1 (2-D)``: a scene's cells, and 2-D where one axis is a single cell thick."""
    shape = list(doc.get("grid", {}).get("shape", []))
    if len(shape) != 3:
        return ""
    return f"{'×'.join(map(str, shape))} ({'2-D' if 1 in shape else '3-D'})"


@app.command()
def scenes() -> None:
    """List the shipped scenes (glaze run NAME runs one): name, grid (2-D or 3-D), title and file."""
    with user_errors():
        reg = default_registry()
        rows = []
        for name, path in sorted(reg.scenes.items()):
            try:
                doc = read_document(path)
                title, grid = doc.get("title", ""), scene_grid(doc)
            except GlazeError as exc:
                title, grid = f"(unreadable: {exc})", ""
            rows.append((name, grid, title, path))
    table = Table(title="glaze scenes")
    for col in ("scene", "grid", "title", "file"):
        table.add_column(col)
    for row in rows:
        table.add_row(*(plain(x) for x in row))
    out.print(table)


@app.command()
def schema(out_dir: Path = typer.Option(Path("schemas"), "--out", help="folder to write the schemas to"),
           check: bool = typer.Option(False, "--check", help="exit 1 if the files there are stale"),
           force: bool = typer.Option(False, "--force", help="replace files there that glaze did not write")) -> None:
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
    with user_errors():
        written = schema_mod.write(reg, out_dir, force=force)
    for path in written:
        out.print(plain(f"wrote {path}"))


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
        table.add_row(plain(name), plain(info.distribution), plain(info.version),
                      Text("\n").join(plain(x) for x in provides) if provides else Text("-"))
    out.print(table)
    out.print(stage_fields_table(reg))


def stage_fields_table(reg) -> Table:
    """Each stage's declared reads and writes, with unit, location and dtype (an instance may add some
    from its parameters, e.g. ``particle_mass`` with ``mass = "field"``)."""
    import warp as wp

    def fmt(names):
        rows = []
        for n in names:
            f = reg.fields.get(n)
            rows.append(f"{n} [{f.unit}] {f.location} {wp.types.type_repr(f.dtype)}" if f else f"{n} (undeclared)")
        return escape("\n".join(rows)) or "-"  # "[m]" is a unit, not rich markup

    table = Table(title="fields each stage reads and writes (unit, location, dtype)")
    for col in ("stage", "reads", "writes"):
        table.add_column(col)
    for (slot, name), cls in sorted(reg.stages.items()):
        table.add_row(f"{slot}/{name}", fmt(cls.reads), fmt(cls.writes))
    return table


def add_plugin_commands(registry=None) -> None:
    """Let every plugin add its subcommands (``glaze_commands`` hook), once per process."""
    if getattr(app, "_glaze_plugin_commands", False):
        return
    reg = registry or default_registry()
    reg.pm.hook.glaze_commands(app=app)
    app._glaze_plugin_commands = True


def main() -> None:
    """The ``glaze`` command. Every way out goes through ``interrupts.finish``: HDF5 files closed,
    Warp waited for, then the exit status (130 after Ctrl-C, with one line)."""
    install()
    code = 0
    try:
        add_plugin_commands()
        app()
    except SystemExit as exc:  # how typer ends every command
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except GlazeError as exc:  # raised outside a command (registry load in a callback)
        report(exc)
        code = exc.exit_code
    except Interrupted:
        err.print("interrupted")
        code = INTERRUPTED
    finish(code)


if __name__ == "__main__":
    main()
