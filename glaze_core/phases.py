"""Particle phases (paper Fig. 2), stored in ``particle_phase`` as int32.

SUPERCOOLED: liquid below 0 °C; WATER: liquid at or above 0 °C; ICE: frozen, a fixed
boundary for the fluid; SOLID: the branch or another object, never moves.
"""

import warp as wp

SUPERCOOLED = wp.constant(0)
WATER = wp.constant(1)
ICE = wp.constant(2)
SOLID = wp.constant(3)

NAMES = ("supercooled", "water", "ice", "solid")
PHASE_COUNT = len(NAMES)


@wp.func
def is_liquid(phase: wp.int32) -> bool:
    """True for SUPERCOOLED and WATER, the phases FLIP moves."""
    return phase == SUPERCOOLED or phase == WATER


@wp.func
def is_fixed(phase: wp.int32) -> bool:
    """True for ICE and SOLID, the phases that are fixed boundaries of the fluid."""
    return phase == ICE or phase == SOLID
