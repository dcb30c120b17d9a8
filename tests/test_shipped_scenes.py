"""Every shipped scene runs: those ``glaze scenes`` lists and every scene file under ``examples/``, found on disk
(no hand-kept list), each for a few steps with its own observers, as ``glaze run FILE --steps 3`` would run it;
and every sweep file under ``examples/`` loads with its base scene."""

from __future__ import annotations

from pathlib import Path

import pytest

from glaze_core.config import parse_document, read_document
from glaze_core.pipeline import plan
from glaze_core.plugins import default_registry
from glaze_core.runner import simulation_from_plan

ROOT = Path(__file__).resolve().parents[1]
STEPS = 3


def _kind(path: Path) -> str | None:
    """``scene`` for a scene file (simulation, grid and pipeline tables), ``sweep`` for a sweep file, else None."""
    try:
        doc = read_document(path)
    except Exception:  # not a glaze document (a plugin's pyproject.toml)
        return None
    if {"simulation", "grid", "pipeline"} <= set(doc):
        return "scene"
    if "parameters" in doc and isinstance(doc.get("scene"), str):
        return "sweep"
    return None


def shipped_files() -> dict[str, list[Path]]:
    """Scene and sweep files: the registry's shipped scenes and every glaze document under examples/, each file
    once (a shipped scene may be a link to an example)."""
    found: dict[Path, Path] = {}
    for path in default_registry().scenes.values():
        found.setdefault(Path(path).resolve(), Path(path))
    for path in sorted((ROOT / "examples").rglob("*.toml")):
        found.setdefault(path.resolve(), path)
    out: dict[str, list[Path]] = {"scene": [], "sweep": []}
    for real, path in sorted(found.items()):
        kind = _kind(path)
        if kind:
            out[kind].append(path)
    return out


FILES = shipped_files()


def _id(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def test_the_scan_finds_the_scenes_the_old_lists_missed():
    ids = {_id(p) for p in FILES["scene"]}
    assert {"examples/branch/branch3d_particles.toml", "glaze_core/scenes/default.toml",
            "examples/icicles/icicles_flip_feed.toml"} <= ids
    assert "examples/sweeps/weather.toml" in {_id(p) for p in FILES["sweep"]}
    assert len(ids) >= len(default_registry().scenes)


@pytest.mark.parametrize("path", FILES["scene"], ids=_id)
def test_shipped_scene_runs_a_few_steps(path, device, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the run's relative outputs (previews, ledgers) land here
    doc = read_document(path)
    doc["simulation"].update(steps=STEPS, device=device)
    if isinstance(doc.get("output"), dict):
        doc["output"]["path"] = str(tmp_path / "run.h5")
    if isinstance(doc.get("checkpoint"), dict):
        doc["checkpoint"]["every"] = STEPS
    sim = simulation_from_plan(plan(parse_document(doc, str(path)), source=str(path)))
    summary = sim.run(progress=False)
    assert summary["steps"] == STEPS and sim.step_index == STEPS


@pytest.mark.parametrize("path", FILES["sweep"], ids=_id)
def test_shipped_sweep_loads_and_each_setting_validates(path):
    """The sweep file loads, and its base scene with each parameter's each value set assembles (not run: a trial
    is a whole run; ``tests/test_sweep.py`` runs small sweeps)."""
    from glaze_lab.sweep import load_sweep, set_path

    cfg, base_dir = load_sweep(path)
    scenes = default_registry().scenes
    scene = Path(scenes[cfg.scene]) if cfg.scene in scenes else Path(base_dir) / cfg.scene
    for p in cfg.parameters:
        for value in p.values:
            doc = read_document(scene)
            set_path(doc, p.path, value)
            plan(parse_document(doc, str(path)), source=f"{path} ({p.path} = {value!r})")
