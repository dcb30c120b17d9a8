"""FLIP fluid stages (paper §3.1): P2G, forces and wind, pressure projection, G2P/APIC, advection.

Stages (slot/name):

- ``p2g/flip``, ``p2g/apic``: particles → MAC grid with mass weights, cell classification.
- ``forces/gravity_wind``: gravity, wind drag toward a prescribed velocity field, viscosity.
- ``adhesion/wetting``: the liquid's adhesion to the solid (work of adhesion γ(1 + cos θ_c) over a band of the
  level set), on the faces before the projection.
- ``projection/pcg`` (preconditioned CG, tolerance) and ``projection/jacobi`` (fixed sweeps),
  on the liquid cells only.
- ``g2p/flip`` (FLIP/PIC blend) and ``g2p/apic``.
- ``advect/rk``: RK2/RK3 paths, wall/solid collisions, outflow removal, CFL inner steps.

Scene builder ``flip_blocks`` (liquid/solid boxes, drops); observer ``flip_monitor``.
See ``docs/flip.md``.
"""

from functools import partial
from pathlib import Path

from glaze_core import hookimpl

from .adhesion import WETTING_FIELDS, WettingAdhesion
from .advect import RungeKuttaAdvection
from .builder import FlipBlocksScene
from .fields import FLIP_FIELDS
from .forces import GravityWindViscosity
from .g2p import ApicG2P, FlipG2P
from .observer import FlipMonitor
from .p2g import ApicP2G, FlipP2G
from .projection import JacobiProjection, PCGProjection


@hookimpl
def glaze_fields():
    return [*FLIP_FIELDS, *WETTING_FIELDS]


@hookimpl
def glaze_stages():
    return [FlipP2G, ApicP2G, GravityWindViscosity, WettingAdhesion, PCGProjection, JacobiProjection, FlipG2P, ApicG2P,
            RungeKuttaAdvection]


@hookimpl
def glaze_scene_builders():
    return [FlipBlocksScene]


@hookimpl
def glaze_observers():
    return [FlipMonitor]


@hookimpl
def glaze_scenes():
    """The example scenes, shipped by name (``glaze scenes``; ``glaze run NAME``)."""
    return {p.stem: p for p in sorted((Path(__file__).parent / "scenes").glob("*.toml"))}


# glaze_lab's hooks (bench scenes, study problem, stability matrix): see lab.py
@hookimpl
def glaze_bench_cases(lab):
    from .lab import bench_cases

    return bench_cases(lab)


@hookimpl
def glaze_study_problems(lab):
    from .lab import dam_break_trials

    return {"dam_break": partial(dam_break_trials, lab)}


@hookimpl
def glaze_stability_scenes(quick, lab):
    from .lab import stability_scenes

    return stability_scenes(lab, quick)
