"""Sorting the particle store by cell (particles.sort_every): the same physics as unsorted, ids kept, no memory."""

from __future__ import annotations

import copy

import numpy as np

from glaze_core import simulate
from glaze_core.particles import SORT_HOLDER
from glaze_flip.lab import dam_break_scene, reorder_particles
from glaze_lab import cases


def _run(every: int, steps: int = 8, poison: bool = False, device: str = "cpu"):
    doc = copy.deepcopy(dam_break_scene(cases, 8, device).doc)
    doc["particles"]["sort_every"] = every
    doc["simulation"].update(steps=steps, poison_scratch=poison)
    sim = simulate(doc)
    reorder_particles(sim, "shuffled")  # a store far from cell order
    sim.run(progress=False)
    return sim


def _by_id(sim):
    ids = sim.state.live_particles("particle_id")
    o = np.argsort(ids)
    return {k: sim.state.live_particles(k)[o] for k in ("particle_id", "particle_x", "particle_v", "particle_phase")}


def _cell_keys(sim):
    g = sim.state.grid
    c = np.clip(np.floor(sim.state.live_particles("particle_x") / g.cell_size).astype(int), 0, np.array(g.shape) - 1)
    return (c[:, 0] * g.shape[1] + c[:, 1]) * g.shape[2] + c[:, 2]


def test_sort_orders_the_store_and_moves_every_field_alike(device):
    doc = copy.deepcopy(dam_break_scene(cases, 8, device).doc)
    doc["particles"]["sort_every"] = 1
    sim = simulate(doc)
    reorder_particles(sim, "shuffled")
    before = _by_id(sim)
    assert (np.diff(_cell_keys(sim)) < 0).any()
    sim.state.sorter.sort()
    assert (np.diff(_cell_keys(sim)) >= 0).all()  # sorted by cell
    after = _by_id(sim)
    for k in before:  # a pure permutation: every field of every id exactly as before
        assert np.array_equal(before[k], after[k]), k


def test_sorted_run_has_the_same_physics_as_unsorted(device):
    plain, sorted_, poisoned = _run(0, device=device), _run(3, device=device), _run(3, poison=True, device=device)
    a, b, c = _by_id(plain), _by_id(sorted_), _by_id(poisoned)
    assert np.array_equal(a["particle_id"], b["particle_id"])  # the same set of ids: none lost, none made
    assert np.array_equal(a["particle_phase"], b["particle_phase"])
    # order-dependent float32 sums (P2G's atomics) round differently: 8 steps of a 8³ dam break stay within
    # 1e-6 m (h = 0.125 m) and 1e-5 m/s (the flow moves ~0.15 m/s by then)
    assert np.abs(a["particle_x"] - b["particle_x"]).max() < 1e-6
    assert np.abs(a["particle_v"] - b["particle_v"]).max() < 1e-5
    for k in b:  # the sorter keeps the scratch contract: poisoning after it changes nothing (CUDA: to rounding)
        assert np.array_equal(b[k], c[k]) if device == "cpu" else np.allclose(b[k], c[k], atol=1e-6), k
    pool = sorted_.state.scratch
    assert pool.shared(SORT_HOLDER, sorted_.stages[-1])  # the sorter's buffers are the compactor's bytes
    assert pool.nbytes == plain.state.scratch.nbytes  # so sorting costs no memory
