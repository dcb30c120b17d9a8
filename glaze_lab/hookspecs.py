"""Hook specifications of the tools (added to glaze's plugin manager through ``glaze_addhooks``).

A plugin contributes benchmark scenes, study problems and stability-matrix scenes of its
own models here, so that ``glaze bench`` / ``glaze study`` know no plugin by name and copy
no plugin's parameters: each scene document is built by the plugin that owns its stages.
Each hook is called through pluggy when the tool runs, once per plugin, with ``lab``: the
:mod:`glaze_lab.cases` module (``BenchScene``, ``Trial``, ``Cell``, ``StabilityScene``,
``timed_run``). A plugin builds its cases from that argument and never imports ``glaze_lab``,
so the tools stand above the plugins (``tests/test_import_graph.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import ModuleType
from typing import TYPE_CHECKING

from glaze_core.hookspecs import hookspec

if TYPE_CHECKING:
    from .cases import BenchOptions, BenchScene, StabilityScene, Trial


@hookspec
def glaze_bench_cases(lab: ModuleType) -> Mapping[str, Callable[[BenchOptions, str], Sequence[BenchScene]]]:
    """Provide benchmark scene groups for ``glaze bench``.

    :param lab: the :mod:`glaze_lab.cases` module (its ``BenchScene``).

    :return: ``group name -> make(options, device)``; ``make`` returns the
        :class:`glaze_lab.cases.BenchScene` objects of that group (one named scene, or a
        series such as particle counts) sized by the :class:`glaze_lab.cases.BenchOptions`
        (``n`` cells per axis, ``particle_series``...). ``--scenes`` selects groups by name;
        a name provided by two plugins is an error naming both.
    """


@hookspec
def glaze_study_problems(lab: ModuleType) -> Mapping[str, Callable[[str, bool], Sequence[Trial]]]:
    """Provide problems with known answers for ``glaze study``.

    :param lab: the :mod:`glaze_lab.cases` module (its ``Trial`` and ``timed_run``).

    :return: ``problem name -> trials(device, quick)``; ``trials`` runs a sweep of the knobs
        a user trades with and returns one :class:`glaze_lab.cases.Trial` per setting (its
        cost and its error against the known answer; a failed trial carries its status
        and message instead of raising).
    """


@hookspec
def glaze_stability_scenes(quick: bool, lab: ModuleType) -> Mapping[str, StabilityScene]:
    """Provide scenes and axes of the stability matrix (``glaze study --extremes``).

    :param quick: the CPU-sized matrix (a few seconds per cell) instead of the full one.
    :param lab: the :mod:`glaze_lab.cases` module (its ``Cell`` and ``StabilityScene``).
    :return: ``scene name -> StabilityScene``: its matrix cells (one axis at a time) and
        ``make(cell params, device) -> (document, geometry)`` that builds a cell's scene
        (``geometry``: ``{"centre", "radius"}`` of a branch for the particle-in-solid
        check, or ``None``).
    """
