"""Fingerprint of the freezing stage's results, to show a refactor changes no result bit.

Runs (CPU) a few scenes for a few steps and prints, per scene, the freeze stage's diagnostics (ice and liquid mass,
the energy ledger) as ``repr`` floats and a SHA-256 of the final particle state (x, v, T, phase, mass, cooling and,
where allocated, the deposit, the surface store and the pendant drops) and of the cell temperatures.

    PYTHONPATH=.:plugins python3 docs/results/2026-12-25-freeze-folder/fingerprint.py > before.txt
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

from glaze_core import SceneBuilderAPI
from glaze_core.config import parse_document, read_document
from glaze_core.pipeline import plan
from glaze_core.plugins import default_registry
from glaze_core.runner import resolve_scene_path
from glaze_core.scheduler import Simulation

ROOT = Path(__file__).resolve().parents[3]
FIELDS = ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass", "particle_cooling",
          "particle_deposit", "particle_surface_heat", "particle_surface_area", "particle_pendant_mass",
          "particle_pendant_heat")


def scene_file(scene: str, steps: int, **freeze) -> Simulation:
    """A shipped scene or scene file, ``steps`` steps, no observers and no output; ``freeze``: parameters of its
    freeze stage to change."""
    reg = default_registry()
    doc = read_document(resolve_scene_path(scene, reg))
    doc["simulation"]["steps"] = steps
    for stage in doc["pipeline"]:
        if stage["slot"] == "freeze":
            stage.setdefault("params", {}).update(freeze)
    doc["simulation"]["device"] = "cpu"
    doc.pop("observers", None)
    doc.pop("output", None)
    return Simulation(plan(parse_document(doc, scene), reg, source=scene))


def cylinder(balance: str, growth: str, tip: str, steps: int = 300) -> Simulation:
    """tests/test_energy.py's rain on a 2-D cylinder (free air, k = 2000) with the given surface-balance options."""
    extra = {} if balance == "particle" else {"balance": balance, "growth": growth, "tip": tip}
    return (SceneBuilderAPI(dt=0.004, steps=steps, grid=(12, 16, 1), cell_size=0.004, origin=(-0.024, -0.03, 0.0),
                            device="cpu", seed=0, check_every=100)
            .particles(6000, 1e-3)
            .scene("cylinder", T_air=263.15, T_solid=265.15, T_rain=268.15, rain_rate=5e-5, centre=(0.0, 0.0),
                   radius=0.008, hold_air=False, time_lapse=2000.0)
            .stage("emit", "marshall_palmer", emitter_min=(-0.02, 0.03, 0.0), emitter_max=(0.02, 0.03, 0.004))
            .stage("advect", "ballistic")
            .stage("exchange", "fourier")
            .stage("conduction", "crank_nicolson", walls="held", wall_temperature=263.15)
            .stage("freeze", "heat_balance", latent_heat_to="air", contact_distance=1.5, **extra)
            .build())


def hanging_drop(tip: str, T_drop: float, steps: int = 60) -> Simulation:
    """tests/test_layer_growth.py's SOLID slab with a drop hanging from its underside, ``steps`` substeps."""
    sys.path.insert(0, str(ROOT))
    from tests.test_layer_growth import hanging_drop as drop

    sim = drop("cpu", tip, T_drop=T_drop)[0]
    for _ in range(steps):
        sim.step()
    return sim


def fingerprint(name: str, sim: Simulation) -> None:
    """Run ``sim`` (unless a case stepped it already) and print its fingerprint."""
    if not name.startswith("drop"):
        sim.run(progress=False)
    st = sim.state
    h = hashlib.sha256()
    for f in FIELDS:
        if st.has(f):
            h.update(np.ascontiguousarray(st.live_particles(f)).tobytes())
    h.update(st.cell_T.numpy().tobytes())
    freeze = next(s for s in sim.stages if s.slot == "freeze")
    print(f"== {name}: {int(st.particle_count.numpy()[0])} particles, state sha256 {h.hexdigest()}")
    for k, v in freeze.diagnostics(st).items():
        print(f"   {k} = {v!r}")
    sys.stdout.flush()


CASES = {
    "default": lambda: scene_file("default", 300),
    "cylinder_particle": lambda: cylinder("particle", "whole", "dense"),
    "cylinder_surface_whole": lambda: cylinder("surface", "whole", "dense"),
    "cylinder_layer_dense": lambda: cylinder("surface", "layer", "dense"),
    "cylinder_layer_spongy": lambda: cylinder("surface", "layer", "spongy"),
    "cylinder_layer_tube": lambda: cylinder("surface", "layer", "tube"),
    "icicles_flip_feed": lambda: scene_file(str(ROOT / "examples/icicles/icicles_flip_feed.toml"), 1500),
    "icicles_flip_feed_spongy": lambda: scene_file(str(ROOT / "examples/icicles/icicles_flip_feed.toml"), 1500,
                                                   tip="spongy"),
    "drop_spongy_cold": lambda: hanging_drop("spongy", 268.15),
    "drop_tube_cold": lambda: hanging_drop("tube", 268.15),
    "drop_tube_warm": lambda: hanging_drop("tube", 273.15),
    "cylinder_threshold": lambda: scene_file("cylinder", 300),
    "icicles": lambda: scene_file("icicles", 300),
}

if __name__ == "__main__":
    for name in sys.argv[1:] or CASES:
        fingerprint(name, CASES[name]())
