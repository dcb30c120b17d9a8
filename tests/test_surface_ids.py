"""Persistent particle ids (through emission and compaction) and the always-saved final snapshot."""

import copy

import h5py
import numpy as np
import warp as wp

from glaze_core import simulate
from glaze_core.config import read_document
from glaze_core.fields import CORE_FIELDS
from glaze_core.grid import Grid
from glaze_core.particles import ParticleCompactor, assign_new_ids, remove_particle
from glaze_core.phases import SOLID
from glaze_core.state import State

from .conftest import ROOT


@wp.kernel
def mark_odd(count: wp.array(dtype=wp.int32), keep: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i < count[0] and i % 2 == 1:
        remove_particle(keep, i)


def test_ids_survive_compaction_and_new_particles_get_fresh_ones(device):
    specs = {f.name: f for f in CORE_FIELDS if f.location == "particle" or f.name.startswith(("particle_next_id",
                                                                                                "particles_removed"))}
    st = State(Grid((2, 2, 2), 1.0), 32, specs, wp.get_device(device))
    n = 10
    st.set_particles(particle_x=np.arange(3 * n, dtype=np.float32).reshape(n, 3))
    np.testing.assert_array_equal(st.live_particles("particle_id"), np.arange(n))
    comp = ParticleCompactor(st)
    wp.launch(mark_odd, dim=st.capacity, inputs=[st.particle_count, comp.keep], device=device)
    comp.compact()
    np.testing.assert_array_equal(st.live_particles("particle_id"), np.arange(0, n, 2))
    # a stage appends 3 particles: they get ids n, n+1, n+2 (never a removed particle's id)
    old = wp.array(st.particle_count.numpy(), dtype=wp.int32, device=device)
    st.particle_count.assign(st.particle_count.numpy() + 3)
    assign_new_ids(st, old)
    np.testing.assert_array_equal(st.live_particles("particle_id"), [0, 2, 4, 6, 8, n, n + 1, n + 2])
    assert int(st.particle_next_id.numpy()[0]) == n + 3


def test_final_state_is_saved_and_ids_are_unique(tmp_path):
    """A rain run (the particle-only branch) of 7 steps with output every 5 steps saves steps 0, 5 and 7; ids stay unique and stable."""
    doc = copy.deepcopy(read_document(ROOT / "examples" / "branch" / "branch.toml"))
    doc["simulation"].update(steps=7, device="cpu", dt=0.02)
    doc["observers"] = []
    doc["output"] = {"path": str(tmp_path / "r.h5"), "every": 5,
                     "fields": ["particle_x", "particle_phase", "particle_mass"]}
    simulate(doc).run(progress=False)
    with h5py.File(tmp_path / "r.h5") as f:
        assert list(f["steps"][()]) == [0, 5, 7]
        ids = {s: f[f"snapshots/step_{s:06d}/particle_id"][()] for s in (0, 5, 7)}
        x = {s: f[f"snapshots/step_{s:06d}/particle_x"][()] for s in (0, 5, 7)}
        phase0 = f["snapshots/step_000000/particle_phase"][()]
    for s, v in ids.items():
        assert len(np.unique(v)) == len(v), f"step {s}: duplicate ids"
        assert v.min() >= 0
    assert len(ids[7]) > len(ids[0])  # rain fell
    # the branch particles (never moving) keep their ids and positions
    solid = ids[0][phase0 == SOLID]
    where = {int(i): k for k, i in enumerate(ids[7])}
    np.testing.assert_array_equal(x[7][[where[int(i)] for i in solid]], x[0][phase0 == SOLID])
