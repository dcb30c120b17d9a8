"""Strict pydantic base for every config model (core and plugins)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """Unknown keys rejected, no type coercion (a string is never a number), no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                              validate_default=True)


class StageParams(StrictModel):
    """Base of a stage's parameter model. Subclass it and give every field a description
    stating its SI unit and bounds (``Field(gt=..., le=..., description="... [m]")``)."""
