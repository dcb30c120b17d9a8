"""Pipeline assembly: from a validated config to allocated state and ready stages.

Everything that can be wrong with a config is found here, before any array is
allocated or any file written: unknown builder/slot/implementation/observer (the
message lists what is available), parameters rejected by the plugin's own model (with
their path), a stage reading a field that no earlier stage and not the scene writes,
an output field that the pipeline does not hold, more particles than the capacity.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path

from pydantic import ValidationError

from .config import SceneConfig, pydantic_problems, validate_strict
from .devices import resolve_device
from .errors import ConfigError
from .grid import Grid
from .observers import Observer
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

    def output_path(self) -> Path | None:
        if self.config.output is None:
            return None
        p = Path(self.config.output.path)
        return p if p.is_absolute() else self.base_dir / p


def _validate_params(model, params: dict, prefix: tuple, problems: list):
    try:
        return validate_strict(model, params)
    except ValidationError as exc:
        problems.extend(pydantic_problems(exc, prefix))
        return None


def plan(config: SceneConfig, registry: Registry | None = None, source: str = "<python>",
         base_dir: str | Path | None = None) -> Plan:
    """Check a config against the installed plugins and return the assembled (unallocated) plan."""
    reg = registry or default_registry()
    problems: list[tuple[str, str]] = []
    device = resolve_device(config.simulation.device)
    grid = Grid(config.grid.shape, config.grid.cell_size, config.grid.origin)
    ctx = StageContext(grid=grid, device=device, dt=config.simulation.dt / config.simulation.substeps,
                       capacity=config.particles.capacity, particle_radius=config.particles.radius,
                       materials=config.materials, seed=config.simulation.seed)

    builder = None
    bcls = reg.builders.get(config.scene.builder)
    if bcls is None:
        problems.append(("scene.builder", _unknown("scene builder", config.scene.builder, reg.builders)))
    else:
        bparams = _validate_params(bcls.Params, config.scene.params, ("scene", "params"), problems)
        if bparams is not None:
            builder = bcls(bparams)
            ctx = replace(ctx, scene=builder.facts())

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
        params = _validate_params(cls.Params, entry.params, ("pipeline", i, "params"), problems)
        if params is None:
            continue
        try:
            stages.append(cls(params, replace(ctx, index=i)))
        except ValueError as exc:  # a stage rejecting a parameter combination
            problems.append((f"pipeline[{i}]", f"{cls.slot}/{cls.name}: {exc}"))

    observers: list[Observer] = []
    for i, ref in enumerate(config.observers):
        ocls = reg.observers.get(ref.name)
        if ocls is None:
            problems.append((f"observers[{i}].name", _unknown("observer", ref.name, reg.observers)))
            continue
        oparams = _validate_params(ocls.Params, ref.params, ("observers", i, "params"), problems)
        if oparams is not None:
            observers.append(ocls(oparams))

    if problems:
        raise ConfigError(source, problems)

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
    n = builder.particle_count(ctx)
    if n > config.particles.capacity:
        problems.append(("particles.capacity", f"the scene places {n} particles but the capacity is "
                                               f"{config.particles.capacity}"))
    if problems:
        raise ConfigError(source, problems)
    return Plan(config, source, Path(base_dir) if base_dir else Path.cwd(), reg, grid, builder, stages,
                observers, fields, ctx)


def allocate(p: Plan) -> State:
    """Allocate the fields the plan needs, build the initial state and set every stage up."""
    specs = {name: p.registry.fields[name] for name in p.fields}
    state = State(p.grid, p.config.particles.capacity, specs, p.context.device)
    p.builder.build(state, p.context)
    for st in p.stages:
        st.setup(state)
    return state
