"""The stage contract.

A stage implementation fills one *slot* of the time step (``exchange``, ``conduction``,
``emit``, ``p2g``, ``forces``, ``projection``, ``g2p``, ``advect``, ``sticking``,
``freeze``, ...). It is a subclass of :class:`Stage` with:

- ``slot`` and ``name`` (class attributes; ``(slot, name)`` is unique among all plugins),
- ``Params``: a :class:`~glaze_core.model.StageParams` model of its parameters,
- ``reads`` and ``writes``: the field names it uses (see ``glaze_core.fields``); an
  instance may narrow or widen them in ``__init__`` from its parameters,
- ``requires``: ``"slot/name"`` of stages that must be in the same pipeline (a pairing:
  ``p2g/apic`` needs ``g2p/apic``, whose affine fields it reads back); checked at assembly,
  the error naming the pipeline entry,
- ``replaces``: slots whose work the stage does itself (a fused kernel: ``advect/rk`` with
  ``gather = "flip"`` does G2P's); a pipeline that also holds a stage in such a slot is refused
  at assembly, the error naming both entries; an instance may set it in ``__init__``,
- ``setup(state)``: called once at assembly, after allocation: allocate scratch arrays,
  build kernels, precompute constants (host work is allowed here). Temporaries that live
  only inside one ``step()`` are borrowed from the shared pool instead,
  ``state.scratch.borrow(self, shape, dtype, name)`` (``glaze_core.scratch``: the stages
  share those bytes; contents undefined at the start of each step, not checkpointed),
- ``step(state)``: one substep of work, **Warp launches only** (no host read-back, no
  allocation, no Python loop over particles), so that a whole substep can be captured
  in a CUDA graph and the same code runs on ``cpu`` and ``cuda``,
- optionally ``diagnostics(state)``: named host-side numbers (solver residual, energy,
  the diffusivity it conducts with...) read between steps by observers
  (``glaze_core.observers.stage_diagnostics``), never inside a step; each name carries its
  unit (``_J``, ``_m2_s``, ``_K``),
- optionally ``check(state)``: raise :class:`~glaze_core.errors.SimulationError` if the
  stage flagged a problem on the device (store overflow, solver failure); the scheduler
  calls it between steps, every ``simulation.check_every`` steps.
- ``state_dict(state)`` / ``load_state_dict(data, state)``: what the stage carries from one
  substep to the next beyond the state's fields, for exact checkpoints. The default saves
  and restores every Warp array the stage owns (attributes, and arrays inside the helper
  objects, dicts and lists it keeps; see ``glaze_core.statedict``): RNG counters, mass
  accounts, solver warm starts. A stage that also keeps *host* values that change during
  a run overrides both, adding its plain values (numbers, strings, NumPy arrays, lists or
  dicts of them) to ``super().state_dict(state)`` and popping them before
  ``super().load_state_dict``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import warp as wp

from .facts import SceneFacts
from .grid import Grid
from .materials import Materials
from .model import StageParams
from .statedict import arrays_to_host, assign_arrays, owned_arrays


@dataclass(frozen=True)
class StageContext:
    """What a stage knows about the run at assembly.

    ``dt``: the substep length [s] (fixed for the run); ``particle_radius`` [m];
    ``capacity``: particle-store slots; ``seed``: the run's base seed (a stage derives
    its own stream from it and its index); ``scene``: the :class:`~glaze_core.facts.SceneFacts`
    the scene builder publishes (rain rate, air temperature...) for stages that need them.
    """

    grid: Grid
    device: wp.context.Device
    dt: float
    capacity: int
    particle_radius: float
    materials: Materials
    seed: int
    index: int = 0
    scene: SceneFacts = field(default_factory=SceneFacts)


class Stage:
    """Base class of stage implementations (see the module docstring for the contract)."""

    slot: ClassVar[str] = ""
    name: ClassVar[str] = ""
    Params: ClassVar[type[StageParams]] = StageParams
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    requires: ClassVar[tuple[str, ...]] = ()
    replaces: tuple[str, ...] = ()

    def __init__(self, params: StageParams, ctx: StageContext):
        self.params = params
        self.ctx = ctx

    @classmethod
    def refined_params(cls, params: dict, k: int) -> dict:
        """This stage's parameters (a config's raw dict) for the scene refined K times per axis
        (``glaze_core.refine``): unchanged by default; a stage with a count per drop, a mass per particle
        or a bound in cells overrides it."""
        return params

    def setup(self, state) -> None:  # noqa: B027 - optional hook with a no-op default
        """Allocate scratch and precompute, once, after the state is allocated."""

    def step(self, state) -> None:
        """Advance by one substep of ``ctx.dt`` with Warp launches only."""
        raise NotImplementedError(f"stage {self.slot}/{self.name} does not implement step()")

    def diagnostics(self, state) -> dict[str, float]:
        """Host-side figures for observers (called between steps, may read back)."""
        return {}

    def check(self, state) -> None:  # noqa: B027
        """Raise SimulationError for a problem the stage flagged on the device (between steps)."""

    def state_dict(self, state) -> dict[str, Any]:
        """Host copy of what the stage carries across substeps beyond ``state``'s fields (between steps)."""
        return arrays_to_host(owned_arrays(self, state))

    def load_state_dict(self, data: dict[str, Any], state) -> None:
        """Put back what :meth:`state_dict` returned (after ``setup``, before the next step)."""
        assign_arrays(owned_arrays(self, state), data, f"stage {self.key}")

    @classmethod
    def summary(cls) -> str:
        """First line of the class docstring."""
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""

    @property
    def key(self) -> str:
        return f"{self.slot}/{self.name}"
