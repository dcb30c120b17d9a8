"""The one way ``glaze render --figure/--movie`` writes a file: to a temporary name beside it, renamed into place.

A reader (or an interrupted run) never sees half a figure or half a movie, and a failed write leaves the file
that was there before. ``written(path, write)`` calls ``write(tmp_path)`` to make the file under the temporary
name, then renames it over ``path``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable


def written(path: Path, write: Callable[[Path], object]) -> Path:
    """Make ``path`` with ``write(tmp)`` (a file of the same suffix in the same folder) and rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
