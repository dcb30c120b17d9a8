"""Observers of the glaze scenes: mass/energy ledger (CSV) and phase- and temperature-coloured previews (PNG)."""

from __future__ import annotations

import csv
import glob
from pathlib import Path

import numpy as np
from pydantic import Field

from glaze_core import Observer, StageParams
from glaze_core.errors import SimulationError
from glaze_core.observers import stage_diagnostics
from glaze_core.safe_files import writing

from glaze_core.phases import SOLID
from glaze_core.physics import T_MELT

from .common import ice_mass, liquid_mass

PHASE_COLOURS = ("#17a398", "#9fd8ff", "#1f4fbf", "#7a4a21")  # supercooled (teal), water (light blue), ice, solid (paper Fig. 7)
PHASE_NAMES = ("supercooled", "water", "ice", "solid")


def mass_ledger(state) -> dict[str, float]:
    """Water masses [kg] of a state: emitted, liquid, ice, removed (left the domain), and the residual.

    The removed mass is the float64 tally of ``particles_removed_heat`` when it is allocated (the
    float32 ``particles_removed_mass`` otherwise)."""
    emitted = float(state.rain_mass_emitted.numpy()[0]) if state.has("rain_mass_emitted") else 0.0
    if state.has("particles_removed_heat"):
        r = state.particles_removed_heat.numpy()[0]
        removed = float(r[0] + r[2])
    else:
        removed = float(state.particles_removed_mass.numpy()[0]) if state.has("particles_removed_mass") else 0.0
    liquid = liquid_mass(state)
    ice = ice_mass(state)
    return {"emitted_kg": emitted, "liquid_kg": liquid, "ice_kg": ice, "removed_kg": removed,
            "residual_kg": emitted - liquid - ice - removed}


def energy_ledger(sim, freeze: dict | None = None) -> dict[str, float] | None:
    """The energy terms [J] of a glaze run (relative to ice and air at T_m = 273.15 K), or None
    without a freeze stage publishing its enthalpy. Stocks: sensible heat of the particles
    Σ m·c·(T − T_m) and of the free cells Σ ρc·h³·(T − T_m), latent heat Σ L_f·m of the liquid
    (+ heat stored by partly melted ice). Flows since the start: the rain brought in (sensible +
    L_f·m), the removed particles took out, the held cells (a reservoir) gave through exchange and
    conduction and took from freezing and melting, the surface flux carried away
    (``latent_heat_to = "surface_flux"``). Read from the stages' named diagnostics
    (``freeze``: may be passed when already read)."""
    st = sim.state
    freeze = stage_diagnostics(sim, "freeze") if freeze is None else freeze
    if "sensible_particles_J" not in freeze:
        return None
    mats = sim.config.materials
    L_f = freeze["L_f_J_per_kg"]
    emit = stage_diagnostics(sim, "emit")
    rain = emit.get("emitted_sensible_heat_J", 0.0) + L_f * emit.get("emitted_mass_kg", 0.0)
    removed = 0.0
    if st.has("particles_removed_heat"):
        mats = next(s for s in sim.stages if s.slot == "freeze").ctx.materials
        m_l, mT_l, m_i, mT_i = (float(v) for v in st.particles_removed_heat.numpy()[0])
        removed = (mats.liquid.specific_heat * (mT_l - T_MELT * m_l) + L_f * m_l
                   + mats.ice.specific_heat * (mT_i - T_MELT * m_i))
    return {"sensible_particles_J": freeze["sensible_particles_J"], "sensible_cells_J": freeze["sensible_cells_J"],
            "latent_J": freeze["latent_J"], "rain_in_J": rain, "removed_out_J": removed,
            "held_exchange_in_J": stage_diagnostics(sim, "exchange").get("reservoir_heat_J", 0.0),
            "held_conduction_in_J": stage_diagnostics(sim, "conduction").get("reservoir_heat_J", 0.0),
            "held_freeze_out_J": freeze["heat_to_held_cells_J"], "surface_out_J": freeze["surface_out_J"],
            "latent_released_J": freeze["latent_released_J"], "latent_absorbed_J": freeze["latent_absorbed_J"],
            "heat_to_free_cells_J": freeze["heat_to_free_cells_J"]}


def energy_residual(row: dict, start: dict) -> tuple[float, float]:
    """(residual [J], its scale [J]): the change of the stocks since ``start`` minus the net flows."""
    stock = ("sensible_particles_J", "sensible_cells_J", "latent_J")
    change = sum(row[k] - start[k] for k in stock)
    flows = [row["rain_in_J"] - start["rain_in_J"], -(row["removed_out_J"] - start["removed_out_J"]),
             row["held_exchange_in_J"] - start["held_exchange_in_J"],
             row["held_conduction_in_J"] - start["held_conduction_in_J"],
             -(row["held_freeze_out_J"] - start["held_freeze_out_J"]), -(row["surface_out_J"] - start["surface_out_J"])]
    scale = sum(abs(f) for f in flows) + abs(row["latent_released_J"] - start["latent_released_J"])
    return change - sum(flows), scale


class LedgerParams(StageParams):
    every: int = Field(1, ge=1, le=100_000_000, description="record every N steps [1]")
    csv: str = Field("", max_length=4096, description="CSV file of the ledger over time ('' = none; relative to "
                                                      "the run's folder)")
    tolerance: float = Field(1.0e-4, ge=0.0, le=1.0,
                             description="relative mass residual (of the emitted mass) that stops the run [1]; "
                                         "0 disables the check")


class IceLedger(Observer):
    """Mass (emitted = liquid + ice + removed) and energy ledger every N steps; checks overflow.

    Energy (with a freeze stage): the stocks and flows of ``energy_ledger`` per row, and
    ``energy_residual_J`` = change of the stocks − net flows since the first row, with
    ``energy_residual_rel`` relative to the sum of the absolute flows and the latent heat
    released; it closes to float32 round-off when every heat path is accounted for (tested)."""

    name = "ice_ledger"
    Params = LedgerParams
    paths = {"csv": ("file", (".csv",))}

    def on_start(self, sim) -> None:
        self.rows: list[dict] = []
        self.initial_ice = None
        self.energy_start = None

    def on_step(self, sim, step: int) -> None:
        st = sim.state
        for s in sim.stages:
            s.check(st)
        row = {"step": step, "time_s": sim.time, **mass_ledger(st)}
        if self.initial_ice is None:
            self.initial_ice = row["ice_kg"]  # ice placed by the scene, if any
        row["residual_kg"] = row["emitted_kg"] - row["liquid_kg"] - (row["ice_kg"] - self.initial_ice) - row["removed_kg"]
        freeze = stage_diagnostics(sim, "freeze")
        row.update({k: freeze[k] for k in ("latent_released_J", "latent_absorbed_J", "heat_to_free_cells_J",
                                           "heat_to_held_cells_J") if k in freeze})
        energy = energy_ledger(sim, freeze)
        if energy is not None:
            row.update(energy)
            if self.energy_start is None:
                self.energy_start = dict(energy)
            res, scale = energy_residual(energy, self.energy_start)
            row["energy_residual_J"] = res
            row["energy_residual_rel"] = res / scale if scale > 0 else 0.0
        self.rows.append(row)
        tol = self.params.tolerance
        if tol > 0 and abs(row["residual_kg"]) > tol * max(row["emitted_kg"], 1e-12) + 1e-12:
            raise SimulationError(f"ice_ledger: water mass not conserved at step {step}: emitted "
                                  f"{row['emitted_kg']:.6g} kg != liquid {row['liquid_kg']:.6g} + ice "
                                  f"{row['ice_kg']:.6g} + removed {row['removed_kg']:.6g} kg")

    def on_end(self, sim, summary: dict) -> None:
        if not self.rows:
            return
        last = self.rows[-1]
        summary["ledger.max_abs_residual_kg"] = max(abs(r["residual_kg"]) for r in self.rows)
        for k in ("emitted_kg", "liquid_kg", "ice_kg", "removed_kg"):
            summary[f"ledger.{k}"] = last[k]
        if "energy_residual_J" in last:
            summary["ledger.max_abs_energy_residual_J"] = max(abs(r["energy_residual_J"]) for r in self.rows)
            summary["ledger.max_abs_energy_residual_rel"] = max(abs(r["energy_residual_rel"]) for r in self.rows)
        if (path := self.path("csv")) is not None:
            keys = list(dict.fromkeys(k for r in self.rows for k in r))
            with writing(path, "csv", **self.file_rule(sim)) as tmp, open(tmp, "x", newline="") as f:
                w = csv.DictWriter(f, fieldnames=keys)
                w.writeheader()
                w.writerows(self.rows)
            summary["ledger.csv"] = str(path)


class PreviewParams(StageParams):
    every: int = Field(10, ge=1, le=100_000_000, description="draw every N steps (and the last step) [1]")
    directory: str = Field(".", min_length=1, max_length=4096,
                           description="folder of the PNG files (relative to the run's folder)")
    prefix: str = Field("frame", min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$",
                        description="file-name prefix (letters, digits, _ . -)")
    view: str = Field("xy", pattern=r"^(xy|xz|zy)$", description="projection plane (horizontal, vertical axis)")
    size: float = Field(6.0, gt=1.0, le=40.0, description="figure width [inch]")
    point_size: float = Field(2.0, gt=0.0, le=100.0, description="marker size [pt²]")
    montage: int = Field(6, ge=0, le=16, description="most panels of the end-of-run montage (several times, as the "
                                                     "paper's Fig. 8; evenly chosen when there are more frames); "
                                                     "0 = none [1]")


def _save(fig, path: Path, rule: dict) -> Path:
    """Save a matplotlib figure as a PNG by glaze's file rule (``glaze_core.safe_files.writing``) and close it."""
    import matplotlib.pyplot as plt

    try:
        with writing(path, "png", **rule) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def _mm_axes(ax, a: int, b: int) -> None:
    """Axis labels in millimetres with at most 5 ticks a side, so that the labels never collide."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    for axis, k in ((ax.xaxis, a), (ax.yaxis, b)):
        axis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{1e3 * v:.0f}"))
    ax.set_xlabel("xyz"[a] + " [mm]", fontsize=8)
    ax.set_ylabel("xyz"[b] + " [mm]", fontsize=8)
    ax.tick_params(labelsize=7)


def temperature_scale(T_celsius: np.ndarray):
    """``(cmap, norm, ticks)`` of a temperature colour bar [°C] that spans the data and no more.

    The range is the data's, widened to whole degrees (at least 1 °C wide). Colours are the
    ``coolwarm`` map's with white at the melting point, 0 °C. A run across it is drawn in both
    halves; a run below it in the whole blue half, stretched over its range (deep blue at the
    coldest, pale blue at the warmest, white only if that is 0 °C), so that ice warmed a degree
    above rain and branch at −10 °C stands out instead of the whole row being one blue; a run
    above it likewise in the red half. Ticks: both ends and at most four round values between
    them, none closer than 12 % of the range to an end (so that labels never collide)."""
    import matplotlib as mpl
    from matplotlib.colors import ListedColormap, Normalize, TwoSlopeNorm
    from matplotlib.ticker import MaxNLocator

    lo, hi = float(np.floor(T_celsius.min())), float(np.ceil(T_celsius.max()))
    if hi - lo < 1.0:
        hi = lo + 1.0
    full = mpl.colormaps["coolwarm"]
    if lo < 0.0 < hi:
        cmap, norm = full, TwoSlopeNorm(0.0, lo, hi)
    else:
        below = hi <= 0.0
        near = 0.5 if (hi == 0.0 if below else lo == 0.0) else (PALE_BELOW if below else 1.0 - PALE_BELOW)
        ends = (0.0, near) if below else (near, 1.0)
        cmap = ListedColormap(full(np.linspace(*ends, 256)))
        norm = Normalize(lo, hi)
    inner = [t for t in MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
             if lo + 0.12 * (hi - lo) < t < hi - 0.12 * (hi - lo)]
    return cmap, norm, [lo, *inner, hi]


PALE_BELOW = 0.42
"""The coolwarm position of the warmest end of a range below freezing that does not reach 0 °C: pale blue, short of
the map's white (0.5), which means the melting point."""

TALLEST_FRAME = 1.5
"""Height over width of a preview frame at most: a taller view (the icicles' z-y plane, 2.5) is drawn at its own
aspect inside a frame of this shape, its legend beside it, instead of a sliver 2.5 times as tall as wide."""


def frame_size(width: float, aspect: float) -> tuple[float, float]:
    """(width, height) [inch] of a preview frame for a view ``aspect`` = height/width of the box."""
    return width, width * min(max(aspect, 0.3), TALLEST_FRAME)


class IcePreview(Observer):
    """PNG previews of the particles by phase (solid brown, liquid light blue, ice dark blue) and temperature.

    Every N steps (and the last step) ``PREFIX_NNNNNN.png``: the particles coloured by phase,
    with a legend. At the end ``PREFIX_montage.png``: one column per frame (every frame up
    to ``montage`` of them), phase above and temperature [°C] below with a colour bar, and
    ``PREFIX_ledger.png``: liquid, ice and removed water mass over time (from the run's
    ``ice_ledger`` when it has one, else from the frames).
    """

    name = "ice_preview"
    Params = PreviewParams
    paths = {"directory": ("dir", ())}
    final = True

    def existing_outputs(self) -> list[tuple[Path, str]]:
        folder = self.path("directory")
        return [(p, "png") for p in sorted(folder.glob(f"{glob.escape(self.params.prefix)}_*.png"))] if folder else []

    def on_start(self, sim) -> None:
        self.frames: list[tuple[float, dict]] = []
        self.ledger: list[dict] = []
        self.dir = self.path("directory")
        self.dir.mkdir(parents=True, exist_ok=True)
        g = sim.state.grid
        self.axes = {"xy": (0, 1), "xz": (0, 2), "zy": (2, 1)}[self.params.view]
        lo = np.asarray(g.origin)
        hi = lo + np.asarray(g.extent)
        self.box = (lo, hi)

    def _snapshot(self, sim) -> dict:
        st = sim.state
        x = st.live_particles("particle_x")
        ph = st.live_particles("particle_phase")
        T = st.live_particles("particle_T") if st.has("particle_T") else None
        held = grown = None  # layer growth's deposits (freeze.layer), where stored
        if st.has("particle_deposit"):
            cfg = sim.config
            m0 = cfg.materials.liquid.density * 4.0 / 3.0 * np.pi * cfg.particles.radius**3
            dep = st.live_particles("particle_deposit").astype(np.float64)
            held = dep / m0  # in full particles' masses [1]
            m = st.live_particles("particle_mass").astype(np.float64) if st.has("particle_mass") else np.full_like(
                dep, m0)
            grown = (m + dep) / np.maximum(m, 1e-30)  # a particle's mass with its deposit over its own [1]
        return {"x": x[:, list(self.axes)].copy(), "phase": ph.copy(), "T": None if T is None else T.copy(),
                "held": held, "grown": grown}

    def _frame(self, ax, title) -> None:
        a, b = self.axes
        lo, hi = self.box
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        _mm_axes(ax, a, b)

    def _draw(self, ax, snap, title) -> None:
        """The particles by phase; with layer growth's deposits an ICE particle's marker holds its deposit's mass too
        (``grown``: (m + deposit)/m; area ∝ mass^(2/3)), and a branch particle's deposit is drawn over it as an ice
        dot of the deposit's mass (``held``, in full particles' masses), so a coat below a particle's mass shows."""
        held, grown = snap.get("held"), snap.get("grown")
        for code in (3, 2, 1, 0):
            sel = snap["phase"] == code
            if sel.any():
                size = self.params.point_size
                if grown is not None and code == 2:
                    size = size * np.maximum(grown[sel], 1.0) ** (2.0 / 3.0)
                ax.scatter(snap["x"][sel, 0], snap["x"][sel, 1], s=size, c=PHASE_COLOURS[code],
                           linewidths=0, label=PHASE_NAMES[code])
        if held is not None:
            coat = (snap["phase"] == SOLID) & (held > 0.0)
            if coat.any():
                ax.scatter(snap["x"][coat, 0], snap["x"][coat, 1], c=PHASE_COLOURS[2], linewidths=0,
                           s=self.params.point_size * np.minimum(held[coat], 1.0) ** (2.0 / 3.0),
                           label="ice on the branch (deposit)")
        self._frame(ax, title)

    def _draw_T(self, ax, snap, title, cmap, norm):
        order = np.argsort(snap["phase"] == SOLID)[::-1]  # branch first, rain on top
        art = ax.scatter(snap["x"][order, 0], snap["x"][order, 1], s=self.params.point_size,
                         c=snap["T"][order] - T_MELT, cmap=cmap, norm=norm, linewidths=0)
        self._frame(ax, title)
        return art

    def on_step(self, sim, step: int) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        snap = self._snapshot(sim)
        self.frames.append((sim.time, snap))
        if sim.state.has("particle_mass"):
            self.ledger.append({"time_s": sim.time, **mass_ledger(sim.state)})
        lo, hi = self.box
        a, b = self.axes
        aspect = (hi[b] - lo[b]) / max(hi[a] - lo[a], 1e-12)
        fig, ax = plt.subplots(figsize=frame_size(self.params.size, aspect))
        self._draw(ax, snap, f"step {step}, t = {sim.time:.3g} s")
        if aspect > TALLEST_FRAME:  # a narrow view: its legend in the room beside it
            ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, markerscale=3, frameon=False)
        else:
            ax.legend(loc="upper right", fontsize=7, markerscale=3)
        fig.tight_layout()
        _save(fig, self.dir / f"{self.params.prefix}_{step:06d}.png", self.file_rule(sim))

    def on_end(self, sim, summary: dict) -> None:
        if not self.frames:
            return
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rule = self.file_rule(sim)
        if self.params.montage:
            summary["preview.montage"] = str(self._montage(plt, rule))
        rows = next((ob.rows for ob in sim.observers if isinstance(ob, IceLedger) and ob.rows), self.ledger)
        if rows:
            summary["preview.ledger"] = str(self._ledger_plot(plt, rows, rule))
        summary["preview.frames"] = len(self.frames)

    def _montage(self, plt, rule: dict) -> Path:
        from matplotlib.lines import Line2D

        k = min(self.params.montage, len(self.frames))
        pick = np.unique(np.linspace(0, len(self.frames) - 1, k).round().astype(int))
        with_T = all(self.frames[i][1]["T"] is not None for i in pick)
        lo, hi = self.box
        a, b = self.axes
        aspect = min(max((hi[b] - lo[b]) / max(hi[a] - lo[a], 1e-12), 0.3), 3.0)
        nrow = 2 if with_T else 1
        fig, axes = plt.subplots(nrow, len(pick), figsize=(2.9 * len(pick) + 1.0, (2.9 * aspect + 0.8) * nrow + 0.4),
                                 squeeze=False, layout="constrained")
        for ax, idx in zip(axes[0], pick):
            t, snap = self.frames[idx]
            self._draw(ax, snap, f"t = {t:.3g} s")
        handles = [Line2D([], [], ls="", marker="o", color=PHASE_COLOURS[c], label=PHASE_NAMES[c]) for c in range(4)]
        fig.legend(handles=handles, loc="outside upper center", ncol=4, fontsize=8, frameon=False)
        if with_T:
            cmap, norm, ticks = temperature_scale(np.concatenate([self.frames[i][1]["T"] for i in pick]) - T_MELT)
            for ax, idx in zip(axes[1], pick):
                t, snap = self.frames[idx]
                art = self._draw_T(ax, snap, f"temperature, t = {t:.3g} s", cmap, norm)
            bar = fig.colorbar(art, ax=axes[1, :], shrink=0.9, label="T [°C]", ticks=ticks)
            bar.ax.set_yticklabels([f"{v:g}" for v in ticks])
        return _save(fig, self.dir / f"{self.params.prefix}_montage.png", rule)

    def _ledger_plot(self, plt, rows: list[dict], rule: dict) -> Path:
        t = np.array([r["time_s"] for r in rows])
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        for key, label, colour in (("liquid_kg", "liquid", "#3a9ad9"), ("ice_kg", "ice", PHASE_COLOURS[2]),
                                   ("removed_kg", "removed (left the domain)", "0.5")):
            ax.plot(t, 1e3 * np.array([r[key] for r in rows]), label=label, color=colour, lw=2)
        if any(r.get("emitted_kg") for r in rows):
            ax.plot(t, 1e3 * np.array([r["emitted_kg"] for r in rows]), "k--", lw=1, label="emitted (rain)")
        ax.set_xlabel("simulated time [s]")
        ax.set_ylabel("water mass [g]")
        ax.set_title("mass ledger", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return _save(fig, self.dir / f"{self.params.prefix}_ledger.png", rule)
