"""Rain physics on the host: Marshall–Palmer sizes, Atlas fall speed, the flux distribution.

Units: diameters D in metres here (the empirical formulas take D in mm and are
converted), speeds in m/s, rain rate R in m/s of water depth (25 mm/h = 6.944e-6 m/s).

- Marshall & Palmer (1948): N(D) = N0·exp(−Λ·D), Λ = 4.1·R[mm/h]^−0.21 mm⁻¹,
  N0 = 8000 mm⁻¹ m⁻³ = 8.0e6 m⁻⁴.
- Atlas, Srivastava & Sekhon (1973): v(D) = 9.65 − 10.3·exp(−0.6·D[mm]) m/s (zero below
  D = 0.109 mm).
- Drops crossing a horizontal plane follow the *flux* distribution p(D) ∝ N(D)·v(D): a drop
  of speed v(D) crosses it v(D) times as often per unit time as its concentration N(D) says
  (the integrand of the rain rate, R = π/6·∫D³·N(D)·v(D)dD); drawing sizes from N(D) alone
  would over-represent small, slow drops.
"""

from __future__ import annotations

import math

import numpy as np

MM_PER_H = 1.0 / 3.6e6  # 1 mm/h in m/s


def marshall_palmer_slope(rain_rate: float) -> float:
    """Λ [1/m] of Marshall–Palmer for a rain rate [m/s]."""
    r_mmh = max(rain_rate / MM_PER_H, 1.0e-6)
    return 4.1 * r_mmh ** -0.21 * 1.0e3


def atlas_speed(D: np.ndarray) -> np.ndarray:
    """Terminal fall speed [m/s] of drops of diameter D [m] (Atlas et al. 1973), ≥ 0."""
    return np.maximum(9.65 - 10.3 * np.exp(-0.6 * np.asarray(D) * 1.0e3), 0.0)


class FluxDistribution:
    """p(D) ∝ exp(−Λ D)·v(D) on [D_min, D_max], tabulated for inverse-CDF sampling."""

    def __init__(self, slope: float, D_min: float, D_max: float, n: int = 4096):
        self.slope, self.D_min, self.D_max = slope, D_min, D_max
        D = np.linspace(D_min, D_max, n)
        pdf = np.exp(-slope * (D - D_min)) * atlas_speed(D)
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (pdf[1:] + pdf[:-1]) * np.diff(D))])
        if cdf[-1] <= 0.0:
            raise ValueError("the flux distribution is empty on [D_min, D_max] (every drop there has zero fall speed)")
        self.D, self.pdf, self.cdf = D, pdf / cdf[-1], cdf / cdf[-1]

    def inverse_table(self, k: int = 1024) -> np.ndarray:
        """D [m] at k equally spaced CDF levels 0..1 (linear interpolation between them on the device)."""
        u = np.linspace(0.0, 1.0, k)
        return np.interp(u, self.cdf, self.D)

    def moment(self, p: float) -> float:
        """E[D^p] [m^p] under the flux distribution."""
        return float(np.trapezoid(self.pdf * self.D**p, self.D))

    def mean_drop_mass(self, density: float) -> float:
        """Mean mass [kg] of a drop crossing the emitter."""
        return density * math.pi / 6.0 * self.moment(3.0)

    def mean_fall_speed_mass_weighted(self) -> float:
        """Mass-weighted mean fall speed [m/s] of the rain field (liquid water content W = ρR/this)."""
        D = self.D
        wN = self.pdf / np.maximum(atlas_speed(D), 1e-9) * D**3  # N(D) D^3 (number density x mass)
        return float(np.trapezoid(wN * atlas_speed(D), D) / np.trapezoid(wN, D))


def implied_rain_rate(N0: float, slope: float, D_min: float, D_max: float) -> float:
    """Rain rate [m/s] that Marshall–Palmer (N0 [m⁻⁴], Λ [1/m]) with Atlas speeds implies."""
    D = np.linspace(D_min, D_max, 4096)
    return float(np.trapezoid(math.pi / 6.0 * D**3 * N0 * np.exp(-slope * D) * atlas_speed(D), D))


def jones_flux(rain_rate: float, wind_speed: float) -> float:
    """Eq. 13 / Jones (1998): precipitation flux w [kg m⁻² s⁻¹], R given in m/s, V in m/s."""
    R = rain_rate / MM_PER_H
    return 1.0e-3 * math.sqrt((R / 3.6) ** 2 + (0.067 * R**0.846 * wind_speed) ** 2)


def jones_thickness_rate(rain_rate: float, wind_speed: float, ice_density: float = 900.0) -> float:
    """Jones (1998) radial ice growth dR/dt = w/(π ρ_ice) [m/s], all impinging water frozen."""
    return jones_flux(rain_rate, wind_speed) / (math.pi * ice_density)
