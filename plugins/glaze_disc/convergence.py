"""The disc validation's shipped scenes and their refinement (the paper's §4, Fig. 6, Table 1).

``scenes/disc_grid.toml`` (grid-only method) and ``scenes/disc_particles.toml`` (particles +
grid) are shipped as scenes ``disc_grid`` and ``disc_particles``. :func:`refined` puts one on
n² cells (h = 0.1 m / n; the particle count grows with the cell count, 1000 at 50², and the
particle radius with h, so the particles' volume fraction stays 5.2 %; dt = 10 s · 50/n shrinks
with h so that the time error, O(dt²), does not hide the space error) run to t = 1186 s
(τ = a t/R0² = 0.1 for the disc's a = 1.349e-7 m²/s and R0 = 0.04 m).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

SCENES = Path(__file__).resolve().parent / "scenes"
SCENE_FILES = {"disc_grid": SCENES / "disc_grid.toml", "disc_particles": SCENES / "disc_particles.toml"}
BOX = 0.1  # domain edge [m]
T_REFINE = 1186.0  # [s], τ = 0.1 for a = 1.349e-7 m²/s and R0 = 0.04 m


def documents() -> dict[str, dict]:
    """The two shipped disc scenes as documents: ``grid`` and ``particles``."""
    from glaze_core.config import read_document

    return {"grid": read_document(SCENE_FILES["disc_grid"]), "particles": read_document(SCENE_FILES["disc_particles"])}


def run(doc: dict, device: str, steps: int | None = None, timing: bool = True):
    """Run a disc document (no output, ``disc_error`` writing nothing); return (summary, RMSE table)."""
    from glaze_core import simulate

    doc = copy.deepcopy(doc)
    doc["simulation"]["device"] = device
    doc["simulation"]["timing"] = timing
    if steps is not None:
        doc["simulation"]["steps"] = steps
    doc.pop("output", None)
    for ob in doc.get("observers", []):
        ob["params"] = {}
    sim = simulate(doc)
    summary = sim.run(progress=False)
    disc = next(ob for ob in sim.observers if ob.name == "disc_error")
    return summary, disc.table


def refined(doc: dict, n: int) -> dict:
    """The document on n² cells, to τ = 0.1 (see the module docstring)."""
    doc = copy.deepcopy(doc)
    doc["grid"]["shape"] = [n, n, 1]
    doc["grid"]["cell_size"] = BOX / n
    doc["simulation"]["dt"] = 10.0 * 50 / n
    doc["simulation"]["steps"] = int(round(T_REFINE / doc["simulation"]["dt"]))
    if doc["scene"]["params"].get("particles"):
        count = int(round(1000 * (n / 50) ** 2))
        doc["scene"]["params"]["particles"] = count
        doc["particles"] = {"capacity": count, "radius": 0.0005 * 50 / n}
    return doc


def order(h: np.ndarray, err: np.ndarray) -> float:
    """Observed order p of a least-squares fit log err = p log h + c."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])
