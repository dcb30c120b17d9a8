"""Per-kernel device time of a running simulation, for ``glaze bench``'s roofline table (CUDA only).

``kernel_profile(sim, copy_bw)`` runs a few eager substeps stage by stage under Warp's activity timer
(``wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)``: CUDA events around every kernel, no CUDA graph), while
``wp.launch`` is wrapped to note, for every kernel, the stage that launched it and the particle fields it was
given (the state's arrays of location "particle"; scratch is not counted). A kernel is named by its key (the
timer's name less the module hash), its launches from several stages added together. For each kernel it
reports launches and µs per substep, and the particle bytes it touched: live particles × item size of each
such field, once per launch whether the kernel reads it, writes it or both — a lower bound of the particle
traffic (grid arrays and scratch are not counted), so the GB/s it gives against the copy bandwidth is a lower
bound of the kernel's achieved bandwidth, exact only for a kernel that streams each particle field once.
Warp's own kernels (scans, sorts, copies) are listed by name, with no stage and no bytes.
"""

from __future__ import annotations

import re
from collections import defaultdict
from contextlib import contextmanager


HASH_SUFFIX = re.compile(r"_[0-9a-f]{8}$")


def _live(sim) -> int:
    return int(sim.state.particle_count.numpy()[0])


def particle_field_ids(state) -> set[int]:
    """``id`` of every particle field array the state holds (``specs[name].location == "particle"``)."""
    return {id(a) for name, a in state.fields.items() if state.specs[name].location == "particle"}


@contextmanager
def _recording_launches(fields: set[int], live: int, owner: dict, current: list):
    """``wp.launch`` wrapped for the block: ``owner[kernel key] = (stages that launched it, particle bytes of its
    largest launch)``; ``fields``: the ids of the particle field arrays (``particle_field_ids``)."""
    import warp as wp

    real = wp.launch

    def recording(kernel, dim, inputs=(), outputs=(), *args, **kwargs):
        out = real(kernel, dim, inputs, outputs, *args, **kwargs)
        key = getattr(kernel, "key", None)
        if key is not None:
            arrays = {id(a): a for a in (*inputs, *outputs) if id(a) in fields}
            nbytes = sum(live * wp.types.type_size_in_bytes(a.dtype) for a in arrays.values())
            stages, most = owner.get(key, ((), 0))
            owner[key] = (stages if current[0] in stages else (*stages, current[0]), max(most, nbytes))
        return out

    wp.launch = recording
    try:
        yield
    finally:
        wp.launch = real


def kernel_profile(sim, copy_bw: float | None, substeps: int = 3, top: int = 30) -> list[dict]:
    """The ``top`` kernels by device time over ``substeps`` eager substeps (after the bench's timed steps), each
    ``{"stage", "kernel", "launches_per_substep", "us_per_substep", "particle_bytes_per_substep",
    "bandwidth_B_per_s", "fraction_of_copy"}``; ``[]`` off CUDA (Warp's timer sees CUDA activity only)."""
    import warp as wp

    if not sim.device.is_cuda:
        return []
    owner: dict[str, tuple[tuple[str, ...], int]] = {}
    current = [""]
    with wp.ScopedDevice(sim.device), _recording_launches(particle_field_ids(sim.state), _live(sim), owner, current):
        for st in sim.stages:  # a first pass outside the timer: every kernel loaded and noted
            current[0] = st.key
            sim._run_stage(st)
        wp.synchronize_device(sim.device)
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
        for _ in range(substeps):
            for st in sim.stages:
                current[0] = st.key
                sim._run_stage(st)
        results = wp.timing_end()
    time_ms: dict[str, float] = defaultdict(float)
    count: dict[str, int] = defaultdict(int)
    for r in results:  # "forward kernel <key>_<8 hex digits of the module hash>"
        name = HASH_SUFFIX.sub("", r.name.removeprefix("forward kernel "))
        time_ms[name] += r.elapsed
        count[name] += 1
    rows = []
    for name, ms in sorted(time_ms.items(), key=lambda kv: -kv[1]):
        stages, nbytes = owner.get(name, ((), 0))
        seconds = 1e-3 * ms / substeps
        moved = nbytes * count[name] / substeps
        rate = moved / seconds if moved and seconds > 0 else None
        rows.append({"stage": ", ".join(stages), "kernel": name, "launches_per_substep": count[name] / substeps,
                     "us_per_substep": 1e6 * seconds, "particle_bytes_per_substep": moved,
                     "bandwidth_B_per_s": rate, "fraction_of_copy": rate / copy_bw if rate and copy_bw else None})
    return rows[:top]
