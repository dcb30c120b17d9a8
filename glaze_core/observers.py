"""Step observers: host code run between steps (writers, validators, loggers)."""

from __future__ import annotations

from typing import Any, ClassVar

from .model import StageParams
from .statedict import plain_attributes


class Observer:
    """Base class of observers.

    ``name`` selects it in ``[[observers]]``; ``Params`` validates its ``params``;
    ``every`` (steps) is how often ``on_step`` runs. Observers may read device arrays
    back (they run between steps, outside any captured graph). ``on_end`` gets the
    run's summary dict and may add to it.

    Checkpoints: ``state_dict()`` returns what the observer has gathered so far (default:
    every attribute that is plain data — numbers, strings, NumPy arrays, lists/dicts of
    them — such as recorded rows and running sums); a resumed run calls
    ``on_resume(sim, data)`` instead of ``on_start`` and the step-0 ``on_step``: by default
    ``on_start`` (which rebuilds what is derived from the scene) then ``load_state_dict``.
    An observer keeping other values (an open file, an object) overrides these.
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

    def state_dict(self) -> dict[str, Any]:
        """What the observer has gathered so far, as plain data (for a checkpoint)."""
        return plain_attributes(self)

    def load_state_dict(self, data: dict[str, Any]) -> None:
        """Put back what :meth:`state_dict` returned."""
        for k, v in data.items():
            setattr(self, k, v)

    def on_resume(self, sim, data: dict[str, Any]) -> None:
        """Called instead of ``on_start`` (and the step-0 ``on_step``) when a run resumes from a checkpoint."""
        self.on_start(sim)
        self.load_state_dict(data)

    @classmethod
    def summary(cls) -> str:
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
