"""The time loop: steps of ``substeps`` substeps, each running every stage in order.

Run-time faults are named (:class:`~glaze_core.errors.SimulationError`, exit status 3):
a stage that raises is reported as ``stage slot/impl raised ...``, an observer likewise;
a NaN or infinity found by a check names the first stage whose output became
non-finite (the steps since the last passing check are replayed with a check after
every stage, see :class:`~glaze_core.health.Rewind`). The state is checked before every
observer call, so no snapshot holding a NaN is written, and observers are closed on
any exit, so the snapshots written so far are kept.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import warp as wp

from .errors import GlazeError, StageFault, named_fault
from .health import FiniteCheck, Rewind
from .interrupts import shielded
from .particles import SORT_HOLDER
from .pipeline import Plan, allocate
from .progress import Progress, ProgressInfo


class Simulation:
    """A run of an assembled pipeline.

    ``step()`` advances by ``simulation.dt`` as ``substeps`` substeps; on CUDA with
    ``cuda_graph`` on (and timing off) the substep is captured once as a CUDA graph and
    replayed. With ``timing`` on, every stage is timed between device synchronisations.
    Observers run after step 0 (the initial state) and then every ``every`` steps. A run
    restored from a checkpoint (``glaze_core.checkpoint.restore``) continues after the
    checkpoint's step, its observers resumed with ``on_resume``.
    Observers marked ``final`` (the HDF5 writer) also after the last step.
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
        self.resume_states: dict[int, dict] | None = None  # set by glaze_core.checkpoint.restore
        self.health = FiniteCheck(self.state)
        self.health.raise_if_bad(f"of the initial state (scene builder {plan.builder.name!r})")
        self.rewind = Rewind(self.state)
        self.rewind.save(0)
        self.stage_seconds: dict[str, list[float]] = {st.key: [] for st in self.stages}
        self.step_seconds: list[float] = []
        self._graph = None
        self._use_graph = self.device.is_cuda and cfg.cuda_graph and not cfg.timing
        self._poison = cfg.poison_scratch

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.step_index * self.dt

    def _run_stage(self, st) -> None:
        try:
            st.step(self.state)
            if self._poison:
                self.state.scratch.poison(st)  # its scratch is dead after its step (glaze_core.scratch)
        except GlazeError:
            raise
        except Exception as exc:
            raise StageFault(f"stage {st.key}", exc) from exc

    def substep(self) -> None:
        """One substep of every stage, Warp launches only (what a CUDA graph captures)."""
        for st in self.stages:
            self._run_stage(st)

    def _timed_substep(self) -> None:
        for st in self.stages:
            wp.synchronize_device(self.device)
            t0 = time.perf_counter()
            self._run_stage(st)
            wp.synchronize_device(self.device)
            self.stage_seconds[st.key].append(time.perf_counter() - t0)

    def _sort(self, step_index: int) -> None:
        """Every ``particles.sort_every`` steps: the store sorted by cell (launches only, between steps)."""
        sorter = self.state.sorter
        if sorter is not None and step_index % self.config.particles.sort_every == 0:
            with wp.ScopedDevice(self.device):
                sorter.sort()
            if self._poison:
                self.state.scratch.poison(SORT_HOLDER)

    def step(self) -> None:
        t0 = time.perf_counter()
        self._sort(self.step_index)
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

    def check(self, rewind_point: bool = True) -> None:
        """Between steps: every stage's own check, then NaN/inf in any float field (naming the
        stage that made it); a passing check at a ``rewind_point`` (every ``check_every``
        steps) is the new point a NaN is traced back from."""
        for st in self.stages:
            st.check(self.state)
        self.health.raise_if_bad(f"after step {self.step_index} (t = {self.time:.6g} s)", self._culprit)
        if rewind_point:
            self.rewind.save(self.step_index)

    def _culprit(self, bad: list[str]) -> str:
        """Replay from the last passing check with a finite check after every stage: who wrote NaN first."""
        start, end = self.rewind.step, self.step_index
        self.rewind.restore()
        checks = {st.key: FiniteCheck(self.state, st.writes) for st in self.stages}
        with wp.ScopedDevice(self.device):
            for step in range(start + 1, end + 1):
                self._sort(step - 1)  # as the run did: sorting and poisoning replayed with the stages
                for _ in range(self.substeps):
                    for st in self.stages:
                        try:
                            st.step(self.state)
                            if self._poison:
                                self.state.scratch.poison(st)
                        except Exception:  # noqa: BLE001 - the replay only looks for the culprit
                            return f"; the replay from step {start} failed in stage {st.key}"
                        if checks[st.key].names and (fields := checks[st.key].bad()):
                            return (f"; first written by stage {st.key} (to {', '.join(fields)}) in step {step}, "
                                    f"found by replaying from step {start}")
        return f"; replaying from step {start} did not reproduce it, so the stage is not known"

    def _observe(self, ob, method: str, *args) -> None:
        """Call an observer; Ctrl-C waits until it returns (its files are written whole, ``interrupts``)."""
        with shielded(), named_fault(f"observer {ob.name or type(ob).__name__}"):
            getattr(ob, method)(self, *args)

    def run(self, steps: int | None = None, progress: bool | None = None,
            on_progress: Callable[[ProgressInfo], None] | None = None) -> dict:
        """Run ``steps`` steps (default: the config's), calling observers; return a summary dict.

        ``progress``: None prints progress on stderr (refreshed on a terminal, a line every 30 s in a
        log), False nothing; ``on_progress(info)`` gets a :class:`~glaze_core.progress.ProgressInfo`
        a few times a second and after the last step."""
        total = self.config.simulation.steps if steps is None else steps
        check_every = self.config.simulation.check_every
        bar = Progress(total, self.dt, enabled=progress, callback=on_progress)
        t_start = time.perf_counter()
        try:
            if self.resume_states is None:
                for ob in self.observers:
                    self._observe(ob, "on_start")
                for ob in self.observers:
                    self._observe(ob, "on_step", 0)
            else:  # resumed from a checkpoint after step self.step_index
                for i, ob in enumerate(self.observers):
                    self._observe(ob, "on_resume", self.resume_states.get(i, {}))
            if self.rewind.step != self.step_index:  # resumed: trace NaN back from here, not step 0
                self.rewind.save(self.step_index)
            bar.first_step(self.step_index + 1)
            for k in range(self.step_index + 1, total + 1):
                self.step()
                due = [ob for ob in self.observers if self.step_index % ob.every == 0]
                if due or k % check_every == 0 or k == total:
                    self.check(rewind_point=k % check_every == 0)  # before observers: no snapshot holds a NaN
                for ob in due:
                    self._observe(ob, "on_step", self.step_index)
                bar.update(k)
            for ob in self.observers:
                if ob.final and self.step_index % ob.every != 0:
                    self._observe(ob, "on_step", self.step_index)  # the last state, off the observer's period
            wp.synchronize_device(self.device)
        finally:
            with shielded():  # closed in order, also after Ctrl-C
                bar.close()
                for ob in self.observers:
                    ob.close()
        wall = time.perf_counter() - t_start
        summary = {"steps": total, "simulated_time_s": self.time, "wall_s": wall, "device": str(self.device),
                   "stage_ms_per_substep": self.stage_timing_ms()}
        if self.step_seconds:
            summary["ms_per_step_median"] = 1e3 * statistics.median(self.step_seconds)
        for st in self.stages:
            for k, v in st.diagnostics(self.state).items():
                summary[f"{st.key}.{k}"] = v
        for ob in self.observers:
            self._observe(ob, "on_end", summary)
        return summary

    def stage_timing_ms(self) -> dict[str, float]:
        """Median ms per substep of each stage (empty unless timing was on)."""
        return {k: 1e3 * statistics.median(v) for k, v in self.stage_seconds.items() if v}

