"""Finite-value checks of the state, done with kernels and read back between steps."""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from .errors import SimulationError


@wp.kernel
def flag_non_finite(values: wp.array(dtype=Any), live: wp.array(dtype=wp.int32), limit_to_live: int,
                    flags: wp.array(dtype=wp.int32), slot: int):
    """flags[slot] = 1 if any (live, for particle fields) entry is NaN or infinite."""
    i = wp.tid()
    if limit_to_live != 0 and i >= live[0]:
        return
    if not wp.isfinite(values[i]):
        flags[slot] = 1


class FiniteCheck:
    """Flags NaN/inf in every float field (or those of ``names``); ``raise_if_bad`` reads the
    flags back (one sync)."""

    def __init__(self, state, names=None):
        self.state = state
        self.names = [n for n, a in state.fields.items() if a.dtype in (wp.float32, wp.vec3)
                      and (names is None or n in names)]
        self.flags = wp.zeros(max(1, len(self.names)), dtype=wp.int32, device=state.device)

    def launch(self) -> None:
        st = self.state
        for slot, name in enumerate(self.names):
            arr = st.fields[name]
            flat = arr.flatten()
            live = 1 if st.specs[name].location == "particle" else 0
            wp.launch(flag_non_finite, dim=flat.shape[0], inputs=[flat, st.particle_count, live, self.flags, slot],
                      device=st.device)

    def bad(self) -> list[str]:
        """Names of the fields holding a NaN or an infinity now."""
        self.flags.zero_()
        self.launch()
        return [self.names[i] for i in np.nonzero(self.flags.numpy()[: len(self.names)])[0]]

    def raise_if_bad(self, when: str, culprit=None) -> None:
        """Raise naming the non-finite fields; ``culprit(bad_fields)`` may add which stage wrote them first."""
        bad = self.bad()
        if bad:
            blame = culprit(bad) if culprit is not None else ""
            raise SimulationError(f"non-finite values (NaN or infinity) in field(s) {', '.join(bad)} {when}{blame}")


class Rewind:
    """A host copy of the state at the last passing check, so that a NaN found later can be
    traced to the stage that made it: the steps since are replayed with a finite check after
    every stage. The replay restores the fields and the particle count, not a stage's private
    scratch or counters, so it names the stage that made the NaN when the NaN follows from
    the state (the usual case) and says so when the replay does not reproduce it."""

    def __init__(self, state):
        self.state = state
        self.host: dict[str, np.ndarray | None] = {n: None for n in state.fields}
        self.count = 0
        self.step = -1

    def save(self, step: int) -> None:
        for name, arr in self.state.fields.items():
            if self.host[name] is None:
                self.host[name] = arr.numpy().copy()
            else:
                np.copyto(self.host[name], arr.numpy())
        self.count = int(self.state.particle_count.numpy()[0])
        self.step = step

    def restore(self) -> None:
        for name, arr in self.state.fields.items():
            arr.assign(self.host[name])
        self.state.particle_count.assign(np.array([self.count], dtype=np.int32))
