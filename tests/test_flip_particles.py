"""Particle-store compaction (glaze_core.particles); ``device`` runs on every device present (conftest)."""

import numpy as np
import pytest
import warp as wp

from glaze_core.fields import CORE_FIELDS
from glaze_core.grid import Grid
from glaze_core.particles import ParticleCompactor, remove_particle
from glaze_core.state import State



@wp.kernel
def mark_every_third(count: wp.array(dtype=wp.int32), keep: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i < count[0] and i % 3 == 1:
        remove_particle(keep, i)


def make_state(device, capacity=50, with_mass=True):
    specs = {f.name: f for f in CORE_FIELDS
             if f.location == "particle" or f.name.startswith("particles_removed")}
    if not with_mass:
        del specs["particle_mass"]
    return State(Grid((2, 2, 2), 1.0), capacity, specs, wp.get_device(device))


def test_compaction_moves_every_field_in_order_and_counts(device):
    st = make_state(device)
    n = 40
    x = np.stack([np.arange(n), 2 * np.arange(n), 3 * np.arange(n)], axis=1).astype(np.float32)
    st.set_particles(particle_x=x, particle_T=np.arange(n, dtype=np.float32) + 100.0,
                     particle_phase=(np.arange(n) % 4).astype(np.int32),
                     particle_mass=np.full(n, 0.5, dtype=np.float32))
    comp = ParticleCompactor(st)
    wp.launch(mark_every_third, dim=st.capacity, inputs=[st.particle_count, comp.keep], device=device)
    comp.compact()
    survivors = np.array([i for i in range(n) if i % 3 != 1])
    m = len(survivors)
    assert int(st.particle_count.numpy()[0]) == m
    assert int(st.particles_removed.numpy()[0]) == n - m
    assert float(st.particles_removed_mass.numpy()[0]) == pytest.approx(0.5 * (n - m))
    np.testing.assert_array_equal(st.particle_x.numpy()[:m], x[survivors])
    np.testing.assert_array_equal(st.particle_T.numpy()[:m], survivors + 100.0)
    np.testing.assert_array_equal(st.particle_phase.numpy()[:m], survivors % 4)
    # keep is reset: a second compaction with nothing marked changes nothing
    comp.compact()
    assert int(st.particle_count.numpy()[0]) == m
    assert int(st.particles_removed.numpy()[0]) == n - m
    np.testing.assert_array_equal(st.particle_x.numpy()[:m], x[survivors])


def test_compaction_removes_all_and_handles_empty_store(device):
    st = make_state(device, capacity=8, with_mass=False)
    st.set_particles(particle_x=np.ones((8, 3), np.float32))
    comp = ParticleCompactor(st)
    comp.keep.zero_()
    comp.compact()
    assert int(st.particle_count.numpy()[0]) == 0
    assert int(st.particles_removed.numpy()[0]) == 8
    comp.keep.zero_()  # marks on free slots are ignored
    comp.compact()
    assert int(st.particle_count.numpy()[0]) == 0
    assert int(st.particles_removed.numpy()[0]) == 8
