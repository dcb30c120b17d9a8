"""Example third-party glaze laws: a sticking law, a freezing criterion and an icicle tip law.

Each law is a Warp ``@wp.func`` with the signature the glaze_ice kernel factories expect;
a Stage subclass of ``glaze_ice.StickingStage`` / ``glaze_ice.FreezeStage`` names it (the
sticking law, the criterion), or a ``glaze_ice.freeze.laws.TipLaw`` registered through the
hook ``glaze_freeze_laws`` does (the tip law, chosen by ``tip = "fixed_sponge"`` on
``freeze/heat_balance``), and the factory fuses it into the kernel when the pipeline is
assembled (no cost per step, no kernel edit; docs/freeze-laws.md).
"""

from __future__ import annotations

import warp as wp
from pydantic import Field

from glaze_core import hookimpl
from glaze_ice import FreezeParams, FreezeStage, StickingStage
from glaze_ice.freeze.laws import TipLaw, nothing_waits, takes_any_drop

__version__ = "0.1.0"


@wp.func
def capillary_law(d: wp.vec3, kappa: float, length: float) -> wp.vec3:
    """κ/ℓ·(1 − |d|/2ℓ) along d̂, zero beyond 2ℓ, bounded (and → 0 by symmetry) at d → 0."""
    r = wp.length(d)
    if r >= 2.0 * length:
        return wp.vec3(0.0)
    return (kappa / length) * (1.0 - r / (2.0 * length)) * d / (r + 1.0e-3 * length)


class CapillarySticking(StickingStage):
    """Capillary-bridge sticking: κ/ℓ·(1 − |d|/2ℓ) toward each neighbour within 2ℓ (ℓ = length·r_d)."""

    name = "capillary"
    law = capillary_law


class NucleationParams(FreezeParams):
    H_f: float = Field(333.4, gt=0.0, le=1.0e9, description="heat per unit area to freeze at T_m [J/m²]")
    scale_temperature: float = Field(2.0, gt=0.0, le=100.0,
                                     description="supercooling ΔT₀ that divides the threshold by e [K]")


@wp.func
def nucleation_criterion(cooling: float, T_particle: float, T_air: float, c: wp.vec4) -> int:
    """Freeze when ∫|Qs+Qi|dt ≥ H_f·exp(−(T_m − T)/ΔT₀), c = (H_f, ΔT₀, 0, 0)."""
    supercooling = wp.max(273.15 - T_particle, 0.0)
    if cooling >= c[0] * wp.exp(-supercooling / c[1]):
        return 1
    return 0


class NucleationFreeze(FreezeStage):
    """Heat-balance freezing whose threshold shrinks with supercooling: H_f·exp(−(T_m − T)/ΔT₀)."""

    name = "nucleation"
    Params = NucleationParams
    criterion = nucleation_criterion

    def criterion_constants(self):
        return (self.params.H_f, self.params.scale_temperature, 0.0, 0.0)


SPONGE_ICE = 0.25
"""The fixed-sponge tip's ice fraction [1]: a demonstration value, not a measured one."""


@wp.func
def fixed_sponge_ice(T_w: float, patch: float, m0: float, L_f: float, c_liq: float, c: wp.vec4) -> float:
    """A sponge of fixed ice fraction c[0]: the tip's ice before its next particle is c[0]·m0 [kg], whatever the
    water's temperature T_w and the patch's area (the built-in spongy tip's is c_liq·(T_m − T_w)/L_f·m0)."""
    return c[0] * m0


def fixed_sponge_constants(params, ctx):
    """(SPONGE_ICE, 0, 0, 0)."""
    return (SPONGE_ICE, 0.0, 0.0, 0.0)


FIXED_SPONGE = TipLaw("fixed_sponge", pendant=True, ice=fixed_sponge_ice, takes=takes_any_drop, waits=nothing_waits,
                      constants=fixed_sponge_constants,
                      doc="a tip particle once the patch has frozen SPONGE_ICE·m_0, holding the rest of m_0 as water")


@hookimpl
def glaze_stages():
    return [CapillarySticking, NucleationFreeze]


@hookimpl
def glaze_freeze_laws():
    return [FIXED_SPONGE]


