"""Material properties per particle phase and for the grid medium."""

from __future__ import annotations

from pydantic import Field

from .model import StrictModel


class Material(StrictModel):
    """Thermal properties of one material."""

    density: float = Field(ge=1.0e-3, le=3.0e4, description="mass density ρ [kg/m³]")
    specific_heat: float = Field(ge=1.0, le=1.0e5, description="specific heat capacity c [J/(kg·K)]")
    conductivity: float = Field(ge=1.0e-6, le=1.0e4, description="thermal conductivity k [W/(m·K)]")

    @property
    def diffusivity(self) -> float:
        """Thermal diffusivity a = k/(ρc) [m²/s]."""
        return self.conductivity / (self.density * self.specific_heat)

    @property
    def volumetric_heat_capacity(self) -> float:
        """ρc [J/(m³·K)]."""
        return self.density * self.specific_heat


class Materials(StrictModel):
    """Materials of the particle phases (liquid = supercooled and water, ice, solid) and
    of the grid medium (the air the cells hold). Defaults: water and ice at 0 °C, green
    wood, dry air at 0 °C."""

    liquid: Material = Material(density=999.8, specific_heat=4217.0, conductivity=0.569)
    ice: Material = Material(density=917.0, specific_heat=2050.0, conductivity=2.22)
    solid: Material = Material(density=700.0, specific_heat=2000.0, conductivity=0.2)
    medium: Material = Material(density=1.292, specific_heat=1005.0, conductivity=0.0243)

    def by_phase(self) -> tuple[Material, Material, Material, Material]:
        """Materials indexed by phase code (supercooled, water, ice, solid)."""
        return (self.liquid, self.liquid, self.ice, self.solid)
