"""Observer comparing a disc run with the exact solution (the paper's Fig. 6)."""

from __future__ import annotations

import csv
import math

import numpy as np
from pydantic import Field

from glaze_core import Observer, StageParams
from glaze_core.observers import stage_diagnostics
from glaze_core.safe_files import writing

from .exact import disc_temperature


def reference_diffusivity(sim) -> float:
    """Diffusivity a [m²/s] of the exact solution: the disc's conductivity over its whole heat capacity.

    The cells conduct with k = a_cells·(ρc)_medium, where a_cells is the ``diffusivity_m2_s`` the
    conduction stage publishes (the medium's k/(ρc) when it publishes none); the disc's heat
    capacity per volume is the medium's plus the particles' share, φ·(ρc)_solid, with φ the
    particles' volume fraction of the disc's cells (n·4/3·π·r³ over π·R0²·h). Grid-only (n = 0):
    a = a_cells.
    """
    mats = sim.config.materials
    a_cells = stage_diagnostics(sim, "conduction").get("diffusivity_m2_s", mats.medium.diffusivity)
    b = sim.plan.builder
    g = sim.state.grid
    n, r = b.params.particles, sim.plan.context.particle_radius
    phi = n * 4.0 / 3.0 * math.pi * r**3 / (math.pi * b.params.radius**2 * g.cell_size)
    C_medium = mats.medium.volumetric_heat_capacity
    return a_cells * C_medium / (C_medium + phi * mats.solid.volumetric_heat_capacity)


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
        self.a = reference_diffusivity(sim)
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
            with writing(path, "csv", **self.file_rule(sim)) as tmp, open(tmp, "x", newline="") as f:
                w = csv.writer(f)
                w.writerow(["time_s", "rmse_cells_K", "rmse_particles_K"])
                w.writerows(rows.tolist())
            summary["disc.csv"] = str(path)
        if (path := self.path("plot")) is not None:
            from .plot import plot_rmse

            plot_rmse({"cells": rows[:, :2], **({"particles": rows[:, [0, 2]]} if self.params_disc.particles else {})},
                      str(path), title=sim.plan.source, **self.file_rule(sim))
            summary["disc.plot"] = str(path)
