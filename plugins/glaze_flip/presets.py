"""Scene documents of the standard FLIP pipeline, for tests, examples and benchmarks.

``flip_document(...)`` returns the plain dict a scene TOML would hold (validate/run it
with ``glaze_core.simulate``): builder ``flip_blocks`` and the pipeline
p2g → forces → projection → g2p → advect; ``fuse_g2p(doc)`` the same with G2P fused into the advection.
"""

from __future__ import annotations

from typing import Any


def flip_pipeline(transfer: str = "flip", projection: str = "pcg", *, open_walls=(), forces: dict | None = None,
                  projection_params: dict | None = None, g2p_params: dict | None = None,
                  advect_params: dict | None = None, p2g_params: dict | None = None) -> list[dict[str, Any]]:
    """The five FLIP stages in order; ``transfer`` is ``flip`` or ``apic``, ``projection`` ``pcg`` or ``jacobi``."""
    g2p = dict(g2p_params or {})
    if transfer == "apic":
        g2p = {}
    return [
        {"slot": "p2g", "impl": transfer, "params": {"open_walls": list(open_walls), **(p2g_params or {})}},
        {"slot": "forces", "impl": "gravity_wind", "params": dict(forces or {})},
        {"slot": "projection", "impl": projection, "params": dict(projection_params or {})},
        {"slot": "g2p", "impl": transfer, "params": g2p},
        {"slot": "advect", "impl": "rk", "params": dict(advect_params or {})},
    ]


def flip_document(*, shape, cell_size: float, dt: float, steps: int, substeps: int = 1, device: str = "cpu",
                  liquid=(), solid=(), drops=(), particles_per_axis: int = 2, jitter: float = 0.0,
                  velocity=(0.0, 0.0, 0.0), capacity: int | None = None, radius: float | None = None,
                  transfer: str = "flip", projection: str = "pcg", open_walls=(), forces: dict | None = None,
                  projection_params: dict | None = None, g2p_params: dict | None = None,
                  advect_params: dict | None = None, observers=(), cuda_graph: bool = True,
                  timing: bool = False, seed: int = 0, p2g_params: dict | None = None,
                  particle_mass: float | None = None) -> dict[str, Any]:
    """A whole scene document. ``capacity`` defaults to the particles placed (at least 1);
    ``radius`` to the particle spacing's half, h/(2·particles_per_axis)."""
    from glaze_core import Grid
    from glaze_core.stage import StageContext

    from .builder import BlocksParams, FlipBlocksScene

    params = {"liquid": [list(map(list, b)) for b in liquid], "solid": [list(map(list, b)) for b in solid],
              "drops": [list(d) for d in drops], "particles_per_axis": particles_per_axis, "jitter": jitter,
              "velocity": list(velocity), "seed": seed}
    if particle_mass is not None:
        params["particle_mass"] = particle_mass
    if capacity is None:
        builder = FlipBlocksScene(BlocksParams.model_validate_json(__import__("json").dumps(params)))
        grid = Grid(tuple(shape), cell_size)
        # the capacity is what is being counted: no limit from it (capacity 0 capped the count at 50,000 particles,
        # which refused the bench's 4 M-particle dam break)
        ctx = StageContext(grid=grid, device=None, dt=dt, capacity=2**29, particle_radius=1e-3,  # type: ignore[arg-type]
                           materials=None, seed=0)  # type: ignore[arg-type]
        capacity = max(1, builder.particle_count(ctx))
    if radius is None:
        radius = cell_size / (2.0 * particles_per_axis)
    return {
        "title": "flip scene",
        "simulation": {"device": device, "dt": dt, "steps": steps, "substeps": substeps, "seed": seed,
                       "cuda_graph": cuda_graph, "timing": timing},
        "grid": {"shape": list(shape), "cell_size": cell_size},
        "particles": {"capacity": capacity, "radius": radius},
        "scene": {"builder": "flip_blocks", "params": params},
        "pipeline": flip_pipeline(transfer, projection, open_walls=open_walls, forces=forces,
                                  projection_params=projection_params, g2p_params=g2p_params,
                                  advect_params=advect_params, p2g_params=p2g_params),
        "observers": [dict(o) for o in observers],
    }


def fuse_g2p(doc: dict[str, Any]) -> dict[str, Any]:
    """The same scene with G2P fused into the advection: the pipeline's ``g2p/flip`` entry removed and its
    ``flip_ratio`` given to ``advect/rk`` with ``gather = "flip"`` (one particle kernel instead of two; the same
    result to float32 round-off; slower on an H100 all the same, 19.05 against 13.05 ms a step for the bench's
    4.2 M-particle dam break: docs/performance.md). Raises ``ValueError`` naming what is missing when the pipeline has no
    ``g2p/flip`` followed directly by ``advect/rk``."""
    pipe = doc["pipeline"]
    at = next((i for i, st in enumerate(pipe) if st["slot"] == "g2p"), None)
    if at is None or pipe[at]["impl"] != "flip" or at + 1 >= len(pipe) or \
            (pipe[at + 1]["slot"], pipe[at + 1]["impl"]) != ("advect", "rk"):
        have = " → ".join(f"{st['slot']}/{st['impl']}" for st in pipe)
        raise ValueError(f"fusing G2P needs g2p/flip directly followed by advect/rk; the pipeline is {have}")
    g2p, advect = pipe[at], pipe[at + 1]
    ratio = {k: v for k, v in g2p.get("params", {}).items() if k == "flip_ratio"}  # unset: the same default
    fused = {**advect, "params": {**advect.get("params", {}), "gather": "flip", **ratio}}
    return {**doc, "pipeline": [*pipe[:at], fused, *pipe[at + 2:]]}
