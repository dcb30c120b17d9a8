"""Plot of RMSE over time (the paper's Fig. 6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from glaze_core.safe_files import writing


def plot_rmse(curves: dict[str, np.ndarray], path: str, title: str = "", **rule) -> None:
    """curves: label -> array (n, 2) of (time [s], RMSE [K]); writes a PNG by glaze's file rule
    (``glaze_core.safe_files.writing``; ``rule``: owner, force)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for label, xy in curves.items():
        ax.plot(xy[:, 0], xy[:, 1], label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("RMSE against exact solution [K]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        with writing(Path(path), "png", **rule) as tmp:
            fig.savefig(tmp)
    finally:
        plt.close(fig)
