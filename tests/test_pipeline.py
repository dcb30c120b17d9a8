"""Assembly: only the fields a scene needs, the Python builder API, determinism, timing, progress."""

from __future__ import annotations


import numpy as np
import pytest
import warp as wp

from glaze_core import SceneBuilder, SceneBuilderAPI, SimulationError, Stage, hookimpl, simulate
from glaze_core.plugins import Registry, plugin_module
from glaze_core.progress import Progress

from .conftest import small_disc


@wp.kernel
def _drift(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), dx: wp.vec3):
    i = wp.tid()
    if i < count[0]:
        x[i] = x[i] + dx


class Drift(Stage):
    """Moves every particle by a fixed offset (test stage without temperature)."""

    slot = "advect"
    name = "test_drift"
    reads = ("particle_x",)
    writes = ("particle_x",)

    def step(self, state):
        wp.launch(_drift, dim=state.capacity, inputs=[state.particle_x, state.particle_count, wp.vec3(0.001, 0, 0)],
                  device=self.ctx.device)


class Dots(SceneBuilder):
    """Ten particles in a row (test builder)."""

    name = "test_dots"
    provides = ("particle_x",)

    def particle_count(self, ctx):
        return 10

    def build(self, state, ctx):
        state.set_particles(particle_x=np.stack([np.linspace(0.01, 0.05, 10), np.full(10, 0.02),
                                                 np.full(10, 0.005)], axis=1))


def _registry():
    reg = Registry()
    reg.load_entry_points(autoload=False)
    reg.register(plugin_module(glaze_stages=hookimpl(lambda: [Drift]),
                                       glaze_scene_builders=hookimpl(lambda: [Dots])), "testplugin")
    return reg


def test_scene_without_thermal_stage_allocates_no_temperature(device):
    sim = (SceneBuilderAPI(dt=0.1, steps=3, grid=(8, 8, 1), cell_size=0.01, device=device)
           .particles(capacity=16).scene("test_dots").stage("advect", "test_drift").build(registry=_registry()))
    sim.run(progress=False)
    assert set(sim.state.fields) == {"particle_x", "particle_id", "particle_next_id"}  # ids come with particles
    with pytest.raises(AttributeError, match="'cell_T' is not allocated"):
        _ = sim.state.cell_T
    x = sim.state.live_particles("particle_x")
    assert np.allclose(x[:, 0], np.linspace(0.01, 0.05, 10) + 0.003, atol=1e-6)


def test_builder_api_document_equals_file_form():
    api = (SceneBuilderAPI(dt=10.0, steps=2, grid=(8, 8, 1), cell_size=0.0125, device="cpu")
           .scene("disc", radius=0.04, T_disc=283.15, T_boundary=273.15)
           .stage("conduction", "crank_nicolson", tolerance=1e-6))
    doc = api.document()
    assert doc["pipeline"] == [{"slot": "conduction", "impl": "crank_nicolson", "params": {"tolerance": 1e-6}}]
    summary = api.build().run(progress=False)
    assert summary["steps"] == 2


def test_runs_are_deterministic():
    results = []
    for _ in range(2):
        sim = simulate(small_disc(n=16, particles=300, steps=8))
        sim.run(progress=False)
        results.append((sim.state.cell_T.numpy().copy(), sim.state.live_particles("particle_T").copy()))
    assert np.array_equal(results[0][0], results[1][0]) and np.array_equal(results[0][1], results[1][1])


def test_timing_reports_every_stage():
    doc = small_disc(n=16, particles=100, steps=3)
    doc["simulation"]["timing"] = True
    summary = simulate(doc).run(progress=False)
    assert set(summary["stage_ms_per_substep"]) == {"exchange/fourier", "conduction/crank_nicolson"}
    assert all(v > 0 for v in summary["stage_ms_per_substep"].values())
    assert summary["ms_per_step_median"] > 0


def test_substeps_divide_dt():
    doc = small_disc(n=16, steps=2, dt=20.0)
    doc["simulation"]["substeps"] = 4
    sim = simulate(doc)
    assert sim.stages[0].ctx.dt == 5.0
    assert sim.run(progress=False)["simulated_time_s"] == 40.0


class NanDots(Dots):
    """Like Dots, with one NaN position (test builder)."""

    name = "test_nan_dots"

    def build(self, state, ctx):
        super().build(state, ctx)
        x = state.particle_x.numpy()
        x[4, 1] = np.nan
        state.particle_x.assign(x)


def test_nan_in_initial_state_is_named():
    reg = _registry()
    reg.register(plugin_module(glaze_scene_builders=hookimpl(lambda: [NanDots])), "nanplugin")
    api = (SceneBuilderAPI(dt=0.1, steps=3, grid=(8, 8, 1), cell_size=0.01, device="cpu")
           .particles(capacity=16).scene("test_nan_dots").stage("advect", "test_drift"))
    with pytest.raises(SimulationError, match="particle_x.*initial state.*test_nan_dots"):
        api.build(registry=reg)


def test_nan_during_run_is_named():
    sim = simulate(small_disc(n=8, steps=3))
    T = sim.state.cell_T.numpy()
    T[3, 3, 0] = np.nan
    sim.state.cell_T.assign(T)
    with pytest.raises(SimulationError, match=r"cell_T.*after step"):
        sim.run(progress=False)


def test_progress_in_a_log_file_is_a_periodic_line(capsys):
    p = Progress(10, 1.0)  # stderr is captured: not a TTY, so a log: a line every log_every_s and at the end
    p.update(1)
    p.update(5)
    p.close()
    assert capsys.readouterr().err == ""  # 5 of 10 steps, well within the 30 s period
    p = Progress(10, 1.0, log_every_s=0.0, hz=1e9)
    p.update(1)  # the first step (its kernels' compile) is the rates' start: nothing printed yet
    assert capsys.readouterr().err == ""
    p.update(3)
    p.update(10)
    p.close()
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("step 3/10") and lines[-1].startswith("step 10/10") and "\r" not in lines[0]
    p = Progress(10, 1.0, enabled=False, log_every_s=0.0)
    p.update(10)
    assert capsys.readouterr().err == ""
    p = Progress(10, 1.0, enabled=True, hz=1e9)
    p.update(1)
    p.update(5)
    p.close()
    err = capsys.readouterr().err
    assert "step 5/10" in err and "ETA" in err and "t = 5 s" in err


def test_eta_leaves_out_the_first_step_and_follows_a_slowing_rate(monkeypatch):
    """A first step of 100 s (compiling), then 1 step/s for 60 s, then 0.25 step/s: the ETA is the recent rate's."""
    clock = [0.0]
    monkeypatch.setattr("glaze_core.progress.time.perf_counter", lambda: clock[0])
    p = Progress(1000, 1.0, enabled=False, hz=1e9, window_s=30.0)
    clock[0] = 100.0
    p.update(1)
    for k in range(2, 62):
        clock[0] += 1.0
        p.update(k)
    info = p.info(61, clock[0])
    assert info.rate == pytest.approx(1.0) and info.eta_s == pytest.approx(939.0)  # not 1000/160 s
    for k in range(62, 92):
        clock[0] += 4.0
        p.update(k)
    info = p.info(91, clock[0])
    assert info.rate == pytest.approx(0.25, rel=0.05) and info.eta_s == pytest.approx(909 * 4.0, rel=0.05)


def test_a_slow_first_step_says_once_that_kernels_are_compiling(capsys):
    import time

    from glaze_core.progress import COMPILING

    p = Progress(3, 1.0, notice_after_s=0.05)  # a log (stderr captured)
    p.first_step(1)
    time.sleep(0.3)
    p.update(1)
    p.update(2)
    p.update(3)
    p.close()
    err = capsys.readouterr().err
    assert err.count(COMPILING) == 1 and err.index(COMPILING) < err.index("step 3/3"), err
    p = Progress(3, 1.0, notice_after_s=5.0)  # a quick first step: nothing said
    p.first_step(1)
    p.update(1)
    p.close()
    time.sleep(0.05)
    assert COMPILING not in capsys.readouterr().err
    p = Progress(3, 1.0, enabled=False, notice_after_s=0.0)  # progress off: silent
    p.first_step(1)
    time.sleep(0.05)
    p.close()
    assert capsys.readouterr().err == ""


def test_run_reports_progress_to_a_callback():
    seen = []
    sim = simulate(small_disc(steps=4))
    sim.run(progress=False, on_progress=seen.append)
    assert seen and seen[-1].step == 4 and seen[-1].total == 4 and seen[-1].time_s == 40.0
