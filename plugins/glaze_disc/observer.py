"""Observer comparing a disc run with the exact solution (the paper's Fig. 6)."""

from __future__ import annotations

import csv
import numpy as np
from pydantic import Field

from glaze_core import Observer, StageParams

from .exact import disc_temperature


class DiscErrorParams(StageParams):
    every: int = Field(1, ge=1, le=100_000_000, description="evaluate every N steps [1]")
    csv: str = Field("", max_length=4096, description="CSV file of RMSE over time ('' = none); relative to the "
                                                      "run's folder")
    plot: str = Field("", max_length=4096, description="PNG of RMSE over time ('' = none); relative to the "
                                                       "run's folder")


class DiscError(Observer):
    """RMSE [K] against the exact disc solution, over the cells inside the disc and over the particles."""

    name = "disc_error"
    Params = DiscErrorParams
    paths = {"csv": ("file", (".csv",)), "plot": ("file", (".png",))}

    def plan_check(self, builder, stages) -> None:
        if builder.name != "disc":
            raise ValueError("disc_error needs the 'disc' scene builder")

    def on_start(self, sim) -> None:
        b = sim.plan.builder
        self.params_disc = b.params
        self.centre = b.centre(sim.state.grid)
        self.a = next((st.diffusivity for st in sim.stages if st.slot == "conduction"),
                      sim.config.materials.medium.diffusivity)
        xc = sim.state.grid.cell_centres()
        self.r_cells = np.hypot(xc[..., 0] - self.centre[0], xc[..., 1] - self.centre[1])
        self.inside = self.r_cells < b.params.radius
        self.rows: list[tuple[float, float, float]] = []

    def exact(self, r: np.ndarray, t: float) -> np.ndarray:
        p = self.params_disc
        return disc_temperature(r, t, p.radius, self.a, p.T_disc, p.T_boundary)

    def on_step(self, sim, step: int) -> None:
        t = sim.time
        if t <= 0.0:
            return
        cells = sim.state.cell_T.numpy()
        rmse_cells = float(np.sqrt(np.mean((cells[self.inside] - self.exact(self.r_cells[self.inside], t)) ** 2)))
        rmse_particles = float("nan")
        if sim.state.has("particle_T") and self.params_disc.particles:
            x = sim.state.live_particles("particle_x")
            r = np.hypot(x[:, 0] - self.centre[0], x[:, 1] - self.centre[1])
            rmse_particles = float(np.sqrt(np.mean((sim.state.live_particles("particle_T") - self.exact(r, t)) ** 2)))
        self.rows.append((t, rmse_cells, rmse_particles))

    def on_end(self, sim, summary: dict) -> None:
        if not self.rows:
            return
        rows = np.asarray(self.rows)
        summary["disc.rmse_cells_final_K"] = float(rows[-1, 1])
        summary["disc.rmse_cells_mean_K"] = float(np.mean(rows[:, 1]))
        if self.params_disc.particles:
            summary["disc.rmse_particles_final_K"] = float(rows[-1, 2])
            summary["disc.rmse_particles_mean_K"] = float(np.mean(rows[:, 2]))
        self.table = rows
        if (path := self.path("csv")) is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["time_s", "rmse_cells_K", "rmse_particles_K"])
                w.writerows(rows.tolist())
            summary["disc.csv"] = str(path)
        if (path := self.path("plot")) is not None:
            from .plot import plot_rmse

            plot_rmse({"cells": rows[:, :2], **({"particles": rows[:, [0, 2]]} if self.params_disc.particles else {})},
                      str(path), title=sim.plan.source)
            summary["disc.plot"] = str(path)
