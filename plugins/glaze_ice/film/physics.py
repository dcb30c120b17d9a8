"""The surface film's formulas and constants (docs/film.md), the one home for them.

Host functions (plain floats, evaluated once at assembly) give the heat transfer coefficient of the object in the
wind and the evaporative loss; ``@wp.func``\\ s give the film's depth-averaged velocity and an element's heat
balance, used by ``film.kernels``. SI units throughout; temperatures in kelvin.
"""

from __future__ import annotations

import math

import warp as wp

from glaze_core.physics import G, T_MELT

MU_WATER = wp.constant(1.79e-3)
"""Dynamic viscosity of water at 0 °C [Pa·s] (CRC Handbook of Chemistry and Physics)."""

MU_AIR = 1.72e-5
"""Dynamic viscosity of air at 0 °C [Pa·s] (CRC Handbook)."""

L_EVAPORATION = 2.501e6
"""Latent heat of evaporation of water at 0 °C [J/kg]."""

R_VAPOUR = 461.5
"""Specific gas constant of water vapour [J/(kg·K)]."""

LEWIS = 0.85
"""Lewis number of water vapour in air near 0 °C, α_air/D_v = 1.87e-5/2.2e-5 [1] (Chilton–Colburn analogy)."""


# --- the flow ------------------------------------------------------------------------------------------------------

@wp.func
def film_velocity(g_t: wp.vec3, tau_t: wp.vec3, h: float, rho: float, mu: float) -> wp.vec3:
    """Depth-averaged velocity [m/s] of a thin film of thickness ``h`` [m] (Nusselt; Myers 2001, AIAA J. 39:211):
    ū = ρ·g_t·h²/(3μ) + τ_t·h/(2μ), no slip at the wall, the air shear ``tau_t`` [Pa] at the free surface; ``g_t``
    [m/s²] gravity's tangential part, ``rho`` [kg/m³], ``mu`` [Pa·s]."""
    return g_t * (rho * h * h / (3.0 * mu)) + tau_t * (h / (2.0 * mu))


def film_speed(h: float, sin_theta: float = 1.0, rho: float = 999.8, mu: float = 1.79e-3) -> float:
    """ū [m/s] of a gravity film of thickness ``h`` [m] on a wall inclined at θ (host; :func:`film_velocity`)."""
    return rho * G * sin_theta * h * h / (3.0 * mu)


# --- heat transfer of the object ----------------------------------------------------------------------------------

def churchill_bernstein(Re: float, Pr: float) -> float:
    """Mean Nusselt number of forced convection across a cylinder (Churchill & Bernstein 1977, J. Heat Transfer
    99:300), for Re·Pr > 0.2: Nu = 0.3 + 0.62·Re^½·Pr^⅓/[1 + (0.4/Pr)^⅔]^¼·[1 + (Re/282000)^⅝]^⅘."""
    if Re <= 0.0:
        return 0.0
    return 0.3 + (0.62 * Re**0.5 * Pr ** (1.0 / 3.0) / (1.0 + (0.4 / Pr) ** (2.0 / 3.0)) ** 0.25
                  * (1.0 + (Re / 282000.0) ** 0.625) ** 0.8)


def churchill_chu(Ra: float, Pr: float) -> float:
    """Mean Nusselt number of natural convection from a horizontal cylinder (Churchill & Chu 1975, Int. J. Heat
    Mass Transfer 18:1049), Ra ≤ 1e12: Nu = {0.60 + 0.387·Ra^⅙/[1 + (0.559/Pr)^(9/16)]^(8/27)}²."""
    return (0.60 + 0.387 * max(Ra, 0.0) ** (1.0 / 6.0) / (1.0 + (0.559 / Pr) ** (9.0 / 16.0)) ** (8.0 / 27.0)) ** 2


def heat_transfer_coefficient(diameter: float, wind_speed: float, T_air: float, medium,
                              T_surface: float = T_MELT) -> float:
    """h_c [W/(m²·K)] of a cylinder of ``diameter`` [m] in air (``medium``: a ``Material`` with the air's density,
    specific heat and conductivity) at ``T_air`` [K] and ``wind_speed`` [m/s], its surface at ``T_surface`` [K]:
    the forced (Churchill–Bernstein) and natural (Churchill–Chu, β = 1/T_film) Nusselt numbers combined as
    (Nu_F³ + Nu_N³)^⅓ (Churchill 1977, AIChE J. 23:10, mixed convection); h_c = Nu·k_a/D."""
    nu = MU_AIR / medium.density
    alpha = medium.diffusivity
    Pr = nu / alpha
    Re = wind_speed * diameter / nu
    T_film = 0.5 * (T_air + T_surface)
    Ra = G * abs(T_surface - T_air) / T_film * diameter**3 / (nu * alpha)
    Nu = (churchill_bernstein(Re, Pr) ** 3 + churchill_chu(Ra, Pr) ** 3) ** (1.0 / 3.0)
    return Nu * medium.conductivity / diameter


def saturation_vapour_density(T: float) -> float:
    """Saturation vapour density over liquid water [kg/m³] at ``T`` [K]: Buck's (1981, J. Appl. Meteor. 20:1527)
    e_s = 611.21·exp((18.678 − t/234.5)·t/(257.14 + t)) Pa (t in °C), over R_v·T."""
    t = T - T_MELT
    e = 611.21 * math.exp((18.678 - t / 234.5) * (t / (257.14 + t)))
    return e / (R_VAPOUR * T)


def evaporative_loss(h_c: float, T_air: float, humidity: float, medium, T_surface: float = T_MELT) -> float:
    """Evaporative heat loss q_e [W/m²] of a wet surface at ``T_surface`` [K] in air at ``T_air`` [K] of relative
    ``humidity`` [1]: L_e·h_m·(ρ_v,sat(T_s) − RH·ρ_v,sat(T_a)), with the Chilton–Colburn mass transfer coefficient
    h_m = h_c/(ρ_a·c_a·Le^⅔) [m/s] (Le = :data:`LEWIS`)."""
    h_m = h_c / (medium.volumetric_heat_capacity * LEWIS ** (2.0 / 3.0))
    return L_EVAPORATION * h_m * (saturation_vapour_density(T_surface) - humidity * saturation_vapour_density(T_air))


# --- an element's balance -----------------------------------------------------------------------------------------

@wp.func
def element_balance(m: float, H: float, A: float, dt: float, h_c: float, q_e: float, G_s: float, T_a: float,
                    T_s: float, L_f: float, c_w: float) -> wp.vec4:
    """One substep of the heat balance of a surface element (docs/film.md; Messinger 1953 with Myers' 2001
    conduction): its film of ``m`` [kg] with enthalpy ``H`` [J] relative to water at T_m, area ``A`` [m²], over
    ``dt`` [s]; ``h_c`` [W/(m²·K)] to the air at ``T_a`` [K], evaporation ``q_e`` [W/m²], conductance ``G_s``
    [W/(m²·K)] to the substrate at ``T_s`` [K]; ``L_f`` [J/kg], ``c_w`` [J/(kg·K)].

    Returns (ice frozen [kg], the film's new enthalpy [J], the surface temperature [K], the heat to the air [J]);
    the heat to the substrate is the rest of what the film gave up, m·L_f + H − (its new enthalpy + (m − ice)·L_f)
    − the heat to the air. Wet (glaze): the loss at T_m, q_m·A·dt, plus the film's own cold −H freezes
    (q_m·A·dt − H)/L_f of it, the film stays at T_m. Dry (rime): when that exceeds m, all freezes and the surface
    temperature T ≤ T_m solves m·(L_f + c_w·(T_d − T)) = A·dt·(h_c·(T − T_a) + q_e + G_s·(T − T_s)), T_d = T_m +
    H/(m·c_w). No water: nothing is exchanged (T_m returned). Warm (the loss at T_m is below the film's own heat):
    no ice, the film keeps H − q_m·A·dt and warms."""
    if m <= 0.0:
        return wp.vec4(0.0, 0.0, T_MELT, 0.0)
    air = (h_c * (T_MELT - T_a) + q_e) * A * dt
    cold = air + G_s * (T_MELT - T_s) * A * dt - H  # the cold the element has for its film at T_m [J]
    if cold <= 0.0:
        return wp.vec4(0.0, -cold, T_MELT - cold / (m * c_w), air)
    if cold < m * L_f:
        return wp.vec4(cold / L_f, 0.0, T_MELT, air)
    T_d = T_MELT + H / (m * c_w)
    k = A * dt
    T = (m * (L_f + c_w * T_d) + k * (h_c * T_a - q_e + G_s * T_s)) / (k * (h_c + G_s) + m * c_w)
    return wp.vec4(m, 0.0, T, k * (h_c * (T - T_a) + q_e))
