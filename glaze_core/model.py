"""Strict pydantic base for every config model (core and plugins)."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field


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

# A length or radius (a size, never a coordinate): from a nanometre up to a bound of its own. Below
# a nanometre no grid cell, drop or wall of a scene is meant, and values like 1e-320 (denormal)
# would pass ``gt=0`` only to divide by zero in a kernel or an observer later. The message gives
# the unit: ``radius: Length(10.0) = Field(description="disc radius [m]")`` (a length of at most 10 m;
# also inside a union, ``Length(0.1) | None``).
MIN_LENGTH = 1.0e-9  # [m]


def Length(most: float) -> Any:  # noqa: N802 - used as a type
    """The type of a length in metres, ``MIN_LENGTH`` <= value <= ``most``, refused with the unit named."""

    def in_range(value):
        if isinstance(value, int | float) and not isinstance(value, bool) and not MIN_LENGTH <= value <= most:
            raise ValueError(f"a length must be between {MIN_LENGTH:g} m (1 nm) and {most:g} m, got {value!r} m")
        return value

    return Annotated[float, Field(ge=MIN_LENGTH, le=most), BeforeValidator(in_range)]
