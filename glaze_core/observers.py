"""Step observers: host code run between steps (writers, validators, loggers)."""

from __future__ import annotations

from typing import ClassVar

from .model import StageParams


class Observer:
    """Base class of observers.

    ``name`` selects it in ``[[observers]]``; ``Params`` validates its ``params``;
    ``every`` (steps) is how often ``on_step`` runs. Observers may read device arrays
    back (they run between steps, outside any captured graph). ``on_end`` gets the
    run's summary dict and may add to it.
    """

    name: ClassVar[str] = ""
    #: also called after the last step when that step is not a multiple of ``every``
    #: (writers: the final state is always saved)
    final: ClassVar[bool] = False
    Params: ClassVar[type[StageParams]] = StageParams

    def __init__(self, params: StageParams):
        self.params = params

    @property
    def every(self) -> int:
        return int(getattr(self.params, "every", 1))

    def on_start(self, sim) -> None:  # noqa: B027
        """Called once before the first step."""

    def on_step(self, sim, step: int) -> None:  # noqa: B027
        """Called after steps that are multiples of ``every`` (and after step 0 = the initial state,
        and after the last step when ``final`` is set)."""

    def on_end(self, sim, summary: dict) -> None:  # noqa: B027
        """Called once after the last step."""

    @classmethod
    def summary(cls) -> str:
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
