"""``glaze render RUN --movie``: an MP4 (H.264, yuv420p) of the rendered frames, the growth over the run.

Encoded with the ffmpeg that the ``imageio-ffmpeg`` wheel bundles (no system ffmpeg needed). Each frame
carries its time label (``figure.time_label``) burnt in at the lower left; frames of odd size are padded by
one pixel (yuv420p needs even sides). Written as ``render.mp4`` by glaze's file rule (``glaze_core.safe_files.writing``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from glaze_core.safe_files import writing


def labelled(image: np.ndarray, label: str) -> np.ndarray:
    """The frame with ``label`` in white on a dark band at its lower left (Pillow's default font)."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    size = max(8, image.shape[0] // 24)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
    x0, y0, x1, y1 = draw.textbbox((0, 0), label, font=font)
    pad = max(2, size // 4)
    y = image.shape[0] - (y1 - y0) - 3 * pad
    draw.rectangle([0, y - pad, x1 - x0 + 2 * pad, image.shape[0]], fill=(0, 0, 0))
    draw.text((pad - x0, y - y0), label, fill=(255, 255, 255), font=font)
    return np.asarray(img)


def even(image: np.ndarray) -> np.ndarray:
    """Pad to even height and width by repeating the last row/column (yuv420p halves the chroma)."""
    h, w = image.shape[:2]
    return np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_movie(path: Path, images: list[np.ndarray], labels: list[str] | None = None, fps: float = 4.0,
                **rule) -> Path:
    """The MP4 of ``images`` ((H, W, 3) uint8, one size), ``fps`` frames a second, each with its label."""
    import imageio_ffmpeg

    if not images:
        raise ValueError("a movie needs at least one frame")
    frames = [even(labelled(img, lab) if labels else img) for img, lab in zip(images, labels or [""] * len(images))]
    h, w = frames[0].shape[:2]

    def encode(tmp: Path) -> None:
        gen = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                          macro_block_size=1, quality=8, ffmpeg_log_level="error")
        gen.send(None)
        for f in frames:
            gen.send(np.ascontiguousarray(f))
        gen.close()

    with writing(Path(path), "mp4", **rule) as tmp:
        encode(tmp)
    return Path(path)
