"""Shared helpers of the glaze-ice stages: the ice and liquid mass of a state, and the names the freeze
stage imports from here.

``T_MELT`` and ``GRAVITY`` are ``glaze_core.physics``' ``T_MELT`` and ``G`` (the one home of the physical
constants), re-exported for the freeze stage's modules; new code imports them from ``glaze_core.physics``.
"up" is +y in every glaze-ice stage (a 2-D scene is x-y, one cell thick in z).
"""

from __future__ import annotations

import numpy as np

from glaze_core.phases import ICE, SUPERCOOLED, WATER
from glaze_core.physics import G as GRAVITY
from glaze_core.physics import T_MELT

from .freeze.physics import L_FUSION  # noqa: F401  (re-exported: the one home is freeze.physics)


def ice_mass(state) -> float:
    """The ice of a state [kg]: the ICE particles' mass plus the deposits layer growth holds below a particle's
    mass (``particle_deposit``, when allocated) and the surface film's ice not yet a particle (``particle_film_ice``,
    film/lubrication; host, between steps)."""
    ph = state.live_particles("particle_phase")
    ice = float(state.live_particles("particle_mass").astype(np.float64)[ph == ICE].sum())
    for name in ("particle_deposit", "particle_film_ice"):
        if state.has(name):
            ice += float(state.live_particles(name).astype(np.float64).sum())
    return ice


def liquid_mass(state) -> float:
    """The liquid water of a state [kg]: the liquid particles' mass plus the pendant drops spongy or tube tips hold below a
    particle's mass (``particle_pendant_mass``, when allocated) and the surface film (``particle_film_mass``,
    film/lubrication; host, between steps)."""
    ph = state.live_particles("particle_phase")
    liquid = float(state.live_particles("particle_mass").astype(np.float64)[np.isin(ph, (SUPERCOOLED, WATER))].sum())
    for name in ("particle_pendant_mass", "particle_film_mass"):
        if state.has(name):
            liquid += float(state.live_particles(name).astype(np.float64).sum())
    return liquid


__all__ = ["GRAVITY", "L_FUSION", "T_MELT", "ice_mass", "liquid_mass"]
