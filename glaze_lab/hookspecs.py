"""Hook specifications of the tools (added to glaze's plugin manager through ``glaze_addhooks``).

A plugin contributes benchmark scenes, study problems and stability-matrix scenes of its
own models here, so that ``glaze bench`` / ``glaze study`` know no plugin by name and copy
no plugin's parameters: each scene document is built by the plugin that owns its stages.
Each hook is called through pluggy when the tool runs, once per plugin.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

from glaze_core.hookspecs import hookspec

if TYPE_CHECKING:
    from .cases import BenchOptions, BenchScene, StabilityScene, Trial


@hookspec
def glaze_bench_cases() -> Mapping[str, Callable[[BenchOptions, str], Sequence[BenchScene]]]:
    """Provide benchmark scene groups for ``glaze bench``.

    :return: ``group name -> make(options, device)``; ``make`` returns the
        :class:`glaze_lab.cases.BenchScene` objects of that group (one named scene, or a
        series such as particle counts) sized by the :class:`glaze_lab.cases.BenchOptions`
        (``n`` cells per axis, ``particle_series``...). ``--scenes`` selects groups by name;
        a name provided by two plugins is an error naming both.
    """


@hookspec
def glaze_study_problems() -> Mapping[str, Callable[[str, bool], Sequence[Trial]]]:
    """Provide problems with known answers for ``glaze study``.

    :return: ``problem name -> trials(device, quick)``; ``trials`` runs a sweep of the knobs
        a user trades with and returns one :class:`glaze_lab.cases.Trial` per setting (its
        cost and its error against the known answer; a failed trial carries its status
        and message instead of raising).
    """


@hookspec
def glaze_stability_scenes(quick: bool) -> Mapping[str, StabilityScene]:
    """Provide scenes and axes of the stability matrix (``glaze study --extremes``).

    :param quick: the CPU-sized matrix (a few seconds per cell) instead of the full one.
    :return: ``scene name -> StabilityScene``: its matrix cells (one axis at a time) and
        ``make(cell params, device) -> (document, geometry)`` that builds a cell's scene
        (``geometry``: ``{"centre", "radius"}`` of a branch for the particle-in-solid
        check, or ``None``).
    """
