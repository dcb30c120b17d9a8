"""What plugins hand the tools: benchmark scenes, study trials, stability-matrix cells.

These are the types of ``glaze_lab.hookspecs``; a plugin builds them from its own scene
documents (the tools copy no plugin parameter), and :func:`collect` gathers one hook's
contributions from every plugin through the registry, rejecting a name two plugins use.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class BenchOptions:
    """What ``glaze bench`` runs; ``quick()`` gives the CPU-sized set. Sizes a plugin's scene groups read."""

    device: str = "auto"
    scenes: tuple[str, ...] | None = None  # groups to run (None: every group the plugins provide)
    n: int = 128  # cells per axis of the named scenes
    paper_particles: int = 20_000
    particle_series: tuple[int, ...] = (20_000, 250_000, 1_000_000, 4_000_000)
    grid_series: tuple[int, ...] = (32, 64, 128, 256)
    grid_series_particles: int = 20_000
    warmup: int = 5
    steps: int = 20
    peer: bool = True
    peer_timeout_s: float = 300.0
    copy_mib: int = 256
    quick_mode: bool = False

    @classmethod
    def quick(cls, **kw) -> BenchOptions:
        base = dict(n=16, paper_particles=1000, particle_series=(500, 2000, 8000), grid_series=(8, 16, 24),
                    grid_series_particles=500, warmup=2, steps=3, copy_mib=32, quick_mode=True)
        base.update(kw)
        return cls(**base)


@dataclass
class Target:
    """A figure a bench scene must reach, declared with the scene by the plugin that owns it.

    ``metric`` names a measurement of the scene's row (``glaze_lab.bench.METRICS``: ``ms_per_step_plain``,
    ``memory.bytes_per_particle``, ``bandwidth.p2g``, ``solver.cold_iterations``...); ``bound`` is "max"
    (value ≤ limit), "min" (value ≥ limit) or "runs" (the scene ran with finite results; the value is reported).
    ``name`` may hold ``{fields}`` of what the metric measured (``{cold_tolerance:g}`` of a solve)."""

    name: str
    metric: str
    limit: float | None = None
    unit: str = ""
    bound: str = "max"


@dataclass
class BenchScene:
    """A named benchmark case: a scene document, what it is, and the targets it is held to."""

    name: str
    description: str
    doc: dict
    series: str = ""  # "particles" / "grid" for the scaling series, "" for the named scenes
    series_value: float = 0.0
    prepare: Any = None  # optional host function(sim) applied to the built state before timing
    targets: tuple[Target, ...] = ()


@dataclass
class Trial:
    """One point of a sweep: which knob, its setting, what it cost and how far from the answer it is."""

    problem: str
    knob: str
    setting: str
    error: float | None = None
    error_name: str = ""
    cost_s: float | None = None
    ms_per_step: float | None = None
    steps: int | None = None
    metrics: dict = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    pareto: bool = False

    def fail(self, exc: BaseException) -> None:
        """Record an exception: ``clean_error`` for a GlazeError (a refusal with its message), else ``failure``."""
        from glaze_core.errors import GlazeError

        self.status = "clean_error" if isinstance(exc, GlazeError) else "failure"
        self.message = f"{type(exc).__name__}: {exc}"[:600]

    def timed(self, summary: dict) -> None:
        """Cost from a run's summary: synchronised median ms per step × steps."""
        self.steps = int(summary["steps"])
        self.ms_per_step = float(summary["ms_per_step_median"])
        self.cost_s = self.ms_per_step * self.steps / 1e3


@dataclass
class Cell:
    """One cell of the stability matrix: a scene (by name), one axis set to one value, and the outcome."""

    axis: str
    value: str
    scene: str
    params: dict
    status: str = ""
    message: str = ""
    steps_done: int = 0
    steps: int = 0
    ms_per_step: float | None = None
    particles: int | None = None
    checks: dict = field(default_factory=dict)


@dataclass
class StabilityScene:
    """A plugin's part of the stability matrix: its cells and how to build a cell's scene document."""

    cells: list[Cell]
    make: Callable[[dict, str], tuple[dict, dict | None]]


def timed_run(doc: dict):
    """Run a scene document with per-stage timing on and no output; return (simulation, summary)."""
    from glaze_core.runner import simulate

    doc = copy.deepcopy(doc)
    doc["simulation"]["timing"] = True
    doc.pop("output", None)
    sim = simulate(doc)
    summary = sim.run(progress=False)
    return sim, summary


LAB_HOOKS = ("glaze_bench_cases", "glaze_study_problems", "glaze_stability_scenes")
"""The hooks of ``glaze_lab.hookspecs``: :func:`collect` hands them this module as ``lab``."""


def collect(hook: str, registry=None, **kwargs) -> dict[str, Any]:
    """Merge the ``name -> value`` mappings every plugin returns from ``hook``; a name given twice is an error.

    The lab's own hooks (:data:`LAB_HOOKS`) get this module as ``lab``, so that plugins build cases without
    importing ``glaze_lab``."""
    import sys
    from glaze_core.errors import PluginError
    from glaze_core.plugins import default_registry

    reg = registry or default_registry()
    if hook in LAB_HOOKS:
        kwargs["lab"] = sys.modules[__name__]
    out: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for plugin, mapping in reg.call_each(hook, **kwargs):
        for name, value in mapping.items():
            if name in out:
                raise PluginError(plugin, reg.plugins[plugin].distribution,
                                  f"{hook}: {name!r} is already provided by plugin {owner[name]!r}")
            out[name], owner[name] = value, plugin
    return out
