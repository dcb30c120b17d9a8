"""Scene facts: the numbers a scene builder publishes for the stages of its run.

A builder's ``facts()`` returns a :class:`SceneFacts`; the pipeline hands it to every stage
as ``StageContext.scene``. A stage parameter left unset (``rain_rate = None``) then takes
the scene's value, so that one weather description drives emit, freeze and advect alike.
Every fact is optional (``None``: this scene does not publish it), typed, bounded and in
SI units. A plugin whose builder publishes a fact of its own subclasses ``SceneFacts``
and adds a field (with bounds and a unit), rather than passing free-form keys.
"""

from __future__ import annotations

from pydantic import Field
from pydantic.fields import FieldInfo

from .model import StrictModel

Vec3 = tuple[float, float, float]


class SceneFacts(StrictModel):
    """What a scene tells its stages. Unknown names and out-of-range values are rejected."""

    T_air: float | None = Field(None, gt=0.0, le=2000.0, description="air temperature of the scene [K]")
    T_rain: float | None = Field(None, gt=0.0, le=2000.0, description="rain temperature at the emitter [K]")
    rain_rate: float | None = Field(None, ge=0.0, le=1.0e-4,
                                    description="rain rate R, as depth of water per time [m/s], 0..1e-4")
    wind: Vec3 | None = Field(None, description="uniform wind velocity [m/s]")
    time_lapse: float | None = Field(None, ge=1.0, le=1.0e6,
                                     description="storm compression k: the rain flux and every heat flux of the run "
                                                 "are k times the storm's, so its freezing fraction is kept [1]")
    particles_per_axis: int | None = Field(None, ge=1, le=16,
                                           description="particles per cell and axis a block of liquid was seeded "
                                                       "with [1] (each stands for cell volume / ppa^dim)")

    @property
    def lapse(self) -> float:
        """The storm compression k [1] every stage applies: the published ``time_lapse``, or 1 (real time)
        when the scene publishes none. The one default; the one bound check is the field's."""
        return 1.0 if self.time_lapse is None else float(self.time_lapse)

    def resolve(self, key: str, value=None, *, param: str | None = None, default=None):
        """A stage parameter that may be left to the scene: ``value`` if given, else this scene's fact ``key``,
        else ``default``.

        :raises ValueError: naming ``param`` (or ``key``) when none of the three is available.
        """
        if value is not None:
            return value
        published = getattr(self, key)
        if published is not None:
            return published
        if default is not None:
            return default
        raise ValueError(f"parameter {param or key!r} is not given and the scene builder publishes no {key!r}")


def fact_field(key: str, default=None, description: str | None = None) -> FieldInfo:
    """The pydantic field of scene fact ``key`` (its type's bounds and description), for the parameter of a builder
    that publishes that fact or of a stage that may leave it to the scene: the bound is written once, here.
    ``default``: the parameter's (None: unset); ``description``: replaces the fact's."""
    extra = {} if description is None else {"description": description}
    return FieldInfo.merge_field_infos(SceneFacts.model_fields[key], default=default, **extra)
