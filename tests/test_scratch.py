"""The shared scratch pool (glaze_core.scratch): stages share its storage, a misuse is caught, the FLIP stages keep
the contract (a run that poisons every stage's scratch after its step is bit-identical), and the projection's
liquid-cell bound (max_liquid_cells) either gives the same answer or stops the run with an error naming it."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import warp as wp

from glaze_core import SceneBuilderAPI, SimulationError, Stage, hookimpl, simulate
from glaze_core.plugins import Registry, plugin_module
from glaze_core.scratch import ScratchMisuse
from glaze_core.statedict import owned_arrays
from glaze_flip.presets import flip_document

from .test_pipeline import Dots


@wp.kernel
def _count_in_scratch(acc: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32)):
    """The misuse: a running count kept in scratch from one step to the next, and moved into the particles."""
    i = wp.tid()
    if i == 0:
        acc[0] = acc[0] + 1.0
    if i < count[0]:
        x[i] = x[i] + wp.vec3(1.0e-4 * acc[0], 0.0, 0.0)


@wp.kernel
def _overwrite(tmp: wp.array(dtype=wp.float32)):
    tmp[wp.tid()] = 0.0


class ScratchCounter(Stage):
    """Keeps a counter in borrowed scratch across steps (breaks the contract on purpose)."""

    slot = "advect"
    name = "test_scratch_counter"
    reads = ("particle_x",)
    writes = ("particle_x",)

    def setup(self, state):
        self.acc = state.scratch.borrow(self, 1, wp.float32, "acc")

    def step(self, state):
        wp.launch(_count_in_scratch, dim=state.capacity, inputs=[self.acc, state.particle_x, state.particle_count],
                  device=self.ctx.device)


class ScratchUser(Stage):
    """Writes its borrowed scratch before using it, inside one step (keeps the contract)."""

    slot = "exchange"
    name = "test_scratch_user"

    def setup(self, state):
        self.tmp = state.scratch.borrow(self, 4, wp.float32, "tmp")

    def step(self, state):
        wp.launch(_overwrite, dim=4, inputs=[self.tmp], device=self.ctx.device)


class LateBorrower(Stage):
    """Borrows in step() (forbidden: the pool is sealed at assembly)."""

    slot = "conduction"
    name = "test_late_borrower"

    def step(self, state):
        state.scratch.borrow(self, 8, wp.float32, "late")


def _sim(*stages, poison=False, steps=3, device="cpu"):
    reg = Registry()
    reg.load_entry_points(autoload=False)
    reg.register(plugin_module(glaze_stages=hookimpl(lambda: [ScratchCounter, ScratchUser, LateBorrower]),
                               glaze_scene_builders=hookimpl(lambda: [Dots])), "scratchplugin")
    api = (SceneBuilderAPI(dt=0.1, steps=steps, grid=(8, 8, 1), cell_size=0.01, device=device)
           .particles(capacity=16).scene("test_dots"))
    for slot, name in stages:
        api = api.stage(slot, name)
    doc = api.document()
    doc["simulation"]["poison_scratch"] = poison
    return simulate(doc, registry=reg)


def test_two_stages_share_scratch_and_the_pool_holds_the_larger(device):
    sim = _sim(("advect", "test_scratch_counter"), ("exchange", "test_scratch_user"), device=device)
    counter, user = sim.stages
    pool = sim.state.scratch
    assert pool.shared(counter, user)
    assert pool.nbytes < sum(pool.holder_bytes().values()) + 256  # one aligned chunk, not one per stage
    assert not owned_arrays(counter, sim.state)  # borrowed scratch is not checkpointed


def test_scratch_kept_across_steps_is_caught_by_poisoning(device):
    ok = _sim(("advect", "test_scratch_counter"), device=device)
    ok.run(progress=False)
    assert np.isfinite(ok.state.live_particles("particle_x")).all()  # unnoticed without the check...
    bad = _sim(("advect", "test_scratch_counter"), poison=True, device=device)
    with pytest.raises(SimulationError, match="NaN|nan|finite"):
        bad.run(progress=False)  # ...found with it: the counter reads the NaN left after its last step
    shared = _sim(("advect", "test_scratch_counter"), ("exchange", "test_scratch_user"), poison=True, device=device)
    with pytest.raises(SimulationError, match="first written by stage advect/test_scratch_counter"):
        shared.run(progress=False)  # the replay poisons as the run did, so it names the stage


def test_borrowing_in_step_is_refused_naming_the_stage(device):
    sim = _sim(("conduction", "test_late_borrower"), device=device)
    with pytest.raises(SimulationError, match="test_late_borrower.*after the pipeline was assembled"):
        sim.step()
    with pytest.raises(ScratchMisuse):
        sim.state.scratch.borrow("someone", 4, wp.float32)


def _dam(n=8, device="cpu", **projection):
    h = 1.0 / n
    return flip_document(shape=(n, n, n), cell_size=h, dt=2e-3, steps=4, device=device,
                         liquid=[((0.0, 0.0, 0.0), (0.5, 0.5, 1.0))], projection_params=projection,
                         forces={"viscosity": 1.0e-2}, advect_params={"max_speed": 5.0})


def _fields(sim):
    return {k: a.numpy().copy() for k, a in sim.state.fields.items()}


def _same(a, b, device) -> bool:
    """Equal: bitwise on the CPU (deterministic), to rounding on CUDA (float atomics add in any order)."""
    if device == "cpu" or a.dtype.kind not in "f":
        return np.array_equal(a, b, equal_nan=True) if device == "cpu" else np.array_equal(a, b)
    return bool(np.allclose(a, b, rtol=1e-4, atol=1e-6))


def assert_poisoning_changes_nothing(doc, plain, device) -> None:
    """The same run with ``simulation.poison_scratch`` ends with every field as ``plain`` (already run) did."""
    poisoned = copy.deepcopy(doc)
    poisoned["simulation"]["poison_scratch"] = True
    other = simulate(poisoned)
    other.run(progress=False)
    a, b = _fields(plain), _fields(other)
    for k in a:
        assert _same(a[k], b[k], device), k


@pytest.mark.parametrize("pre", ["jacobi", "multigrid"])
def test_flip_stages_keep_the_scratch_contract(pre, device):
    """forces' sweep buffers and the projection's solver share storage, and poisoning every stage's scratch after
    its step changes nothing: no FLIP stage reads scratch it did not write in the same step."""
    doc = _dam(device=device, preconditioner=pre)
    plain = simulate(doc)
    forces, projection = plain.stages[1], plain.stages[2]
    assert forces.sweeps >= 1 and plain.state.scratch.shared(forces, projection)
    kept = owned_arrays(projection, plain.state)  # what a checkpoint saves: the flags and sums, not the vectors
    vectors = [k for k, a in kept.items() if a.size > 1 and k.endswith((".x", ".b", ".r", ".z", ".p", ".t0", ".diag"))]
    assert kept and not vectors, vectors
    plain.run(progress=False)
    assert_poisoning_changes_nothing(doc, plain, device)


def test_liquid_cell_bound_same_answer_or_clear_error(device):
    free = simulate(_dam(device=device))
    free.run(progress=False)
    liquid = int(free.state.grid_liquid_cells.numpy()[0])
    bounded = simulate(_dam(device=device, max_liquid_cells=liquid + 8))
    assert bounded.stages[2].solver.x.shape[0] == liquid + 8
    bounded.run(progress=False)
    a, b = _fields(free), _fields(bounded)
    for k in a:
        assert _same(a[k], b[k], device), k
    short = simulate(_dam(device=device, max_liquid_cells=liquid // 2))
    with pytest.raises(SimulationError, match="max_liquid_cells"):
        short.run(progress=False)


@pytest.mark.parametrize("pre", ["jacobi", "multigrid"])
def test_conduction_borrows_all_but_its_warm_start(pre, device):
    """Conduction's CG vectors b, r, z, p (and the V-cycle's levels) come from the pool, shared with the projection's;
    x, the next substep's warm start, is its own. Poisoning every stage's scratch after its step changes nothing
    in the small glaze scene (every stage on; the conduction CG iterates)."""
    from glaze_ice.lab import glaze_scene

    doc, _ = glaze_scene(8, device, steps=6, particles=200, time_lapse=50.0)
    for st in doc["pipeline"]:
        if st["slot"] == "conduction":
            st["params"]["preconditioner"] = pre
    plain = simulate(doc)
    conduction = next(st for st in plain.stages if st.slot == "conduction")
    projection = next(st for st in plain.stages if st.slot == "projection")
    assert plain.state.scratch.shared(conduction, projection)
    assert "solver.x" in owned_arrays(conduction, plain.state)  # checkpointed: the warm start
    assert not any(k.endswith((".b", ".r", ".z", ".p")) for k in owned_arrays(conduction, plain.state))
    plain.run(progress=False)
    assert conduction.diagnostics(plain.state)["cg_iterations_last"] > 0
    assert_poisoning_changes_nothing(doc, plain, device)
