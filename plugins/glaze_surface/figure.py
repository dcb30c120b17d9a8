"""``glaze render RUN --figure``: the rendered frames side by side, each with its time, as the paper's Fig. 8.

One row of panels, in the order of the steps, each labelled under it with its step and its simulated time;
under a storm time-lapse k (the run's ``scene.params.time_lapse``) also the storm time it stands for, k·t
(docs/ice.md, *Time-lapse*). The run's title heads the row. Written as ``figure.png`` beside the frames,
by glaze's file rule (``glaze_core.safe_files.writing``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from glaze_core.safe_files import writing


def time_label(step: int, time: float, time_lapse: float = 1.0) -> str:
    """``step 4000 · t = 8 s`` and, under a time-lapse k > 1, ``(4000 s of storm)``: what a panel is labelled."""
    label = f"step {step} · t = {time:.3g} s"
    if time_lapse > 1.0:
        storm = time * time_lapse
        label += f" ({storm / 60:.3g} min of storm)" if storm >= 120 else f" ({storm:.3g} s of storm)"
    return label


def time_lapse_of(config: dict) -> float:
    """The run's storm time-lapse k [1] (1 when its scene publishes none)."""
    params = (config.get("scene") or {}).get("params") or {}
    return float(params.get("time_lapse") or 1.0)


def write_figure(path: Path, images: list[np.ndarray], labels: list[str], title: str = "", dpi: int = 100,
                 **rule) -> Path:
    """The panel figure: ``images`` (each (H, W, 3) uint8, one size) in a row, ``labels`` under them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not images or len(images) != len(labels):
        raise ValueError("a figure needs one label per image, and at least one image")
    h, w = images[0].shape[:2]
    n = len(images)
    text_in = max(0.25, 0.06 * h / dpi)  # label and title height [in]
    fig_w, fig_h = n * w / dpi, h / dpi + text_in * (2.2 if title else 1.2)
    fig = plt.figure(figsize=(fig_w, fig_h), dpi=dpi)
    size = max(6.0, 0.45 * text_in * 72)
    bottom = 1.1 * text_in / fig_h
    for i, (img, label) in enumerate(zip(images, labels)):
        ax = fig.add_axes([i / n, bottom, 1.0 / n, (h / dpi) / fig_h])
        ax.imshow(img, interpolation="lanczos")
        ax.set_axis_off()
        fig.text((i + 0.5) / n, 0.45 * bottom, label, ha="center", va="center", fontsize=size)
    if title:
        fig.text(0.5, 1.0 - 0.5 * text_in / fig_h, title, ha="center", va="center", fontsize=1.1 * size)
    try:
        with writing(Path(path), "png", **rule) as tmp:
            fig.savefig(tmp, dpi=dpi, facecolor="white", format="png")
        return Path(path)
    finally:
        plt.close(fig)
