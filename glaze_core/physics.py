"""The physical constants every plugin shares, in one place (SI units).

Each name is a ``wp.constant``: it reads as a plain Python float on the host and is folded into
a kernel as a literal of the kernel's float type when a ``@wp.kernel`` or ``@wp.func`` uses it,
so replacing a literal written in a kernel by one of these names changes no result bit.

Plugin-specific formulas and constants (a surface heat flux, a latent enthalpy) live in that
plugin's own physics module, which imports these; no module outside a physics home writes
273.15, 9.81 or the digits of π (``tests/test_physics_literals.py``).

The phase tests (``is_liquid``, ``is_fixed``, ``is_ice``, ``is_solid``) are ``@wp.func``\\ s of
:mod:`glaze_core.phases`, re-exported here so that a kernel imports its physics from one module.
"""

from __future__ import annotations

import warp as wp

from .phases import ICE, SOLID, SUPERCOOLED, WATER, is_fixed, is_liquid

T_MELT = wp.constant(273.15)
"""Melting point of ice at 1 atm [K] (0 °C)."""

G = wp.constant(9.81)
"""Standard gravity [m/s²], the magnitude the glaze stages use ("up" is +y)."""

PI = wp.constant(3.14159265358979)
"""π, to the digits the kernels wrote before (float32 rounds it to the same value as math.pi)."""


@wp.func
def is_ice(phase: wp.int32) -> bool:
    """True for ICE (a frozen particle: a fixed boundary of the fluid that may melt)."""
    return phase == ICE


@wp.func
def is_solid(phase: wp.int32) -> bool:
    """True for SOLID (the branch or another object: never moves, never melts)."""
    return phase == SOLID


def celsius(T: float) -> float:
    """A temperature in kelvin as °C, for what people read (logs, plots, errors)."""
    return T - T_MELT


def kelvin(t_celsius: float) -> float:
    """A temperature in °C as kelvin, the unit every array and parameter holds."""
    return t_celsius + T_MELT


__all__ = ["G", "ICE", "PI", "SOLID", "SUPERCOOLED", "T_MELT", "WATER", "celsius", "is_fixed", "is_ice",
           "is_liquid", "is_solid", "kelvin"]
