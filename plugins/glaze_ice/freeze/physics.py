"""The freezing stage's formulas and constants, in one home (SI units).

Every kernel of ``glaze_ice.freeze`` (and any other glaze_ice module that needs the same formula) takes these from
here instead of writing them out: the melting point, π and the phase tests come from :mod:`glaze_core.physics`;
this module adds the latent heat of fusion and the heat-balance formulas of paper §3.2.3 (eqs. 9–14).

Each formula is a ``@wp.func`` whose body is the expression the kernels wrote before, operation for operation, so
that using it changes no result bit (``docs/results/2026-12-25-freeze-folder``). Constants are ``wp.constant``: plain
floats on the host, literals of the kernel's float type inside a kernel.

Names (stable; other modules import them):

- :data:`L_FUSION` latent heat of fusion of water [J/kg]; :data:`T_MELT`, :data:`PI`, :data:`G`, the phase tests
  (re-exported from :mod:`glaze_core.physics`);
- :func:`surface_heat_flux` q = h_a·(T_m − T_air) + L_e·h_v·Δρ_v [W/m² of surface], the wetted surface's loss;
- :func:`paper_heat_balance` Qs + Qi = −π·h_a·(T_m − T_air) + Qi [W/m²], eqs. 10–11 as the paper writes them;
- :func:`latent_enthalpy` max(L_f + c_liq·(T − T_m), ½L_f) [J/kg], what turns water at T into ice at T_m;
- :func:`kirchhoff_latent` L_f + (c_liq − c_ice)·(T − T_m) [J/kg], the latent heat freezing releases at T;
- :func:`water_temperature` T_m + (H/m − L_f)/c_liq [K], water of mass m that heat H turns into ice at T_m;
- :func:`particle_mass`, :func:`particle_area` (host): a full particle's mass and surface.
"""

from __future__ import annotations

import math

import warp as wp

from glaze_core.physics import G, PI, T_MELT, is_fixed, is_ice, is_liquid, is_solid

L_FUSION = wp.constant(333.4e3)
"""Latent heat of fusion of water [J/kg] (paper Table 2)."""


@wp.func
def surface_heat_flux(h_a: float, T_air: float, q_vapour: float) -> float:
    """The heat a wetted surface at T_m loses to air at ``T_air`` [K], h_a·(T_m − T_air) + q_vapour [W/m² of
    surface]: eqs. 10–11 over their π, ``h_a`` [W/(m²·K)] and ``q_vapour`` = L_e·h_v·Δρ_v [W/m²] (both k times,
    the time-lapse). Negative: the surface gains heat."""
    return h_a * (T_MELT - T_air) + q_vapour


@wp.func
def paper_heat_balance(h_a: float, T_air: float, Qi: float) -> float:
    """Qs + Qi = −π·h_a·(T_m − T_air) + Qi [W/m²] (eqs. 10–11 as the paper writes them, per unit of a particle's
    cross-section; ``Qi`` = −π·L_e·h_v·Δρ_v precomputed). Negative: the particle loses heat."""
    return -PI * h_a * (T_MELT - T_air) + Qi


@wp.func
def latent_enthalpy(T: float, L_f: float, c_liq: float) -> float:
    """The heat [J/kg] that turns water at ``T`` [K] into ice at T_m, L_f + c_liq·(T − T_m) (Kirchhoff: the
    enthalpy is conserved exactly), at least ½L_f (float32 water far below T_m stays bounded)."""
    return wp.max(L_f + c_liq * (T - T_MELT), 0.5 * L_f)


@wp.func
def kirchhoff_latent(T: float, L_f: float, c_liq: float, c_ice: float) -> float:
    """The latent heat [J/kg] water at ``T`` [K] releases as it freezes into ice at ``T``, L_f + (c_liq − c_ice)·
    (T − T_m) (Kirchhoff's law; at −5 °C 3 % less than L_f)."""
    return L_f + (c_liq - c_ice) * (T - T_MELT)


@wp.func
def water_temperature(m: float, H: float, L_f: float, c_liq: float) -> float:
    """The temperature [K] of ``m`` [kg] of water that ``H`` [J] turns into ice at T_m: T_m + (H/m − L_f)/c_liq."""
    return T_MELT + (H / m - L_f) / c_liq


def particle_mass(density: float, r: float) -> float:
    """A full particle's mass [kg], ρ·4/3·π·r³ (host; ``density`` [kg/m³], ``r`` the particle radius [m])."""
    return density * 4.0 / 3.0 * math.pi * r**3


def particle_area(r: float) -> float:
    """A particle's surface [m²], 4π·r² (host): the area the freezing integral's J/m² are per."""
    return 4.0 * math.pi * r**2


__all__ = ["G", "L_FUSION", "PI", "T_MELT", "is_fixed", "is_ice", "is_liquid", "is_solid", "kirchhoff_latent",
           "latent_enthalpy", "paper_heat_balance", "particle_area", "particle_mass", "surface_heat_flux",
           "water_temperature"]
