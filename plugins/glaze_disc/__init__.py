"""The paper's disc heat validation (§4, Fig. 4–6, Table 1).

A 2-D square domain (one cell thick) with a disc in its centre; cells outside the disc
are held at ``T_boundary``; the disc starts at ``T_disc``. ``disc_error`` compares the
run against the exact Bessel-series solution of the heat equation on the disc.
"""

from functools import partial
from pathlib import Path

from glaze_core import hookimpl

from .builder import DiscScene
from .observer import DiscError


@hookimpl
def glaze_scene_builders():
    return [DiscScene]


@hookimpl
def glaze_observers():
    return [DiscError]


@hookimpl
def glaze_scenes():
    """The example scenes, shipped by name (``glaze scenes``; ``glaze run NAME``)."""
    return {p.stem: p for p in sorted((Path(__file__).parent / "scenes").glob("*.toml"))}


@hookimpl
def glaze_study_problems(lab):
    """The disc problem of ``glaze study`` (a glaze_lab hook; see lab.py)."""
    from .lab import disc_trials

    return {"disc": partial(disc_trials, lab)}
