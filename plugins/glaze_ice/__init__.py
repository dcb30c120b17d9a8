"""Glaze physics stages (paper §3.1–3.2.3): rain emission, sticking, heat-balance freezing, melting.

Registered through the ``glaze`` entry point ``ice``. See ``docs/ice.md``.
"""

from functools import partial
from pathlib import Path

from glaze_core import hookimpl

from .advect import BallisticAdvect
from .builders import BUILDERS
from .emit import MarshallPalmerRain
from .fields import ICE_FIELDS
from .film import FILM_FIELDS, FilmStage
from .observers import IceLedger, IcePreview
from .freeze import FreezeParams, FreezeStage, HeatBalanceFreeze, ThresholdFreeze
from .sticking import NoSticking, PaperSticking, SmoothSticking, StickingStage

__all__ = ["FreezeParams", "FreezeStage", "StickingStage"]


@hookimpl
def glaze_addhooks(pluginmanager):
    """Add the hook of the freezing laws, ``glaze_freeze_laws`` (``glaze_ice.freeze.hookspecs``)."""
    from .freeze import hookspecs

    pluginmanager.add_hookspecs(hookspecs)


@hookimpl
def glaze_freeze_laws():
    """The built-in balance, growth and tip laws of ``freeze/heat_balance`` (docs/freeze-laws.md)."""
    from .freeze.laws import builtin_laws

    return builtin_laws()


@hookimpl
def glaze_fields():
    return [*ICE_FIELDS, *FILM_FIELDS]


@hookimpl
def glaze_stages():
    return [MarshallPalmerRain, HeatBalanceFreeze, ThresholdFreeze, PaperSticking, SmoothSticking, NoSticking,
            BallisticAdvect, FilmStage]


@hookimpl
def glaze_scene_builders():
    return list(BUILDERS)


@hookimpl
def glaze_observers():
    return [IceLedger, IcePreview]


# glaze_lab's hooks (bench scene, study problems, stability matrix): see lab.py
@hookimpl
def glaze_bench_cases(lab):
    from .lab import bench_cases

    return bench_cases(lab)


@hookimpl
def glaze_study_problems(lab):
    from .lab import cylinder_trials, laws_trials

    return {"cylinder": partial(cylinder_trials, lab),
            "laws": partial(laws_trials, lab)}


@hookimpl
def glaze_stability_scenes(quick, lab):
    from .lab import stability_scenes

    return stability_scenes(lab, quick)


@hookimpl
def glaze_scenes():
    """The example scenes, shipped by name (``glaze scenes``; ``glaze run NAME``)."""
    return {p.stem: p for p in sorted((Path(__file__).parent / "scenes").glob("*.toml"))}
