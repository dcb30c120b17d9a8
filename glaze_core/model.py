"""Strict pydantic base for every config model (core and plugins)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field


class StrictModel(BaseModel):
    """Unknown keys rejected, no type coercion (a string is never a number), no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                              validate_default=True)


class StageParams(StrictModel):
    """Base of a stage's parameter model. Subclass it and give every field a description
    stating its SI unit and bounds (``Field(gt=..., le=..., description="... [m]")``)."""


# Bounded components for vectors in every model (a file's numbers are data, so vectors are
# bounded per component like scalars): positions within ±10 km of the origin (the grid
# origin's own bound), velocities within ±1 km/s, accelerations within ±1000 m/s².
Coordinate = Annotated[float, Field(ge=-1.0e4, le=1.0e4)]
Speed = Annotated[float, Field(ge=-1.0e3, le=1.0e3)]
AccelerationComponent = Annotated[float, Field(ge=-1.0e3, le=1.0e3)]
Temperature = Annotated[float, Field(gt=150.0, le=2000.0)]
Position = tuple[Coordinate, Coordinate, Coordinate]
Velocity = tuple[Speed, Speed, Speed]
Acceleration = tuple[AccelerationComponent, AccelerationComponent, AccelerationComponent]
