"""Simulation state: the allocated fields of one run, as plain Warp arrays."""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import SimulationError
from .fields import FieldSpec
from .grid import Grid
from .scratch import ScratchPool


class State:
    """Plain container of the arrays a pipeline needs.

    Attributes:
        grid: the grid the cell and face fields live on.
        capacity: particle-store capacity (slots), fixed for the run so that emission
            and removal never reallocate.
        particle_count: number of live particles, shape (1,), int32, on the device; live
            particles occupy slots ``[0, particle_count[0])``. Kernels launched over the
            capacity return early for ``tid >= particle_count[0]``.
        fields: name -> array for every allocated field (see ``glaze_core.fields``).
        scratch: the :class:`~glaze_core.scratch.ScratchPool` stages borrow their per-step temporaries
            from in ``setup`` (shared storage, live only during the borrower's step).
        sorter: the :class:`~glaze_core.particles.ParticleSorter` the scheduler runs every
            ``particles.sort_every`` steps (None when off).

    A field is read as an attribute (``state.cell_T``); asking for one that no stage
    declared raises an error naming it.
    """

    def __init__(self, grid: Grid, capacity: int, specs: dict[str, FieldSpec], device: wp.context.Device):
        self.grid = grid
        self.capacity = capacity
        self.device = device
        self.specs = specs
        self.particle_count = wp.zeros(1, dtype=wp.int32, device=device)
        self.fields: dict[str, wp.array] = {}
        self.scratch = ScratchPool(device)
        self.sorter = None  # a glaze_core.particles.ParticleSorter when particles.sort_every > 0
        for name, spec in specs.items():
            shape = spec.shape(grid.shape, capacity)
            arr = wp.zeros(shape, dtype=spec.dtype, device=device)
            if spec.fill != 0.0:
                arr.fill_(int(spec.fill) if spec.dtype in (wp.int32, wp.uint8) else spec.fill)
            self.fields[name] = arr

    def __getattr__(self, name: str) -> wp.array:
        fields = self.__dict__.get("fields", {})
        if name in fields:
            return fields[name]
        raise AttributeError(f"field {name!r} is not allocated in this state: no selected stage or scene declares it "
                             f"(allocated: {', '.join(sorted(fields)) or 'none'})")

    def has(self, name: str) -> bool:
        return name in self.fields

    def set_particles(self, **arrays: np.ndarray) -> None:
        """Host helper for scene builders: put ``n`` particles in slots ``[0, n)``.

        Every keyword is a particle field name with an array of length ``n``; fields
        not given keep their fill value. Raises if ``n`` exceeds the capacity. When the
        pipeline holds ``particle_id`` and none is given, the particles get ids ``0..n-1``
        and ``particle_next_id`` becomes ``n``.
        """
        lengths = {len(a) for a in arrays.values()}
        if len(lengths) > 1:
            raise ValueError(f"particle arrays differ in length: {lengths}")
        n = lengths.pop() if lengths else 0
        if n > self.capacity:
            raise SimulationError(f"scene places {n} particles but particles.capacity is {self.capacity}")
        for name, values in arrays.items():
            if name not in self.fields:
                continue  # the scene knows the field, no stage needs it: not modelled, not paid for
            arr = self.fields[name]
            host = arr.numpy()
            host[:n] = np.asarray(values).reshape(host[:n].shape)
            arr.assign(host)
        self.particle_count.assign(np.array([n], dtype=np.int32))
        if "particle_id" in self.fields and "particle_id" not in arrays:  # ids 0..n-1, the next one n
            self.set_field("particle_id", np.concatenate([np.arange(n), np.full(self.capacity - n, -1)]))
            self.set_field("particle_next_id", np.array([n]))

    def set_field(self, name: str, values: np.ndarray) -> None:
        """Host helper for scene builders: copy a whole field (shape of the field)."""
        if name not in self.fields:
            return
        arr = self.fields[name]
        host = arr.numpy()
        host[...] = np.asarray(values).reshape(host.shape)
        arr.assign(host)

    def live_particles(self, name: str) -> np.ndarray:
        """Host copy of a particle field's live slots (for observers and writers, never per substep)."""
        n = int(self.particle_count.numpy()[0])
        return self.fields[name].numpy()[:n]
