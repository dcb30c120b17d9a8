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
    """Flags NaN/inf in every float field; ``raise_if_bad`` reads the flags back (one sync)."""

    def __init__(self, state):
        self.state = state
        self.names = [n for n, a in state.fields.items() if a.dtype in (wp.float32, wp.vec3)]
        self.flags = wp.zeros(max(1, len(self.names)), dtype=wp.int32, device=state.device)

    def launch(self) -> None:
        st = self.state
        for slot, name in enumerate(self.names):
            arr = st.fields[name]
            flat = arr.flatten()
            live = 1 if st.specs[name].location == "particle" else 0
            wp.launch(flag_non_finite, dim=flat.shape[0], inputs=[flat, st.particle_count, live, self.flags, slot],
                      device=st.device)

    def raise_if_bad(self, when: str) -> None:
        self.flags.zero_()
        self.launch()
        bad = np.nonzero(self.flags.numpy()[: len(self.names)])[0]
        if len(bad):
            names = ", ".join(self.names[i] for i in bad)
            raise SimulationError(f"non-finite values (NaN or infinity) in field(s) {names} {when}")
