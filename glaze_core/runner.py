"""From a scene file (or document) to a finished run: the code behind ``glaze run``."""

from __future__ import annotations

from dataclasses import replace
import difflib
from importlib import metadata
from pathlib import Path

from .checkpoint import CheckpointError, CheckpointWriter, locate, restore, saved_settings
from .errors import GlazeError
from .config import CheckpointConfig, SceneConfig, load_config, parse_document
from .output import HDF5Writer, HDF5WriterParams
from .pipeline import Plan, plan
from .plugins import BUILTIN_DISTRIBUTION, Registry, default_registry
from .scheduler import Simulation


def glaze_version() -> str:
    try:
        return metadata.version(BUILTIN_DISTRIBUTION)
    except metadata.PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
        return "0+unknown"


def resolve_scene_path(name_or_path: str | None, registry: Registry | None = None) -> Path:
    """The name of a scene a plugin ships (``None`` = ``default``), else a file path.

    A shipped name wins over a file of the same name in the working folder; a local file
    is used only when given as a path (``./default``, or any name with a folder or a
    ``.toml``/``.json`` suffix). ``~`` is expanded.
    """
    reg = registry or default_registry()
    if name_or_path is None:
        name_or_path = "default"
    if name_or_path in reg.scenes:
        return Path(reg.scenes[name_or_path])
    path = Path(name_or_path).expanduser()
    if not path.exists() and not path.suffix and len(path.parts) == 1:  # meant a shipped name: say which
        close = difflib.get_close_matches(name_or_path, sorted(reg.scenes), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise GlazeError(f"no shipped scene {name_or_path!r} and no such file: {hint}"
                         f"shipped scenes: {', '.join(sorted(reg.scenes))} (glaze scenes lists them)")
    return path  # missing: read_document reports "no such file" naming it


def plan_file(path: str | Path, registry: Registry | None = None) -> Plan:
    """Load, validate and assemble (without allocating) a scene file."""
    cfg = load_config(path)
    return plan(cfg, registry, source=str(path))


def simulation_from_plan(p: Plan) -> Simulation:
    """Allocate the plan's state and attach the HDF5 writer its ``[output]`` asks for."""
    extra = []
    out = p.output_path()
    if out is not None:
        wparams = HDF5WriterParams(path=str(out), every=p.config.output.every, fields=p.config.output.fields,
                                   keep_last=p.config.output.keep_last)
        extra.append(HDF5Writer(wparams, p.config.model_dump_json(), glaze_version()))
    ck = p.config.checkpoint
    if ck is not None:  # last: a checkpoint holds the other observers' state after the same step
        extra.append(CheckpointWriter(ck.every, ck.keep, p.checkpoint_folder(), p.config.model_dump_json(),
                                      glaze_version()))
    return Simulation(p, extra_observers=extra)


def resume(p: Plan, resume_from: str | Path, fallback: bool = False, log=None) -> Simulation:
    """A simulation of plan ``p`` restored from the newest intact checkpoint at ``resume_from``.

    A damaged newest checkpoint is refused unless ``fallback`` (then ``log`` gets one line
    per checkpoint passed over); so is a resume whose run folder lost snapshots its index
    lists (:class:`CheckpointError`, exit 2)."""
    path, notes = locate(resume_from, p.checkpoint_folder(), glaze_version(), fallback=fallback)
    for note in notes:
        (log or print)(note)
    if p.config.checkpoint is None:  # go on checkpointing as the interrupted run did (--checkpoint-every)
        saved = saved_settings(path)
        if saved is not None:
            p = replace(p, config=p.config.model_copy(update={"checkpoint": CheckpointConfig(**saved)}))
    sim = simulation_from_plan(p)
    restore(sim, path, p.config.model_dump_json(), glaze_version(), verified=True)
    _check_run_folder(sim, path)
    return sim


def _check_run_folder(sim: Simulation, path: Path) -> None:
    """Refuse to resume a run whose snapshots up to the checkpoint are gone (its run folder deleted):
    the index would list only the later steps."""
    for i, ob in enumerate(sim.observers):
        data = (sim.resume_states or {}).get(i, {})
        if isinstance(ob, HDF5Writer) and data.get("steps"):
            folder = ob.snap_dir / str(data.get("run_id", ""))
            missing = [int(s) for s in data["steps"]
                       if int(s) <= sim.step_index and not (folder / f"step_{int(s):06d}.h5").is_file()]
            if missing:
                what = "its run folder is gone" if not folder.is_dir() else f"snapshots of steps {missing[:5]} are gone"
                raise CheckpointError(f"--resume: checkpoint {path} continues the run in {str(folder)!r}, but {what}; "
                                      f"refusing to resume into an index that would lack them (start the run again)")


def simulate(config: SceneConfig | dict, registry: Registry | None = None, base_dir: str | Path | None = None
             ) -> Simulation:
    """Assemble a simulation from a config object or a plain dict (notebooks, tests)."""
    cfg = config if isinstance(config, SceneConfig) else parse_document(config)
    return simulation_from_plan(plan(cfg, registry, base_dir=base_dir))
