"""``glaze run --refine K``: the same scene with cells and particles K times finer along each axis.

A refinement by K is a transform of the scene document before it is validated:

- ``grid.cell_size`` / K and ``grid.shape`` × K: the box (``origin``, ``shape·cell_size``) is the same;
- ``particles.radius`` / K and ``particles.capacity`` × K³: as many particles per cell as before;
- the time step is kept (``simulation.dt``, ``steps``, ``substeps``, the output and observer steps), so that
  step N of a refined run is the same simulated time as step N of the original;
- ``output.path`` ``DIR/NAME.h5`` becomes ``DIR_xK/NAME.h5``: a refined run does not overwrite the original;
- every pipeline stage and the scene builder refine their own parameters through
  ``Stage.refined_params`` / ``SceneBuilder.refined_params`` (the default keeps them: parameters in metres,
  seconds or physical units do not change; a count per drop, a mass per particle or an inner-step bound do).
  The core knows no plugin's parameters.

Physical inputs (the weather, the rain rate, the time-lapse, the geometry in metres) are not touched, so the
refined scene has the same extents and the same rain mass flux. A 2-D section (one cell thick) is refused:
its thickness is a cell. K must be a whole number from 1 to
``MAX_REFINE``; K = 1 returns the document unchanged.
"""

from __future__ import annotations

import copy
from pathlib import PurePosixPath

from .errors import GlazeError

MAX_REFINE = 8  # 8× of a 128³ scene is 1024³ cells: beyond one GPU's memory


def check_refine(k) -> int:
    """K as an int, or a GlazeError (exit 2) naming ``--refine``."""
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_REFINE:
        raise GlazeError(f"--refine {k}: give a whole number of times finer per axis from 1 to {MAX_REFINE} "
                         "(e.g. 2: 2× cells per axis, 8× particles)")
    return k


def refine_document(doc: dict, k: int, registry) -> dict:
    """The scene document refined K times (module docs); a copy, ``doc`` is not changed. Sections that are
    missing or of the wrong type are left for validation to name."""
    k = check_refine(k)
    if k == 1:
        return doc
    out = copy.deepcopy(doc)
    grid, parts = out.get("grid"), out.get("particles")
    if not isinstance(grid, dict) or not isinstance(parts, dict):
        raise GlazeError("--refine needs the scene's [grid] and [particles] tables")
    try:
        grid["cell_size"] = float(grid["cell_size"]) / k
        shape = [int(n) for n in grid["shape"]]
        if min(shape) < 2:  # a 2-D section is one cell thick: finer cells would make it thinner
            raise GlazeError(f"--refine: grid.shape {shape} is a 2-D section (one cell thick); refine a 3-D scene")
        grid["shape"] = [n * k for n in shape]
        parts["radius"] = float(parts["radius"]) / k
        parts["capacity"] = int(parts["capacity"]) * k ** 3
    except (KeyError, TypeError, ValueError) as exc:
        raise GlazeError(f"--refine: the scene's grid.cell_size, grid.shape, particles.radius and particles.capacity "
                         f"must be given as numbers ({exc!r})") from None
    output = out.get("output")
    if isinstance(output, dict) and isinstance(output.get("path"), str):
        path = PurePosixPath(output["path"])
        output["path"] = str(path.parent.with_name(f"{path.parent.name}_x{k}") / path.name) \
            if path.parent.name else f"{path.stem}_x{k}{path.suffix}"
    scene = out.get("scene")
    if isinstance(scene, dict) and scene.get("builder") in registry.builders:
        scene["params"] = registry.builders[scene["builder"]].refined_params(dict(scene.get("params") or {}), k)
    for entry in out.get("pipeline") or []:
        if not isinstance(entry, dict):
            continue
        cls = registry.stages.get((entry.get("slot"), entry.get("impl")))
        if cls is not None:
            entry["params"] = cls.refined_params(dict(entry.get("params") or {}), k)
    return out
