"""Montage of the drainage test (``tests/test_film.py::test_drainage_from_a_warm_cylinder``): x–y view.

Usage: python examples/branch/drainage_montage.py OUT.png

Runs the test's scene (warm rain on a 5 mm cylinder, the FLIP pipeline with ``adhesion/wetting``) on the
CPU and draws the particles by kind at six times: the cylinder's SOLID particles, the film (liquid on the
grid), the rain in flight; the vertical lines mark ±15° off the bottom, the horizontal one the height
below which the test records where a drop left.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository, for the test's scene
from tests.test_film import R_CYL, drainage  # noqa: E402

STEPS = (100, 150, 200, 250, 300, 450)  # substeps of 2 ms


def main(out: str) -> None:
    sim = drainage("cpu")
    st = sim.state
    fig, axes = plt.subplots(1, len(STEPS), figsize=(2.3 * len(STEPS), 3.6), sharey=True)
    half = (R_CYL + 0.5e-3) * math.sin(math.radians(15.0)) * 1e3
    for ax, step in zip(axes, STEPS, strict=True):
        sim.run(step, progress=False)
        x = st.live_particles("particle_x") * 1e3
        phase = st.live_particles("particle_phase")
        flying = st.live_particles("particle_in_flight") == 1
        fixed = phase >= 2
        film = ~fixed & ~flying
        ax.scatter(x[fixed, 0], x[fixed, 1], s=5, c="#7b4a24", label="cylinder (SOLID)")
        ax.scatter(x[film, 0], x[film, 1], s=5, c="#1f5fd0", label="film")
        ax.scatter(x[~fixed & flying, 0], x[~fixed & flying, 1], s=5, c="#9aa5b1", label="rain in flight")
        for s in (-half, half):
            ax.axvline(s, lw=0.6, ls=":", c="k")
        ax.axhline(-R_CYL * 1e3 - 2.5, lw=0.6, ls=":", c="k")
        ax.set(xlim=(-15, 15), ylim=(-25, 15), aspect="equal", title=f"t = {step * 2} ms", xlabel="x [mm]")
    axes[0].set_ylabel("y [mm]")
    axes[0].legend(loc="lower left", fontsize=7, frameon=False, markerscale=2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1])
