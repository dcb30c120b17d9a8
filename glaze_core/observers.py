"""Step observers: host code run between steps (writers, validators, loggers).

An observer learns about the stages only through their named diagnostics
(:func:`stage_diagnostics`: each stage's ``diagnostics(state)`` dict, e.g.
``latent_released_J`` of a freeze stage, ``diffusivity_m2_s`` of a conduction stage), never
through a stage's attributes or the layout of its private arrays, so that any implementation
of a slot (a third-party one included) works with it; a diagnostic a stage does not publish
is simply absent.
"""

from __future__ import annotations

from typing import ClassVar

from .model import StageParams


def stage_diagnostics(sim, slot: str) -> dict[str, float]:
    """The named diagnostics of the pipeline's ``slot`` stage (the first, if several); ``{}`` when there is none."""
    st = next((s for s in sim.stages if s.slot == slot), None)
    return dict(st.diagnostics(sim.state)) if st is not None else {}


class Observer:
    """Base class of observers.

    ``name`` selects it in ``[[observers]]``; ``Params`` validates its ``params``;
    ``every`` (steps) is how often ``on_step`` runs. Observers may read device arrays
    back (they run between steps, outside any captured graph). ``on_end`` gets the
    run's summary dict and may add to it.
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type[StageParams]] = StageParams

    def __init__(self, params: StageParams):
        self.params = params

    @property
    def every(self) -> int:
        return int(getattr(self.params, "every", 1))

    def on_start(self, sim) -> None:  # noqa: B027
        """Called once before the first step."""

    def on_step(self, sim, step: int) -> None:  # noqa: B027
        """Called after steps that are multiples of ``every`` (and after step 0 = the initial state)."""

    def on_end(self, sim, summary: dict) -> None:  # noqa: B027
        """Called once after the last step."""

    @classmethod
    def summary(cls) -> str:
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
