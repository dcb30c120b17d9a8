"""Scene builders: what fills the initial state of a run."""

from __future__ import annotations

from typing import ClassVar

from .facts import SceneFacts
from .model import StageParams
from .stage import StageContext


class SceneBuilder:
    """Base class of scene builders.

    ``name`` selects it (``scene.builder``); ``Params`` validates ``scene.params``;
    ``provides`` lists the fields it initialises (they count as written before the first
    stage when the pipeline is checked); ``build`` fills them on the host, once.
    ``facts()`` publishes the numbers stages need as a :class:`~glaze_core.facts.SceneFacts`
    (``StageContext.scene``).
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type[StageParams]] = StageParams
    provides: ClassVar[tuple[str, ...]] = ()

    def __init__(self, params: StageParams):
        self.params = params

    def particle_count(self, ctx: StageContext) -> int:
        """How many particles ``build`` places (checked against the capacity before allocation)."""
        return 0

    @classmethod
    def refined_params(cls, params: dict, k: int) -> dict:
        """``scene.params`` (raw dict) for the scene refined K times per axis (``glaze_core.refine``):
        unchanged by default (lengths in metres stay); a mass per particle or a count per cell changes."""
        return params

    def facts(self) -> SceneFacts:
        """The scene facts of this scene (none by default)."""
        return SceneFacts()

    def build(self, state, ctx: StageContext) -> None:
        raise NotImplementedError

    @classmethod
    def summary(cls) -> str:
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
