"""The core's own plugin: ships the default scene. Registered through the ``glaze``
entry point like every other plugin."""

from __future__ import annotations

from pathlib import Path

from .hookspecs import hookimpl

SCENES = Path(__file__).parent / "scenes"


@hookimpl
def glaze_scenes():
    return {"default": SCENES / "default.toml"}
