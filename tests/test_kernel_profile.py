"""``glaze_lab.kernels``: which stage launched each kernel and which particle arrays it was given (every device),
and the per-kernel device times (CUDA only)."""

from __future__ import annotations

import warp as wp

from glaze_core import simulate
from glaze_flip.presets import flip_document
from glaze_lab.kernels import _recording_launches, kernel_profile, particle_field_ids


def small_tank(device):
    return simulate(flip_document(shape=(8, 8, 1), cell_size=0.01, dt=4e-3, steps=2, device=device,
                                  liquid=[((0.0, 0.0, 0.0), (0.04, 0.04, 0.01))]))


def test_launches_are_noted_with_their_stage_and_particle_bytes(device):
    sim = small_tank(device)
    live = int(sim.state.particle_count.numpy()[0])
    owner, current = {}, [""]
    with wp.ScopedDevice(sim.device), _recording_launches(particle_field_ids(sim.state), live, owner, current):
        for st in sim.stages:
            current[0] = st.key
            sim._run_stage(st)
    assert wp.launch.__name__ == "launch"  # put back
    # G2P's gather is given x, v (vec3) and phase, in-flight flag (int32) per particle slot
    assert owner["gather_flip"] == (("g2p/flip",), live * (12 + 12 + 4 + 4))
    assert owner["advect_particles"][0] == ("advect/rk",)


def test_kernel_profile_times_kernels_on_cuda_only(device):
    sim = small_tank(device)
    rows = kernel_profile(sim, copy_bw=1e12, substeps=2)
    if not sim.device.is_cuda:
        assert rows == []
        return
    kernels = {r["kernel"]: r for r in rows}
    assert kernels["gather_flip"]["stage"] == "g2p/flip" and kernels["gather_flip"]["bandwidth_B_per_s"] > 0
    assert all(r["us_per_substep"] > 0 and r["launches_per_substep"] > 0 for r in rows)
