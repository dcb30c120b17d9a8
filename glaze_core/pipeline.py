"""Pipeline assembly: from a validated config to allocated state and ready stages.

Everything that can be wrong with a config is found here, before any array is
allocated or any file written: unknown builder/slot/implementation/observer (the
message lists what is available), parameters rejected by the plugin's own model (with
their path), a stage without the partner it declares (``Stage.requires``), a stage
beside one whose work it does itself (``Stage.replaces``), a scene builder's geometry
errors (it samples its objects here), a stage
reading a field that no earlier stage and not the scene writes, an output field that
the pipeline does not hold (or names twice), more particles than the capacity, fields
that do not fit in the device's free memory, and output paths that a run could not
write or must not replace (see :func:`glaze_core.output.check_target`).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path

from pydantic import ValidationError

from .config import SceneConfig, pydantic_problems, validate_strict
from .devices import free_memory, resolve_device
from .errors import ConfigError, GlazeError, PluginError, named_fault
from .facts import SceneFacts
from .output import check_output_index, check_target
from .safe_files import replace_problem
from .grid import Grid
from .observers import Observer
from .particles import ParticleSorter
from .plugins import Registry, default_registry
from .scene import SceneBuilder
from .stage import Stage, StageContext
from .state import State


def _unknown(kind: str, name: str, available) -> str:
    available = sorted(available)
    close = difflib.get_close_matches(name, available, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown {kind} {name!r}{hint}; available: {', '.join(available) or 'none'}"


@dataclass
class Plan:
    """A checked pipeline, not yet allocated: what ``glaze validate`` reports."""

    config: SceneConfig
    source: str
    base_dir: Path
    registry: Registry
    grid: Grid
    builder: SceneBuilder
    stages: list[Stage]
    observers: list[Observer]
    fields: list[str] = field(default_factory=list)
    context: StageContext | None = None
    #: ``--force``: files glaze did not write may be replaced (``glaze_core.safe_files``)
    force: bool = False

    def output_path(self) -> Path | None:
        """The index file (``~`` expanded; relative: to ``base_dir``), None without ``[output]``."""
        return output_path(self.config, self.base_dir)

    def checkpoint_folder(self) -> Path | None:
        """The folder of the checkpoints, None without ``[checkpoint]``."""
        return checkpoint_folder(self.config, self.base_dir)

    @property
    def run_dir(self) -> Path:
        """The folder everything of this run goes to: the output's folder, else ``base_dir``."""
        out = self.output_path()
        return out.parent if out is not None else self.base_dir


def output_path(config: SceneConfig, base_dir: Path) -> Path | None:
    if config.output is None:
        return None
    p = Path(config.output.path).expanduser()
    return p if p.is_absolute() else base_dir / p


def checkpoint_folder(config: SceneConfig, base_dir: Path) -> Path | None:
    """Where checkpoints go: ``checkpoint.path`` (``~`` expanded; relative: to ``base_dir``), else
    beside the output index (``run.h5.ckpt``); None without ``[checkpoint]``."""
    if config.checkpoint is None:
        return None
    if config.checkpoint.path:
        p = Path(config.checkpoint.path).expanduser()
        return p if p.is_absolute() else base_dir / p
    index = output_path(config, base_dir)
    return index.with_name(index.name + ".ckpt")


def _validate_params(model, params: dict, prefix: tuple, problems: list, who: str | None = None):
    try:
        return validate_strict(model, params)
    except ValidationError as exc:
        problems.extend(pydantic_problems(exc, prefix, model, who))
        return None


def plugin_fault(reg: Registry, owner: str, what: str, params_model: type, params, exc: Exception) -> PluginError:
    """The :class:`PluginError` for a stage that raised while it was assembled: the plugin, its distribution and
    what was raised. A read of a parameter its ``Params`` model lacks (a law subclass that kept the base
    ``StageParams``) says which model lacks which field."""
    info = reg.plugins.get(owner)
    where = f"{info.distribution} {info.version}".strip() if info else "?"
    if isinstance(exc, AttributeError) and getattr(exc, "obj", None) is params and getattr(exc, "name", None):
        return PluginError(owner, where, f"{what} reads parameter {exc.name!r}, which its Params model "
                                         f"{params_model.__module__}.{params_model.__qualname__} does not declare: "
                                         "give the stage a Params that does (its base stage's, or a subclass of it)")
    return PluginError(owner, where, f"{what} raised {type(exc).__name__} while it was assembled: {exc}")


def plan(config: SceneConfig, registry: Registry | None = None, source: str = "<python>",
         base_dir: str | Path | None = None, force: bool = False) -> Plan:
    """Check a config against the installed plugins and return the assembled (unallocated) plan;
    ``force``: the run may replace files glaze did not write (``--force``)."""
    reg = registry or default_registry()
    base = Path(base_dir) if base_dir else Path.cwd()
    problems: list[tuple[str, str]] = []
    try:
        device = resolve_device(config.simulation.device)
    except GlazeError as exc:
        raise ConfigError(source, [("simulation.device", str(exc))]) from None
    grid = Grid(config.grid.shape, config.grid.cell_size, config.grid.origin)
    ctx = StageContext(grid=grid, device=device, dt=config.simulation.dt / config.simulation.substeps,
                       capacity=config.particles.capacity, particle_radius=config.particles.radius,
                       materials=config.materials, seed=config.simulation.seed)

    builder = None
    bcls = reg.builders.get(config.scene.builder)
    if bcls is None:
        problems.append(("scene.builder", _unknown("scene builder", config.scene.builder, reg.builders)))
    else:
        bparams = _validate_params(bcls.Params, config.scene.params, ("scene", "params"), problems,
                                   f"scene builder {config.scene.builder!r}")
        if bparams is not None:
            try:
                builder = bcls(bparams)
                facts = builder.facts()
            except ConfigError as exc:
                problems.extend(exc.problems)  # a plugin's ConfigError: this file's problems
                builder = None
            except ValueError as exc:
                problems.append(("scene.params", f"{bcls.name}: {exc}"))
                builder = None
            else:
                if not isinstance(facts, SceneFacts):
                    raise PluginError(reg.builder_owner(builder.name), type(builder).__module__,
                                      f"scene builder {builder.name!r}: facts() returned {type(facts).__name__}, "
                                      "not a glaze_core.facts.SceneFacts")
                ctx = replace(ctx, scene=facts)

    stages: list[Stage] = []
    slots = reg.slots()
    for i, entry in enumerate(config.pipeline):
        if entry.slot not in slots:
            problems.append((f"pipeline[{i}].slot", _unknown("slot", entry.slot, slots)))
            continue
        cls = reg.stages.get((entry.slot, entry.impl))
        if cls is None:
            problems.append((f"pipeline[{i}].impl",
                             _unknown(f"{entry.slot} implementation", entry.impl, slots[entry.slot])))
            continue
        params = _validate_params(cls.Params, entry.params, ("pipeline", i, "params"), problems,
                                  f"{cls.slot}/{cls.name} (plugin {reg.stage_owner(cls.slot, cls.name)!r})")
        if params is None or builder is None:  # without a scene, its facts are unknown: no spurious errors
            continue
        try:
            stages.append(cls(params, replace(ctx, index=i)))
        except ConfigError as exc:
            problems.extend(exc.problems)  # a plugin's ConfigError: this file's problems
        except ValueError as exc:  # a stage rejecting a parameter combination
            problems.append((f"pipeline[{i}]", f"{cls.slot}/{cls.name}: {exc}"))
        except Exception as exc:  # a bug of the plugin (not of the scene): name the plugin, exit 2
            raise plugin_fault(reg, reg.stage_owner(cls.slot, cls.name), f"stage {cls.slot}/{cls.name}", cls.Params,
                               params, exc) from exc

    observers: list[Observer] = []
    for i, ref in enumerate(config.observers):
        ocls = reg.observers.get(ref.name)
        if ocls is None:
            problems.append((f"observers[{i}].name", _unknown("observer", ref.name, reg.observers)))
            continue
        oparams = _validate_params(ocls.Params, ref.params, ("observers", i, "params"), problems)
        if oparams is not None:
            observers.append(ocls(oparams))

    problems.extend(_path_problems(config, observers, base, source, force))
    if problems:
        raise ConfigError(source, problems)
    for i, ob in enumerate(observers):
        try:
            ob.plan_check(builder, stages)
        except ValueError as exc:
            problems.append((f"observers[{i}]", f"{ob.name}: {exc}"))

    # Pairings: a stage's partners (Stage.requires) must be in the same pipeline.
    held = {st.key: i for i, st in enumerate(stages)}
    for i, st in enumerate(stages):
        for need in st.requires:
            if need not in held:
                slot = need.split("/")[0]
                there = [f"pipeline[{j}] is {s.key}" for j, s in enumerate(stages) if s.slot == slot]
                problems.append((f"pipeline[{i}].impl", f"stage {st.key} needs {need} in the same pipeline "
                                                        f"({'; '.join(there) or f'no {slot} stage'})"))

    # Fusions: a stage that does another slot's work (Stage.replaces) must not share the pipeline with it.
    for i, st in enumerate(stages):
        for slot in st.replaces:
            for j, other in enumerate(stages):
                if other.slot == slot:
                    problems.append((f"pipeline[{j}].slot", f"stage {st.key} (pipeline[{i}]) does the {slot} work "
                                                            f"itself; remove {other.key} or turn the fusion off"))

    # Field flow: each read must be written earlier (or by the scene).
    written = set(builder.provides)
    needed: list[str] = []
    for name in builder.provides:
        if name not in reg.fields:
            problems.append(("scene.builder", f"builder {builder.name!r} provides undeclared field {name!r}"))
        needed.append(name)
    for i, st in enumerate(stages):
        for name in (*st.reads, *st.writes):
            if name not in reg.fields:
                problems.append((f"pipeline[{i}]", f"stage {st.key} uses undeclared field {name!r} "
                                                   f"(plugin {reg.stage_owner(st.slot, st.name)!r})"))
        for name in st.reads:
            if name not in written:
                problems.append((f"pipeline[{i}]", f"stage {st.key} reads {name!r}, which no earlier stage "
                                                   f"and not the scene builder {builder.name!r} writes"))
        written.update(st.writes)
        needed.extend((*st.reads, *st.writes))
    if "particle_x" in needed:  # every pipeline with particles carries their persistent ids
        needed.extend(("particle_id", "particle_next_id"))
    fields = list(dict.fromkeys(n for n in needed if n in reg.fields))
    if config.output is not None:
        for j, name in enumerate(config.output.fields):
            if name not in fields:
                problems.append((f"output.fields[{j}]", f"{name!r} is not held by this pipeline; "
                                                        f"held: {', '.join(fields) or 'none'}"))
            elif name in config.output.fields[:j]:
                problems.append((f"output.fields[{j}]", f"{name!r} is listed twice"))
    problems.extend(_memory_problems(config, {n: reg.fields[n] for n in fields}, device))
    if not problems:
        try:
            n = builder.particle_count(ctx)  # the builder samples its geometry here (bounded by its params)
        except ConfigError as exc:
            problems.extend(exc.problems)  # a plugin's ConfigError: this file's problems
        except ValueError as exc:
            problems.append(("scene.params", f"{builder.name}: {exc}"))
        else:
            if n > config.particles.capacity:
                problems.append(("particles.capacity", f"the scene places {n} particles but the capacity is "
                                                       f"{config.particles.capacity}"))
    if problems:
        raise ConfigError(source, problems)
    out = Plan(config, source, base, reg, grid, builder, stages, observers, fields, ctx, force)
    for ob in observers:
        ob.run_dir = out.run_dir
    return out


def _path_problems(config: SceneConfig, observers: list[Observer], base: Path, source: str,
                   force: bool = False) -> list:
    """Every file or folder the run would write: writable, the right kind, not the scene file, not a
    file glaze did not write (unless ``force``)."""
    protect = (Path(source),) if source and not source.startswith("<") else ()
    problems = []
    index = output_path(config, base)
    if index is not None:
        if (why := check_output_index(index, protect, force)) is not None:
            problems.append(("output.path", why))
        protect = (*protect, index)
    folder = checkpoint_folder(config, base)
    if folder is not None and (why := check_target(folder, "dir", (), protect)) is not None:
        problems.append(("checkpoint.path", why))
    run_dir = index.parent if index is not None else base
    for i, ob in enumerate(observers):
        ob.run_dir = run_dir
        for param, (kind, suffixes) in ob.paths.items():
            p = ob.path(param)
            if p is not None and (why := check_target(p, kind, suffixes, protect, force)) is not None:
                problems.append((f"observers[{i}].params.{param}", why))
        if not any(loc.startswith(f"observers[{i}]") for loc, _ in problems):
            for p, kind in ob.existing_outputs():
                if (why := replace_problem(p, kind, str(index) if index else None, force)) is not None:
                    problems.append((f"observers[{i}]", why))
                    break
    return problems


def _memory_problems(config: SceneConfig, specs: dict, device) -> list:
    """The fields' bytes (cells × bytes per cell + capacity × bytes per particle) against the
    device's free memory, before anything is allocated."""
    import warp as wp

    grid_shape, cap = tuple(config.grid.shape), config.particles.capacity
    by_loc = {"particle": 0, "grid": 0}
    for spec in specs.values():
        n = 1
        for k in spec.shape(grid_shape, cap):
            n *= k
        by_loc["particle" if spec.location == "particle" else "grid"] += n * wp.types.type_size_in_bytes(spec.dtype)
    total = sum(by_loc.values())
    free = free_memory(device)
    if free is None or total <= free:
        return []
    gib = 2.0**30
    loc = "particles.capacity" if by_loc["particle"] > by_loc["grid"] else "grid.shape"
    return [(loc, f"the fields of this pipeline need {total / gib:.3g} GiB ({by_loc['grid'] / gib:.3g} GiB for "
                  f"{list(grid_shape)} cells, {by_loc['particle'] / gib:.3g} GiB for {cap} particle slots) but "
                  f"{device} has {free / gib:.3g} GiB free")]


def allocate(p: Plan) -> State:
    """Allocate the fields the plan needs, build the initial state and set every stage up."""
    specs = {name: p.registry.fields[name] for name in p.fields}
    try:
        state = State(p.grid, p.config.particles.capacity, specs, p.context.device)
    except (MemoryError, RuntimeError) as exc:  # what the free-memory check could not foresee
        raise ConfigError(p.source, [("grid.shape", f"cannot allocate the fields on {p.context.device}: {exc}")]
                          ) from None
    with named_fault(f"scene builder {p.builder.name}"):
        p.builder.build(state, p.context)
    for st in p.stages:
        with named_fault(f"stage {st.key} (setup)"):
            st.setup(state)
    if p.config.particles.sort_every and state.has("particle_x"):
        state.sorter = ParticleSorter(state)  # borrows its buffers: before the pool is sealed
    state.scratch.seal()  # scratch is lent at assembly only
    return state
