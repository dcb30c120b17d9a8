"""The one walk over the neighbour bins (glaze_core.neighbours) against a brute-force search on the host."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from glaze_core.grid import Grid
from glaze_core.neighbours import (CUBE, FACES, CellBins, first_neighbour, nearest_fixed_index, next_neighbour)
from glaze_core.gridfuncs import cell_of
from glaze_core.phases import ICE, SOLID, WATER

GRID = Grid(shape=(5, 4, 3), cell_size=0.01, origin=(0.0, 0.0, 0.0))
MOST = 160


@wp.kernel
def record_walk(x: wp.array(dtype=wp.vec3), head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                origin: wp.vec3, inv_h: float, cells: int, seen: wp.array2d(dtype=wp.int32),
                block: wp.array2d(dtype=wp.int32), n_seen: wp.array(dtype=wp.int32)):
    """Every particle the walk around particle i's cell visits, in the order it visits them."""
    i = wp.tid()
    c = cell_of(x[i], origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    n = int(0)
    at = first_neighbour(c, cells, head, nxt)
    while at[1] >= 0:
        if n < seen.shape[1]:
            seen[i, n] = at[1]
            block[i, n] = at[0]
        n += 1
        at = next_neighbour(c, at, cells, head, nxt)
    n_seen[i] = n


@wp.kernel
def record_nearest(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32),
                   nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float, out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    out[i] = nearest_fixed_index(x[i], x, phase, head, nxt, origin, inv_h)


FACE_OFFSETS = [(0, 0, 0), (-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)]
CUBE_OFFSETS = [(k % 3 - 1, (k // 3) % 3 - 1, k // 9 - 1) for k in range(27)]


def particles(n: int = 150, seed: int = 3):
    """Random positions over the grid and a little beyond it (clamped into the edge cells), random phases."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(GRID.origin) - 0.003, np.array(GRID.origin) + np.array(GRID.shape) * GRID.cell_size + 0.003
    x = rng.uniform(lo, hi, size=(n, 3)).astype(np.float32)
    phase = rng.choice([int(WATER), int(ICE), int(SOLID)], size=n).astype(np.int32)
    return x, phase


def host_cells(x):
    q = np.floor((x.astype(np.float64) - np.array(GRID.origin)) / GRID.cell_size).astype(int)
    return np.clip(q, 0, np.array(GRID.shape) - 1)


def binned(x, device):
    state = SimpleNamespace(particle_x=wp.array(x, dtype=wp.vec3, device=device), capacity=len(x),
                            particle_count=wp.array([len(x)], dtype=wp.int32, device=device))
    bins = CellBins(GRID, len(x), device)
    bins.build(state)
    return state, bins


@pytest.mark.parametrize("cells,offsets", [(int(FACES), FACE_OFFSETS), (int(CUBE), CUBE_OFFSETS)],
                         ids=["faces", "cube"])
def test_walk_visits_every_particle_of_the_block_once_in_block_order(device, cells, offsets):
    x, _ = particles()
    state, bins = binned(x, device)
    n = len(x)
    seen = wp.full((n, MOST), -1, dtype=wp.int32, device=device)
    block = wp.full((n, MOST), -1, dtype=wp.int32, device=device)
    n_seen = wp.zeros(n, dtype=wp.int32, device=device)
    wp.launch(record_walk, dim=n, inputs=[state.particle_x, bins.head, bins.next, bins.origin, bins.inv_h, cells,
                                          seen, block, n_seen], device=device)
    seen, block, n_seen = seen.numpy(), block.numpy(), n_seen.numpy()
    cell = host_cells(x)
    shape = np.array(GRID.shape)
    for i in range(n):
        expect, expect_block = [], {}
        for k, o in enumerate(offsets):
            cc = cell[i] + np.array(o)
            if np.all(cc >= 0) and np.all(cc < shape):
                here = np.flatnonzero(np.all(cell == cc, axis=1))
                expect.extend(here.tolist())
                expect_block.update({int(j): k for j in here})
        assert n_seen[i] == len(expect) <= MOST
        got = seen[i, :n_seen[i]]
        assert sorted(got.tolist()) == sorted(expect)  # each particle of the block once, no other
        assert [expect_block[int(j)] for j in got] == block[i, :n_seen[i]].tolist()  # the cursor names its cell
        assert np.all(np.diff(block[i, :n_seen[i]]) >= 0)  # cells in block order


def test_nearest_fixed_index_is_the_nearest_fixed_particle_of_the_cube(device):
    x, phase = particles(seed=5)
    state, bins = binned(x, device)
    out = wp.zeros(len(x), dtype=wp.int32, device=device)
    wp.launch(record_nearest, dim=len(x), inputs=[state.particle_x, wp.array(phase, device=device), bins.head,
                                                  bins.next, bins.origin, bins.inv_h, out], device=device)
    out = out.numpy()
    cell = host_cells(x)
    fixed = np.flatnonzero(phase >= int(ICE))
    for i in range(len(x)):
        near = [j for j in fixed if np.all(np.abs(cell[j] - cell[i]) <= 1)]
        if not near:
            assert out[i] == -1
            continue
        d = np.sum((x[near].astype(np.float64) - x[i]) ** 2, axis=1)
        assert out[i] == near[int(np.argmin(d))]


@pytest.mark.parametrize("advect", [True, False], ids=["advect maintains", "first reader builds"])
def test_bins_are_built_once_per_substep(monkeypatch, advect):
    """Advection, sticking and freeze read one set of bins, built once per substep: by the advection after it
    moves the particles (and once at setup), or, without a stage that moves particles, by the first reader."""
    import copy

    from glaze_core import simulate
    from glaze_core.neighbours import SharedBins

    from .bad_inputs import TINY_BRANCH

    builds = []
    build = SharedBins.build
    monkeypatch.setattr(SharedBins, "build", lambda self, state: (builds.append(1), build(self, state))[1])
    doc = copy.deepcopy(TINY_BRANCH)
    doc.pop("output")
    doc["observers"] = []
    doc["simulation"]["steps"] = 4
    if not advect:
        doc["pipeline"] = [st for st in doc["pipeline"] if st["slot"] != "advect"]
    sim = simulate(doc)
    readers = [s.key for s in sim.stages if s.slot in ("advect", "sticking", "freeze")]
    assert len(readers) == (3 if advect else 2)
    at_setup = len(builds)
    sim.run(progress=False)
    substeps = 4 * sim.config.simulation.substeps
    assert at_setup == (1 if advect else 0)
    assert len(builds) - at_setup == substeps
