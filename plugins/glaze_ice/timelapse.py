"""The storm time-lapse: compress hours of freezing rain into seconds and keep its regime.

Makkonen (2000, Phil. Trans. R. Soc. A 358:2913) writes the ice accretion rate as
dM/dt = α1·α2·α3·w·A; the accretion efficiency α3 is the *freezing fraction*

    n = (heat removed at the surface) / (L_f × impinging water flux) = −(Qs + Qi) / (L_f·w),

with n ≥ 1 dry growth (every impinging drop freezes) and n < 1 wet growth (glaze: the
fraction 1 − n runs off and feeds icicles). Qs, Qi are the sensible and evaporative heat
fluxes of the paper's eqs. 10–11 and w the impinging water flux of eq. 13 (Jones 1998),
both per unit projected area.

A time-lapse by k (the scene's ``time_lapse`` fact, ``scene.params.time_lapse``) makes one
simulated second stand for k seconds of the storm *for every supply and heat process at
once*:

- ``emit``: the rain mass flux is k·ρ_w·R (drop sizes stay those of R);
- ``freeze``: the surface fluxes Qs, Qi (and the convective melting flux) are k times
  larger, H_f is the physical one; so are Qf = k·L_f·w in its diagnostics;
- ``exchange/fourier``: every particle ↔ cell conductance is k·g;
- ``conduction``: the diffusivity is k·a.

Then n = k·(−(Qs+Qi)) / (k·L_f·w) is the uncompressed storm's, and every thermal time
(attached time to freeze, a drop's relaxation to the air, diffusion across a cell) is 1/k
of the storm's. What is *not* compressed is the motion of the water: gravity, drag,
film flow and sticking keep their physical speeds. The film therefore carries k times the
storm's water: a Nusselt film is k^(1/3) times thicker and drains no faster, so where
along the surface the water freezes (not how much) differs from the storm's; the ice mass,
the freezing fraction and wet vs dry growth are the storm's.
"""

from __future__ import annotations

import math

from glaze_core.physics import T_MELT

from .rain import jones_flux


def surface_heat_flux(T_air: float, h_a: float, L_e: float, h_v: float, delta_rho_v: float,
                      T_surface: float = T_MELT) -> float:
    """Qs + Qi [W/m², per unit projected area, < 0 = cooling] of a surface at T_surface
    (eqs. 10–11): −π·h_a·(T_surface − T_air) − π·L_e·h_v·Δρ_v."""
    return -math.pi * h_a * (T_surface - T_air) - math.pi * L_e * h_v * delta_rho_v


def freezing_fraction(T_air: float, rain_rate: float, wind_speed: float, h_a: float, L_e: float, h_v: float,
                      delta_rho_v: float, L_f: float) -> float:
    """Makkonen's n = −(Qs+Qi)/(L_f·w) [1] of the uncompressed storm (R [m/s], V [m/s])."""
    w = jones_flux(rain_rate, wind_speed)
    if w <= 0.0:
        return math.inf
    return -surface_heat_flux(T_air, h_a, L_e, h_v, delta_rho_v) / (L_f * w)
