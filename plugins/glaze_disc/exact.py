"""Exact solution of the heat equation on a disc with a held boundary.

Carslaw & Jaeger (1959), *Conduction of Heat in Solids*, 2nd ed., Oxford, ch. VII (the
infinite circular cylinder, initially at T0, its surface held at T_b); the paper's §4 uses it.

Disc of radius R0, boundary held at T_b, uniform start T0, τ = a·t/R0²:

    u(r, t) = T_b + (T0 − T_b) · Σ_m 2/(α_m J1(α_m)) · J0(α_m r/R0) · exp(−α_m² τ)

with α_m the zeros of J0.
"""

from __future__ import annotations

import numpy as np
from scipy.special import j0, j1, jn_zeros

_ZEROS = jn_zeros(0, 400)


def terms_needed(tau: float) -> int:
    """Series terms for full float64 accuracy at τ (the tail decays like exp(−α_m² τ))."""
    if tau <= 0:
        return len(_ZEROS)
    return int(min(len(_ZEROS), max(8, 6.0 / (np.pi * np.sqrt(tau)) + 1, np.sqrt(40.0 / tau) / np.pi + 2)))


def disc_temperature(r: np.ndarray, t: float, radius: float, diffusivity: float, T0: float, Tb: float) -> np.ndarray:
    """Exact temperature [K] at radii r [m] (array, any shape) and time t [s] > 0."""
    tau = diffusivity * t / radius**2
    a = _ZEROS[: terms_needed(tau)]
    rho = np.clip(np.asarray(r, dtype=np.float64) / radius, 0.0, 1.0)[..., None]
    series = (2.0 / (a * j1(a)) * j0(a * rho) * np.exp(-(a**2) * tau)).sum(axis=-1)
    return Tb + (T0 - Tb) * series
