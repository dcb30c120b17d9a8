"""A fluent Python API to assemble a scene without a file (notebooks, scripts).

Example::

    from glaze_core import SceneBuilderAPI as Scene
    sim = (Scene(dt=10.0, steps=100, grid=(50, 50, 1), cell_size=2e-3)
           .scene("disc", radius=0.035)
           .stage("exchange", "fourier")
           .stage("conduction", "crank_nicolson", tolerance=1e-6)
           .output("disc.h5", every=10, fields=["cell_T"])
           .build())
    summary = sim.run()

Every call only records; ``document()`` gives the equivalent config dict (what a TOML
file would hold) and ``build()`` validates it exactly as a file is validated.
"""

from __future__ import annotations

import copy
from typing import Any

from .runner import simulate


class SceneBuilderAPI:
    """Records a scene document step by step; ``build()`` validates and allocates it."""

    def __init__(self, *, dt: float, steps: int, grid: tuple[int, int, int], cell_size: float,
                 origin: tuple[float, float, float] = (0.0, 0.0, 0.0), substeps: int = 1, device: str = "auto",
                 seed: int = 0, **simulation: Any):
        self._doc: dict[str, Any] = {
            "simulation": {"dt": dt, "steps": steps, "substeps": substeps, "device": device, "seed": seed,
                           **simulation},
            "grid": {"shape": tuple(grid), "cell_size": cell_size, "origin": tuple(origin)},
            "pipeline": [],
            "observers": [],
        }

    def particles(self, capacity: int, radius: float = 1.0e-3) -> SceneBuilderAPI:
        self._doc["particles"] = {"capacity": capacity, "radius": radius}
        return self

    def materials(self, **materials: dict) -> SceneBuilderAPI:
        self._doc["materials"] = materials
        return self

    def scene(self, builder: str, **params: Any) -> SceneBuilderAPI:
        self._doc["scene"] = {"builder": builder, "params": params}
        return self

    def stage(self, slot: str, impl: str, **params: Any) -> SceneBuilderAPI:
        self._doc["pipeline"].append({"slot": slot, "impl": impl, "params": params})
        return self

    def observer(self, name: str, **params: Any) -> SceneBuilderAPI:
        self._doc["observers"].append({"name": name, "params": params})
        return self

    def output(self, path: str, every: int = 1, fields: list[str] | None = None) -> SceneBuilderAPI:
        self._doc["output"] = {"path": path, "every": every, "fields": list(fields or [])}
        return self

    def document(self) -> dict[str, Any]:
        return copy.deepcopy(self._doc)

    def build(self, registry=None, base_dir=None):
        return simulate(self.document(), registry=registry, base_dir=base_dir)
