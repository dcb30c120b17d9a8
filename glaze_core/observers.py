"""Step observers: host code run between steps (writers, validators, loggers).

An observer learns about the stages only through their named diagnostics
(:func:`stage_diagnostics`: each stage's ``diagnostics(state)`` dict, e.g.
``latent_released_J`` of a freeze stage, ``diffusivity_m2_s`` of a conduction stage), never
through a stage's attributes or the layout of its private arrays, so that any implementation
of a slot (a third-party one included) works with it; a diagnostic a stage does not publish
is simply absent.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

from .model import StageParams
from .statedict import plain_attributes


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

    ``paths`` declares the parameters that name files or folders the observer writes,
    ``{param: ("file", (".csv",))}`` or ``{param: ("dir", ())}``: they are checked before
    the run like the output path (writable, right suffix, not a directory, not the scene),
    and :meth:`path` resolves a relative one inside the run's folder (the folder of
    ``output.path``; the working directory when the scene has no ``[output]``), so one
    folder holds everything a run writes.

    Checkpoints: ``state_dict()`` returns what the observer has gathered so far (default:
    every attribute that is plain data — numbers, strings, NumPy arrays, lists/dicts of
    them — such as recorded rows and running sums); a resumed run calls
    ``on_resume(sim, data)`` instead of ``on_start`` and the step-0 ``on_step``: by default
    ``on_start`` (which rebuilds what is derived from the scene) then ``load_state_dict``.
    An observer keeping other values (an open file, an object) overrides these.
    """

    name: ClassVar[str] = ""
    #: also called after the last step when that step is not a multiple of ``every``
    #: (writers: the final state is always saved)
    final: ClassVar[bool] = False
    Params: ClassVar[type[StageParams]] = StageParams
    paths: ClassVar[dict[str, tuple[str, tuple[str, ...]]]] = {}

    def __init__(self, params: StageParams):
        self.params = params
        self.run_dir = Path.cwd()

    def path(self, param: str) -> Path | None:
        """The file or folder parameter ``param`` names, resolved in the run's folder (None if unset)."""
        value = getattr(self.params, param)
        if not value:
            return None
        p = Path(value).expanduser()
        return p if p.is_absolute() else self.run_dir / p

    def existing_outputs(self) -> list[tuple[Path, str]]:
        """The files already there that this run would replace, as ``(path, kind)`` (kinds of
        ``glaze_core.safe_files``): checked before the run, so that a file glaze did not write, or
        another run's preview, stops the run before it starts. Default: the existing files of
        the ``"file"`` parameters of :attr:`paths` (kind by suffix: ``.csv`` a table, ``.png`` an
        image); an observer writing into a folder lists its own."""
        kinds = {".csv": "csv", ".png": "png"}
        out = []
        for param, (kind, _) in self.paths.items():
            p = self.path(param) if kind == "file" else None
            if p is not None and p.suffix.lower() in kinds and os.path.lexists(p):
                out.append((p, kinds[p.suffix.lower()]))
        return out

    def file_rule(self, sim) -> dict:
        """Keyword arguments of ``glaze_core.safe_files.writing`` for a file this observer writes: owned by
        the run (its index), so that another run's file of the same name is not replaced, and the
        run's ``--force``."""
        plan = getattr(sim, "plan", None)
        index = plan.output_path() if plan is not None else None
        return {"owner": str(index) if index is not None else None, "force": bool(getattr(plan, "force", False))}

    @property
    def every(self) -> int:
        return int(getattr(self.params, "every", 1))

    def plan_check(self, builder, stages) -> None:  # noqa: B027
        """Raise ValueError if this observer cannot work with the scene builder and stages
        (called when the pipeline is planned, so the problem is a config error)."""

    def on_start(self, sim) -> None:  # noqa: B027
        """Called once before the first step."""

    def on_step(self, sim, step: int) -> None:  # noqa: B027
        """Called after steps that are multiples of ``every`` (and after step 0 = the initial state,
        and after the last step when ``final`` is set)."""

    def on_end(self, sim, summary: dict) -> None:  # noqa: B027
        """Called once after the last step."""

    def close(self) -> None:  # noqa: B027
        """Called once when the run ends, whether it finished or failed (release files, locks)."""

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
