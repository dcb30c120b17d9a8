"""The freezing stages' parameters and the coefficient presets (``freeze/heat_balance``, ``freeze/threshold``).

``balance``, ``growth`` and ``tip`` name laws (:mod:`glaze_ice.freeze.laws`): any law a plugin registers through
``glaze_freeze_laws``; the built-in ones are listed in each field's description. The checks across them use the
laws' flags, so a third-party law is checked as a built-in one is.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from glaze_core import StageParams
from glaze_core.model import Length

from . import laws
from .physics import L_FUSION, T_MELT


PRESETS = {
    # the paper's Table 2 as printed (L_e = 2.498 J/kg, h_v = 0.05 m/s, H_f = 333.4 "J/m³" read as J/m²)
    "paper": {"h_a": 5.69, "h_v": 0.05, "L_e": 2.498, "delta_rho_v": 1.61e-3, "L_f": L_FUSION, "H_f": 333.4},
    # corrected units: L_e = 2.498e6 J/kg (latent heat of vaporisation at 0 °C; the table's 2.498 is a typo),
    # h_v = h_a/(ρ_a·c_a·Le^(2/3)) ≈ 4.9e-3 m/s (Chilton & Colburn 1934, Ind. Eng. Chem. 26, 1183, Le ≈ 0.86 for
    # water vapour in air), and H_f the particle's own latent heat over its surface, m·L_f/(4π r_d²) [J/m²]
    "physical": {"h_a": 5.69, "h_v": 4.9e-3, "L_e": 2.498e6, "delta_rho_v": 1.61e-3, "L_f": L_FUSION, "H_f": None},
}


LAW_NAME_LENGTH = 64
"""The longest name of a freezing law [characters]."""


class FreezeParams(StageParams):
    preset: Literal["paper", "physical"] = Field("physical", description="source of every coefficient left "
                                                                         "unset (docs/ice.md, Presets)")
    h_a: float | None = Field(None, ge=0.0, le=1.0e4, description="air heat-exchange coefficient h_a [W/(m²·K)]")
    h_v: float | None = Field(None, ge=0.0, le=10.0, description="vapour exchange coefficient h_v [m/s] "
                                                                "(paper: 0.05; Chilton–Colburn ≈ 4.9e-3)")
    L_e: float | None = Field(None, ge=0.0, le=1.0e7, description="latent heat of evaporation L_e [J/kg] "
                                                                 "(paper prints 2.498; water: 2.498e6)")
    delta_rho_v: float | None = Field(None, ge=-1.0, le=1.0, description="vapour density difference Δρ_v [kg/m³]")
    L_f: float | None = Field(None, gt=0.0, le=1.0e7, description="latent heat of fusion L_f [J/kg]")
    rain_rate: float | None = Field(None, ge=0.0, le=1.0e-4, description="R for eq. 13 [m/s]; default: scene")
    wind_speed: float | None = Field(None, ge=0.0, le=200.0, description="V for eq. 13 [m/s]; default: scene "
                                                                          "wind magnitude")
    contact_distance: float = Field(1.25, gt=0.5, le=4.0,
                                    description="attached when a fixed particle is closer than this × 2·r_d [1]")
    convective_melting: bool = Field(True, description="ice takes up h_a·(T_air − T_m) from a warm cell")
    latent_heat_to: Literal["air", "surface_flux"] = Field("air", description="where freezing's latent heat goes")

    def coefficient(self, name: str):
        """The parameter if given, else the preset's value."""
        v = getattr(self, name)
        return PRESETS[self.preset][name] if v is None else v


class HeatBalanceParams(FreezeParams):
    H_f: float | None = Field(None, gt=0.0, le=1.0e9,
                              description="heat per unit area to freeze, eq. 14 [J/m²] (paper prints 333.4 J/m³); "
                                          "unset: the preset's (physical: m·L_f/(4π r_d²))")
    balance: str = Field(
        "particle", max_length=LAW_NAME_LENGTH, description="a balance law (glaze_freeze_laws; docs/freeze-laws.md): whose heat loss fills "
                                "the integral of eq. 14: \"particle\" (the paper: each attached liquid particle's "
                                "own, reset when it detaches) or \"surface\" (the wetted surface's, each fixed "
                                "particle's patch of it, given to the liquid covering it and kept while it is "
                                "liquid; docs/ice.md, Freezing)")
    skin_conduction: bool = Field(
        True, description="balance = \"surface\": the cold a dry patch stores spreads to its neighbours by the "
                          "deposit's and the branch's conduction at the storm's time-lapse (freeze.surface."
                          "SkinConduction); false: each patch keeps its own")
    growth: str = Field(
        "whole", max_length=LAW_NAME_LENGTH, description="a growth law (glaze_freeze_laws); with a surface balance: how the surface's heat "
                             "loss makes ice: \"whole\" (the covering liquid collects it and freezes whole at its "
                             "own m·L_f) or \"layer\" (each wet patch freezes its loss out of the water on it, "
                             "below a particle's mass, and the deposit becomes an ICE particle on the patch at a "
                             "full particle's mass; freeze.layer, docs/ice.md)")

    tip: str = Field(
        "dense", max_length=LAW_NAME_LENGTH, description="a tip law (glaze_freeze_laws); with layer growth: how an icicle's tip lengthens: "
                             "\"dense\" (by a full particle of ice each m_0 its patch freezes), \"spongy\" (Maeno "
                             "et al. 1994: dendrites grow into "
                             "the supercooled pendant drop and hold its water: a new tip particle once the patch has "
                             "frozen φ·m_0, φ = c_liq·(T_m − T_w)/L_f, holding m_0 − φ·m_0 of the drop's water, which "
                             "its later losses freeze, 2r_d straight below the tip; a tip gathers the drops lighter "
                             "than a particle that reach it) or \"tube\" (Makkonen 1988: the tip grows as a hollow "
                             "tube of ice, tube_wall thick and tube_width wide, round the pendant drop, out of the "
                             "drop's heat loss: as \"spongy\", but a new tip particle once the patch has frozen "
                             "4·ρ_i·tube_wall·r_d·A/tube_width (A its patch), so the tip lengthens at "
                             "q·tube_width/(2·ρ_i·L_f·tube_wall); freeze.layer, docs/ice.md)")
    tube_wall: Length(1.0e-2) = Field(1.0e-4,
                             description="tip = \"tube\": the wall thickness δ of the ice tube an icicle's tip grows "
                                         "as [m] (Makkonen 1988: about 0.1 mm)")
    tube_width: Length(0.1) = Field(5.0e-3,
                              description="tip = \"tube\": the width W of that tube, the pendant drop's [m] "
                                          "(Makkonen 1988: about 5 mm)")

    @model_validator(mode="after")
    def _laws_fit(self):
        balance, growth, tip = (laws.lookup("balance", self.balance), laws.lookup("growth", self.growth),
                                laws.lookup("tip", self.tip))
        if growth.layer and not balance.surface:
            raise ValueError(f"growth = {self.growth!r} freezes the wetted surface's heat loss and needs a surface "
                             f"balance such as balance = \"surface\" (got balance = {self.balance!r})")
        if tip.pendant and not growth.layer:
            raise ValueError(f"tip = {self.tip!r} is how layer growth lengthens an icicle and needs a layer growth "
                             f"such as growth = \"layer\" (got growth = {self.growth!r})")
        if tip.pendant and not self.convective_melting:
            raise ValueError(f"tip = {self.tip!r} needs convective_melting = true: the water a tip particle holds "
                             "freezes by that rule, as partly melted ice refreezes, and would stay water without it")
        if 2.0 * self.tube_wall >= self.tube_width:
            raise ValueError(f"tube_wall = {self.tube_wall:g} m is at least half of tube_width = "
                             f"{self.tube_width:g} m: the tip's tube would be solid; give a wall thinner than half "
                             f"the width")
        if growth.layer and self.H_f is not None:
            raise ValueError(f"H_f = {self.H_f:g} has no effect with growth = {self.growth!r}: each wet patch freezes "
                             f"its loss at L_f + c_liq·(T − T_m) per kilogram, not at H_f; leave H_f unset")
        return self


class ThresholdParams(FreezeParams):
    T_freeze: float = Field(T_MELT, gt=150.0, le=300.0,
                            description="an attached liquid particle below this temperature freezes [K]")
