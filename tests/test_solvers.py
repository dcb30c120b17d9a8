"""The core solver (glaze_core.solvers) against a sparse direct solve (scipy) on small random layouts.

Layouts mix unknown, Dirichlet (air / held) and solid cells with fractional face weights, as the pressure
projection (free surface, sub-cell solids) and implicit conduction (held cells and walls) assemble them.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp

from glaze_core.solvers import PRECONDITIONERS, Cycle, make_solver, rows_operator
from glaze_core.solvers.multigrid import Multigrid, chebyshev_weights, hierarchy_shapes

UNKNOWN, DIRICHLET, SOLID = 1, 0, 2


def random_layout(shape, seed, fractional=True, p_dirichlet=0.15, p_solid=0.1, walls_dirichlet=True):
    """(kind per cell, face weights per axis): kinds drawn at random, weights in (0, 1] or 1, 0 at solid cells;
    outside the box is Dirichlet when ``walls_dirichlet``, else solid."""
    rng = np.random.default_rng(seed)
    u = rng.random(shape)
    kind = np.where(u < p_dirichlet, DIRICHLET, np.where(u < p_dirichlet + p_solid, SOLID, UNKNOWN))
    weights = []
    for axis in range(3):
        s = list(shape)
        s[axis] += 1
        w = rng.uniform(0.05, 1.0, s) if fractional else np.ones(s)
        weights.append(w)
    return kind, weights, walls_dirichlet


def assemble(kind, weights, walls_dirichlet, mass, inert=False):
    """Host reference: the list, g rows and the scipy matrix of the stencil form. With ``inert`` every cell is in the
    list and the non-unknowns are decoupled rows (diagonal m, b = 0), as conduction lists its held cells."""
    shape = kind.shape
    cells = np.flatnonzero(kind.ravel() == UNKNOWN).astype(np.int32)
    if inert:
        cells = np.arange(kind.size, dtype=np.int32)
    slot = np.full(kind.size, -1, np.int32)
    slot[cells] = np.arange(len(cells), dtype=np.int32)
    g = np.zeros((len(cells), 6), np.float32)
    rows, cols, vals = [], [], []
    for a, flat in enumerate(cells):
        c = np.unravel_index(flat, shape)
        d = mass
        if kind[c] != UNKNOWN:
            rows.append(a)
            cols.append(a)
            vals.append(mass)
            continue
        for f in range(6):
            axis, side = divmod(f, 2)
            fi = list(c)
            fi[axis] += side
            w = weights[axis][tuple(fi)]
            n = list(c)
            n[axis] += 2 * side - 1
            inside = 0 <= n[axis] < shape[axis]
            nk = kind[tuple(n)] if inside else (DIRICHLET if walls_dirichlet else SOLID)
            if nk == SOLID:
                continue
            d += w
            if nk == UNKNOWN:
                g[a, f] = w
                rows.append(a)
                cols.append(slot[np.ravel_multi_index(n, shape)])
                vals.append(-w)
            else:
                g[a, f] = -w
        rows.append(a)
        cols.append(a)
        vals.append(d if d > 0 else 1.0)
    A = sp.csr_matrix((vals, (rows, cols)), shape=(len(cells), len(cells)))
    return cells, slot, g, A


def device_rows(device, shape, cells, slot, g, mass):
    """The explicit-rows operator of a host layout (``assemble``'s list, slots and g) on ``device``."""
    n = len(cells)
    size = max(n, 1)
    sys = rows_operator(wp.array(np.pad(cells, (0, size - n)), dtype=wp.int32, device=device),
                        wp.array([n], dtype=wp.int32, device=device),
                        wp.array(np.maximum(slot, 0), dtype=wp.int32, device=device),
                        wp.array(np.pad(g, ((0, size - n), (0, 0))), dtype=wp.float32, device=device), shape, device)
    sys.mass.assign(np.array([mass], np.float32))
    return sys


def solve_on_device(device, shape, cells, slot, g, mass, b, preconditioner, x0=None, cycle=None, **cg):
    n = len(cells)
    size = max(n, 1)
    sys = device_rows(device, shape, cells, slot, g, mass)
    opts = {"tolerance": 1e-6, "absolute_tolerance": 0.0, "max_iterations": 500, "refinements": 1} | cg
    solver = make_solver(sys, device, preconditioner, cycle=cycle, **opts)
    solver.b.assign(np.pad(b, (0, size - n)).astype(np.float32))
    if x0 is not None:
        solver.x.assign(np.pad(x0, (0, size - n)).astype(np.float32))
    solver.solve()
    return solver.x.numpy()[:n], solver.stats()


CASES = {
    "pressure, staircase": dict(shape=(7, 6, 5), fractional=False, mass=0.0),
    "pressure, sub-cell weights": dict(shape=(8, 5, 6), fractional=True, mass=0.0),
    "pressure, 2-D": dict(shape=(9, 7, 1), fractional=True, mass=0.0),
    "conduction (held cells)": dict(shape=(6, 7, 5), fractional=True, mass=1.0),
    "conduction (every cell listed)": dict(shape=(6, 7, 5), fractional=True, mass=1.0, inert=True),
}


@pytest.mark.parametrize("preconditioner", PRECONDITIONERS)
@pytest.mark.parametrize("case", list(CASES))
def test_cg_matches_direct_solve(device, case, preconditioner):
    c = CASES[case]
    for seed in range(2):
        kind, weights, walls = random_layout(c["shape"], seed, fractional=c["fractional"])
        cells, slot, g, A = assemble(kind, weights, walls, c["mass"], inert=c.get("inert", False))
        b = np.random.default_rng(10 + seed).standard_normal(len(cells))
        if c.get("inert"):
            b[kind.ravel() != UNKNOWN] = 0.0
        exact = spla.spsolve(A.tocsc(), b)
        x, st = solve_on_device(device, c["shape"], cells, slot, g, c["mass"], b, preconditioner)
        err = np.linalg.norm(x - exact) / np.linalg.norm(exact)
        print(f"\n{case}, {preconditioner}, seed {seed}: {len(cells)} unknowns, {st['iterations']} iterations, "
              f"relative residual {st['relative_residual']:.2e}, error vs scipy {err:.2e}")
        assert st["converged"] == 1
        assert st["relative_residual"] <= 1e-6
        assert err < 1e-4


CYCLES = {
    "jacobi 2/3, 1 sweep, W": Cycle(smoother="jacobi", omega=2 / 3, sweeps=1, shape="W"),
    "chebyshev, 3 sweeps, coarsest 2": Cycle(smoother="chebyshev", sweeps=3, coarsest=2, coarsest_sweeps=4),
    "red-black GS, 2 sweeps": Cycle(smoother="rbgs", omega=1.0, sweeps=2, coarsest_sweeps=3),
    "red-black SOR 1.2, 1 sweep, W": Cycle(smoother="rbgs", omega=1.2, sweeps=1, shape="W", coarsest_sweeps=2),
    "chebyshev with boundary sweeps on every level": Cycle(boundary_sweeps=2, boundary_levels=9),
}


@pytest.mark.parametrize("name", list(CYCLES))
def test_every_cycle_is_a_symmetric_preconditioner_and_converges(device, name):
    """CG needs M⁻¹ symmetric: s·M⁻¹r = r·M⁻¹s for random r, s (float32 round-off apart) and positive, rᵀM⁻¹r > 0;
    and each cycle's MGPCG reaches the direct solve."""
    c = CASES["pressure, sub-cell weights"]
    kind, weights, walls = random_layout((12, 10, 9), 3, fractional=True)
    cells, slot, g, A = assemble(kind, weights, walls, c["mass"])
    n = len(cells)
    sys = device_rows(device, kind.shape, cells, slot, g, c["mass"])
    sys.drop_diagonal()
    mg = Multigrid(sys, device, None, CYCLES[name])
    mg.prepare()
    rng = np.random.default_rng(7)
    r_host, s_host = rng.standard_normal(n), rng.standard_normal(n)
    out = []
    for v in (r_host, s_host):
        r = wp.array(v.astype(np.float32), dtype=wp.float32, device=device)
        z = wp.zeros(n, dtype=wp.float32, device=device)
        mg.apply(r, z)
        out.append(z.numpy().astype(np.float64))
    s_Mr, r_Ms = s_host @ out[0], r_host @ out[1]
    print(f"\n{name}: s·M⁻¹r = {s_Mr:.6g}, r·M⁻¹s = {r_Ms:.6g}, r·M⁻¹r = {r_host @ out[0]:.4g}")
    assert abs(s_Mr - r_Ms) <= 1e-4 * np.sqrt((r_host @ out[0]) * (s_host @ out[1]))
    assert r_host @ out[0] > 0 and s_host @ out[1] > 0
    b = rng.standard_normal(n)
    exact = spla.spsolve(A.tocsc(), b)
    x, st = solve_on_device(device, kind.shape, cells, slot, g, c["mass"], b, "multigrid", cycle=CYCLES[name])
    assert st["converged"] == 1
    assert np.linalg.norm(x - exact) / np.linalg.norm(exact) < 1e-4


def test_chebyshev_weights_minimise_the_smoothed_interval():
    """The Chebyshev weights damp [1/3, 2] by 1/T_k(7/5), better than any one weight repeated (ω = 6/7 is the best
    of those: |1 − ωλ| ≤ 5/7)."""
    lam = np.linspace(1 / 3, 2, 2001)
    for k, bound in ((2, 1 / (2 * 1.4**2 - 1)), (3, 1 / (4 * 1.4**3 - 3 * 1.4))):
        err = np.prod([1 - w * lam for w in chebyshev_weights(k, 1 / 3)], axis=0)
        assert np.max(np.abs(err)) == pytest.approx(bound, rel=1e-9)
        assert np.max(np.abs(err)) < (5 / 7) ** k


def test_cycle_rejects_bad_knobs():
    with pytest.raises(ValueError, match="smoother"):
        Cycle(smoother="sor")
    with pytest.raises(ValueError, match="omega"):
        Cycle(omega=2.0)


def test_hierarchy_halves_long_axes_only():
    assert [s for s, _ in hierarchy_shapes((32, 16, 1))] == [(16, 8, 1), (8, 4, 1), (4, 2, 1)]
    assert hierarchy_shapes((5, 3, 2)) == [((3, 2, 1), (1, 1, 1))]
    assert [s for s, _ in hierarchy_shapes((9, 9, 9))] == [(5, 5, 5), (3, 3, 3)]


def _dam_break_iterations(n: int, preconditioner: str) -> int:
    """Projection iterations of the first (cold) solve of an n³ dam break (a ½×½×1 column), to ‖r‖/‖b‖ ≤ 1e-6."""
    from glaze_core import simulate
    from glaze_flip.presets import flip_document

    doc = flip_document(shape=(n, n, n), cell_size=1.0 / n, dt=2e-3, steps=1, device="cpu",
                        liquid=[((0.0, 0.0, 0.0), (0.5, 0.5, 1.0))], particles_per_axis=1,
                        projection_params={"preconditioner": preconditioner, "tolerance": 1e-6,
                                           "absolute_tolerance": 0.0, "refinements": 0, "max_iterations": 1000})
    sim = simulate(doc)
    sim.step()
    return next(s for s in sim.stages if s.slot == "projection").solver.stats()["iterations"]


def test_multigrid_iterations_stay_flat_while_jacobis_grow():
    """MGPCG's count barely moves from 8³ to 24³ cells while Jacobi-PCG's grows about with n (CPU)."""
    mg = [_dam_break_iterations(n, "multigrid") for n in (8, 24)]
    jac = [_dam_break_iterations(n, "jacobi") for n in (8, 24)]
    print(f"\ndam break 8³ → 24³, iterations to 1e-6: multigrid {mg}, jacobi {jac}")
    assert jac[1] >= 2 * jac[0]
    assert mg[1] / mg[0] < 0.5 * jac[1] / jac[0]
    assert mg[1] <= 12


def test_projection_reads_sub_cell_face_weights(device):
    """With face_weight_* allocated, the projection's operator takes its weights from them: the staircase weights
    (0 on the closed walls, 1 inside) reproduce the unweighted operator, and halving them halves the diagonal."""
    from glaze_core import simulate
    from glaze_flip.fields import FACE_WEIGHT_FIELDS
    from glaze_flip.presets import flip_document

    doc = flip_document(shape=(6, 6, 1), cell_size=0.01, dt=2e-3, steps=1, device=device,
                        liquid=[((0.0, 0.0, 0.0), (0.06, 0.03, 0.01))],
                        cuda_graph=False)  # the operator is changed between steps: no captured graph to replay
    sim = simulate(doc)
    proj = next(s for s in sim.stages if s.slot == "projection")
    shape = sim.state.grid.shape
    stair = []
    for a in range(3):
        fs = tuple(n + (a == d) for d, n in enumerate(shape))
        w = np.ones(fs, np.float32)
        lo = [slice(None)] * 3
        lo[a] = 0
        hi = [slice(None)] * 3
        hi[a] = -1
        w[tuple(lo)] = 0.0  # the closed walls of the box
        w[tuple(hi)] = 0.0
        stair.append(w)
    diag_plain = _diagonal_after_step(sim, proj)
    diags = []
    for scale in (1.0, 0.5):
        weights = [wp.array(scale * w, dtype=wp.float32, device=device) for w in stair]
        for name, w in zip(FACE_WEIGHT_FIELDS, weights, strict=True):
            sim.state.fields[name] = w
        proj.op.wu, proj.op.wv, proj.op.ww = weights  # as if a solid-geometry stage had allocated the fields
        proj.op.weighted = 1
        diags.append(_diagonal_after_step(sim, proj))
    live = diag_plain > 0
    assert live.any()
    np.testing.assert_allclose(diags[0], diag_plain, rtol=1e-6)
    np.testing.assert_allclose(diags[1][live], 0.5 * diag_plain[live], rtol=1e-6)
    assert proj.solver.stats()["converged"] == 1


def _diagonal_after_step(sim, proj):
    sim.step()
    return proj.system.diag.numpy()[:int(proj.count.numpy()[0])].copy()
