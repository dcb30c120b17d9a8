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
    """A copy of the state at the last passing check, so that a NaN found later can be traced
    to the stage that made it: the steps since are replayed with a finite check after every
    stage. The replay restores the fields and the particle count, not a stage's private
    scratch or counters, so it names the stage that made the NaN when the NaN follows from
    the state (the usual case) and says so when the replay does not reproduce it.

    On a CUDA device with room for a second set of fields (and 1 GiB to spare) the copy
    stays on the device (a device-to-device copy per check, well under a millisecond per
    GiB); otherwise, and on the CPU, it is a host copy in buffers allocated once.
    """

    def __init__(self, state):
        self.state = state
        nbytes = sum(a.capacity for a in state.fields.values())
        dev = state.device
        self.on_device = bool(dev.is_cuda and dev.free_memory > 2 * nbytes + 2**30)
        if self.on_device:
            self.copies = {n: wp.empty_like(a) for n, a in state.fields.items()}
            self.count = wp.empty_like(state.particle_count)
        else:
            self.copies = {n: a.numpy().copy() for n, a in state.fields.items()}
            self.count = np.zeros(1, dtype=np.int32)
        self.step = -1

    def save(self, step: int) -> None:
        st = self.state
        if self.on_device:
            for name, arr in st.fields.items():
                wp.copy(self.copies[name], arr)
            wp.copy(self.count, st.particle_count)
        else:
            for name, arr in st.fields.items():
                np.copyto(self.copies[name], arr.numpy())
            self.count[:] = st.particle_count.numpy()
        self.step = step

    def restore(self) -> None:
        st = self.state
        for name, arr in st.fields.items():
            if self.on_device:
                wp.copy(arr, self.copies[name])
            else:
                arr.assign(self.copies[name])
        if self.on_device:
            wp.copy(st.particle_count, self.count)
        else:
            st.particle_count.assign(self.count)
