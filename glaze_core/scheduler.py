"""The time loop: steps of ``substeps`` substeps, each running every stage in order."""

from __future__ import annotations

import statistics
import time

import warp as wp

from .errors import SimulationError
from .health import FiniteCheck
from .pipeline import Plan, allocate
from .progress import Progress


class Simulation:
    """A run of an assembled pipeline.

    ``step()`` advances by ``simulation.dt`` as ``substeps`` substeps; on CUDA with
    ``cuda_graph`` on (and timing off) the substep is captured once as a CUDA graph and
    replayed. With ``timing`` on, every stage is timed between device synchronisations.
    Observers run after step 0 (the initial state) and then every ``every`` steps; those
    marked ``final`` (the HDF5 writer) also after the last step.
    """

    def __init__(self, plan: Plan, extra_observers=()):
        self.plan = plan
        cfg = plan.config.simulation
        self.config = plan.config
        self.dt = cfg.dt
        self.substeps = cfg.substeps
        self.stages = plan.stages
        self.observers = [*plan.observers, *extra_observers]
        self.device = plan.context.device
        self.state = allocate(plan)
        self.step_index = 0
        self.health = FiniteCheck(self.state)
        self.health.raise_if_bad(f"of the initial state (scene builder {plan.builder.name!r})")
        self.stage_seconds: dict[str, list[float]] = {st.key: [] for st in self.stages}
        self.step_seconds: list[float] = []
        self._graph = None
        self._use_graph = self.device.is_cuda and cfg.cuda_graph and not cfg.timing

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.step_index * self.dt

    def substep(self) -> None:
        """One substep of every stage, Warp launches only (what a CUDA graph captures)."""
        for st in self.stages:
            st.step(self.state)

    def _timed_substep(self) -> None:
        for st in self.stages:
            wp.synchronize_device(self.device)
            t0 = time.perf_counter()
            st.step(self.state)
            wp.synchronize_device(self.device)
            self.stage_seconds[st.key].append(time.perf_counter() - t0)

    def step(self) -> None:
        t0 = time.perf_counter()
        if self.config.simulation.timing:
            for _ in range(self.substeps):
                self._timed_substep()
        elif self._use_graph:
            if self._graph is None:
                with wp.ScopedCapture(device=self.device) as cap:
                    self.substep()
                self._graph = cap.graph
            for _ in range(self.substeps):
                wp.capture_launch(self._graph)
        else:
            with wp.ScopedDevice(self.device):
                for _ in range(self.substeps):
                    self.substep()
        if self.config.simulation.timing:
            wp.synchronize_device(self.device)
            self.step_seconds.append(time.perf_counter() - t0)
        self.step_index += 1

    def check(self) -> None:
        """Between steps: every stage's own check, then NaN/inf in any float field."""
        for st in self.stages:
            st.check(self.state)
        self.health.raise_if_bad(f"after step {self.step_index} (t = {self.time:.6g} s)")

    def run(self, steps: int | None = None, progress: bool | None = None) -> dict:
        """Run ``steps`` steps (default: the config's), calling observers; return a summary dict."""
        total = self.config.simulation.steps if steps is None else steps
        check_every = self.config.simulation.check_every
        bar = Progress(total, self.dt, enabled=progress)
        t_start = time.perf_counter()
        for ob in self.observers:
            ob.on_start(self)
        for ob in self.observers:
            ob.on_step(self, 0)
        try:
            for k in range(1, total + 1):
                self.step()
                if k % check_every == 0 or k == total:
                    self.check()
                for ob in self.observers:
                    if self.step_index % ob.every == 0:
                        ob.on_step(self, self.step_index)
                bar.update(k)
            for ob in self.observers:
                if ob.final and self.step_index % ob.every != 0:
                    ob.on_step(self, self.step_index)  # the last state, off the observer's period
        finally:
            bar.close()
        wp.synchronize_device(self.device)
        wall = time.perf_counter() - t_start
        summary = {"steps": total, "simulated_time_s": self.time, "wall_s": wall, "device": str(self.device),
                   "stage_ms_per_substep": self.stage_timing_ms()}
        if self.step_seconds:
            summary["ms_per_step_median"] = 1e3 * statistics.median(self.step_seconds)
        for st in self.stages:
            for k, v in st.diagnostics(self.state).items():
                summary[f"{st.key}.{k}"] = v
        for ob in self.observers:
            ob.on_end(self, summary)
        return summary

    def stage_timing_ms(self) -> dict[str, float]:
        """Median ms per substep of each stage (empty unless timing was on)."""
        return {k: 1e3 * statistics.median(v) for k, v in self.stage_seconds.items() if v}

