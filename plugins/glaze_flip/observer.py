"""``flip_monitor``: liquid figures between steps (front, height, speed, count, volume), optional CSV.

Every ``every`` steps it records the simulated time [s], the number of live and of liquid
particles, the liquid volume as particles × the cell share each stands for (h³/ppa^D for
``flip_blocks`` scenes, else (4/3)π r_d³) [m³] and as liquid cells × h³
(the grid's view, from ``cell_kind`` when allocated) [m³], the largest liquid speed
[m/s], the front x_max − x_origin and the height y_max − y_origin of the liquid [m], and
the particles removed so far. ``on_end`` adds the last row and the largest speed seen to
the run's summary (``flip_monitor.*``).
"""

from __future__ import annotations

import csv
import math

import numpy as np
from pydantic import Field

from glaze_core import Observer, StageParams
from glaze_core.phases import SUPERCOOLED, WATER
from glaze_core.safe_files import writing

from .fields import LIQUID

COLUMNS = ("step", "time_s", "particles", "liquid_particles", "volume_particles_m3", "volume_cells_m3",
           "max_speed_m_per_s", "front_m", "height_m", "removed")


class MonitorParams(StageParams):
    every: int = Field(1, ge=1, le=100_000_000, description="record every N steps [1]")
    csv: str | None = Field(None, max_length=4096, description="CSV file to write (relative to the run's folder)")


class FlipMonitor(Observer):
    """Liquid front, height, speed, particle count and volume over time (CSV optional)."""

    name = "flip_monitor"
    Params = MonitorParams
    paths = {"csv": ("file", (".csv",))}

    def on_start(self, sim) -> None:
        self.rows: list[dict] = []

    def record(self, sim) -> dict:
        st = sim.state
        n = int(st.particle_count.numpy()[0])
        grid = st.grid
        phase = st.fields["particle_phase"].numpy()[:n]
        liquid = (phase == int(SUPERCOOLED)) | (phase == int(WATER))
        x = st.fields["particle_x"].numpy()[:n][liquid]
        v = st.fields["particle_v"].numpy()[:n][liquid] if st.has("particle_v") else np.zeros_like(x)
        ctx = sim.plan.context
        ppa = ctx.scene.particles_per_axis
        if ppa:  # the share of a cell each particle stands for, as placed by flip_blocks
            v_p = grid.cell_volume / float(ppa) ** sum(1 for s in grid.shape if s > 1)
        else:
            v_p = 4.0 / 3.0 * math.pi * ctx.particle_radius**3
        cells = int((st.cell_kind.numpy() == int(LIQUID)).sum()) if st.has("cell_kind") else 0
        removed = int(st.particles_removed.numpy()[0]) if st.has("particles_removed") else 0
        return {"step": sim.step_index, "time_s": sim.time, "particles": n, "liquid_particles": int(liquid.sum()),
                "volume_particles_m3": float(liquid.sum()) * v_p,
                "volume_cells_m3": cells * grid.cell_volume,
                "max_speed_m_per_s": float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0,
                "front_m": float(x[:, 0].max() - grid.origin[0]) if len(x) else 0.0,
                "height_m": float(x[:, 1].max() - grid.origin[1]) if len(x) else 0.0,
                "removed": removed}

    def on_step(self, sim, step: int) -> None:
        self.rows.append(self.record(sim))

    def on_end(self, sim, summary: dict) -> None:
        if (path := self.path("csv")) is not None:
            with writing(path, "csv", **self.file_rule(sim)) as tmp, open(tmp, "x", newline="") as f:
                w = csv.DictWriter(f, fieldnames=COLUMNS)
                w.writeheader()
                w.writerows(self.rows)
        if self.rows:
            for k, val in self.rows[-1].items():
                summary[f"flip_monitor.{k}"] = val
            summary["flip_monitor.max_speed_seen_m_per_s"] = max(r["max_speed_m_per_s"] for r in self.rows)
