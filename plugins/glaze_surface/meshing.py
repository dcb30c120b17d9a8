"""One surface per phase for each snapshot of a run, and the surface file that keeps them.

Phases meshed (``glaze_core.phases``): ``ice`` (ICE), ``liquid`` (SUPERCOOLED and WATER),
``solid`` (SOLID, the branch). Each surface encloses its particles' volume: m/ρ per ice
or liquid particle with ρ from the run's ``[materials]`` (the ice mesh holds the ice mass
over ρ_ice, with the deposits of layer growth, ``particle_deposit``, where stored: an ICE particle's
adds to its own, a branch sample's is ice at the sample), d³ per solid sample (:func:`solid_volumes`). The ice is meshed as a layer on
the branch (``Reconstructor.surface_on``): its inner face is the branch's surface; its porous
particles are first pressed onto the bark, never upwards (``compact``, ``Reconstructor.compacted``),
and its thin features (lone drops, icicles) are kept at their own volume (``Reconstructor.thin_field``). Ice and
liquid meshes are then Taubin-smoothed, their volume restored (``smooth``, ``smoothing.taubin``).

Where the steps run (``steps``): on the device by default, every step after the particles' selection
as Warp kernels (``neighbours``, ``smoothing_device``; the same kernels on CPU and CUDA) and one host copy
of each final mesh; the branch's volumes, level and mesh are made once per run (``SOLIDS``, keyed by a hash
of its samples). ``steps = "host"`` runs compaction's and the thin features' neighbour queries (scipy),
the solid's spacing and Taubin's filter (numpy) on the host, as before: the reference the device path is
tested against (``tests/test_surface_device.py``). docs/surface-gpu.md.

Surface file ``RUN.surface.h5`` (beside the run's index ``RUN.h5``), written to a temporary
name and renamed into place: attributes ``format = "glaze-surfaces-1"``, ``radius`` [m],
``voxel`` [m]; one group per snapshot ``step_NNNNNN`` (attributes ``step``, ``time`` [s]) holding
one group per phase with datasets ``vertices`` (V, 3) float32 [m] and ``faces`` (F, 3) int32
(the ice also ``on_base`` (F,) uint8: its faces on the branch), and attributes ``level`` [1],
``volume`` [m³], ``target_volume`` [m³], ``particles``, ``level_set_volume`` [m³] (the volume
before smoothing, which gives the mesh ``target_volume`` back: the reconstruction's own measure).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import hashlib

import h5py
import numpy as np
from pydantic import Field

from glaze_core import Materials, StageParams
from glaze_core.errors import GlazeError
from glaze_core.safe_files import check_replace, glaze_kind, write_hdf5

from .neighbours import median, nearest_other_distance
from .reconstruct import Reconstructor, Surface
from .smoothing import taubin
from .smoothing_device import taubin_device

PHASE_GROUPS = {"ice": (2,), "liquid": (0, 1), "solid": (3,)}


class SurfaceParams(StageParams):
    radius: float = Field(6.0, gt=0.5, le=20.0, description="kernel support h in particle radii [1]: three particle "
                                                            "spacings (Yu & Turk use two; a wider support bridges "
                                                            "the gaps of a porous ice cloud)")
    voxel: float = Field(1.0, gt=0.05, le=10.0, description="grid spacing in particle radii [1]")
    max_nodes: int = Field(384, ge=16, le=2048, description="most grid nodes along an axis (the voxel grows "
                                                            "for larger clouds) [1]")
    compact: float = Field(1.0, ge=0.0, le=1.0, description="fill φ at which a layer on the branch counts as "
                                                             "solid: its porous part is pressed onto the bark "
                                                             "(Reconstructor.compacted); 0 = not compacted [1]")
    smooth: int = Field(10, ge=0, le=1000, description="Taubin λ|μ smoothing passes of the ice and liquid meshes, "
                                                      "their volume restored (smoothing.taubin); 0 = none [1]")
    steps: Literal["device", "host"] = Field("device", description="where the steps after the splat run: "
                                                                    "device (Warp kernels, one host copy of "
                                                                    "each mesh) or host (scipy and numpy, "
                                                                    "the reference path)")
    phases: list[Literal["ice", "liquid", "solid"]] = Field(default_factory=lambda: list(PHASE_GROUPS), max_length=3,
                                                          description="phases to mesh: ice, liquid, solid")


@dataclass
class Frame:
    """One snapshot's particles (host arrays) and, once meshed, its surfaces by phase."""

    step: int
    time: float
    x: np.ndarray
    phase: np.ndarray
    mass: np.ndarray | None = None
    T: np.ndarray | None = None
    v: np.ndarray | None = None
    ids: np.ndarray | None = None
    deposit: np.ndarray | None = None  # (N,) float32 [kg]: layer growth's ice on fixed particles (particle_deposit)
    surfaces: dict[str, Surface] = field(default_factory=dict)


def check_phases(phases) -> None:
    bad = [p for p in phases if p not in PHASE_GROUPS]
    if bad:
        raise GlazeError(f"surface phases: unknown {', '.join(map(repr, bad))}; known: {', '.join(PHASE_GROUPS)}")


class SolidCache(dict):
    """The branch's volumes and ``(level, surface)`` by key (``solid_volumes``, ``Reconstructor.surface_on``), the
    last ``size`` entries kept: a run's branch stays the same over its frames and is meshed once."""

    size = 8

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        while len(self) > self.size:
            del self[next(iter(self))]


#: the solids of the runs meshed in this process (``mesh_frame`` on the device path)
SOLIDS = SolidCache()


def in_group(phase: np.ndarray, name: str) -> np.ndarray:
    """(N,) bool: the particles whose phase code is one of the group ``name``'s (``PHASE_GROUPS``)."""
    sel = np.zeros(phase.shape, bool)
    for code in PHASE_GROUPS[name]:
        sel |= phase == code
    return sel


def solid_volumes(x: np.ndarray, device=None) -> np.ndarray:
    """Volume [m³] each sample of a solid stands for: d³, d the median nearest-neighbour distance [m];
    on the host (``scipy.spatial.cKDTree``) without ``device``, else by Warp kernels there
    (``neighbours.nearest_other_distance``, ``neighbours.median``)."""
    if len(x) < 2:
        return np.zeros(len(x))
    if device is None:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(x).query(x, k=2)
        return np.full(len(x), float(np.median(d[:, 1])) ** 3)
    import warp as wp

    dev = wp.get_device(device)
    xs = wp.array(np.ascontiguousarray(x, dtype=np.float32), dtype=wp.vec3, device=dev)
    span = np.ptp(x, axis=0)
    first = float(np.cbrt(np.prod(np.maximum(span, 1e-9)) / len(x)))  # the spacing of a filled box
    grid = wp.HashGrid(*np.clip(np.ceil(span / first).astype(int) + 1, 1, 128), device=dev)
    grid.build(xs, first)
    d = median(nearest_other_distance(grid, xs, first, float(np.linalg.norm(span)) + first))
    return np.full(len(x), d**3)


def up_of(pipeline) -> np.ndarray:
    """The unit vector against gravity (3,) [1]: −g/|g| of the first stage whose params set ``gravity``
    (``forces/gravity_wind``, ``advect/ballistic``; entries as dicts or ``StageEntry``), else +y, both stages'
    default g = (0, −9.81, 0) m/s²."""
    for st in pipeline or []:
        params = st.get("params") if isinstance(st, dict) else st.params
        g = np.asarray((params or {}).get("gravity", (0.0, 0.0, 0.0)), float)
        if np.linalg.norm(g) > 0:
            return -g / np.linalg.norm(g)
    return np.array([0.0, 1.0, 0.0])


def mesh_frame(frame: Frame, params: SurfaceParams, particle_radius: float, materials: Materials,
               device="cpu", up=(0.0, 1.0, 0.0), timings: dict | None = None) -> dict[str, Surface]:
    """The closed surface of each phase in ``params.phases`` (an empty one where there is none); ``up``
    (3,): against gravity (``up_of``), the direction compaction never moves ice in; ``timings``: when a dict,
    seconds per step are added to it (``Reconstructor.timings``; ``benchmarks/bench_surface.py``)."""
    check_phases(params.phases)
    on_host = params.steps == "host"
    rec = Reconstructor(params.radius * particle_radius, params.voxel * particle_radius, device=device,
                        max_nodes=params.max_nodes, compact=params.compact, up=up, steps=params.steps)
    rec.timings = timings
    rho = {"ice": materials.ice.density, "liquid": materials.liquid.density, "solid": materials.solid.density}
    parts = {}
    for name in params.phases:
        with rec._phase("select particles (host)"):
            sel = in_group(frame.phase, name)
        if name == "solid":
            with rec._phase("solid: volumes"):
                vol = solid_volumes(frame.x[sel]) if on_host else _cached_solid_volumes(frame.x[sel], rec.device)
        elif frame.mass is not None:
            vol = frame.mass[sel].astype(np.float64 if on_host else np.float32) / rho[name]
        else:  # no masses stored: a particle stands for a sphere of the particle radius
            vol = np.full(int(sel.sum()), 4.0 / 3.0 * np.pi * particle_radius**3)
        x = frame.x[sel]
        if name == "ice" and frame.deposit is not None:  # layer growth: the ice held below a particle's mass
            dep = frame.deposit.astype(np.float64)
            vol = vol + dep[sel] / rho["ice"]
            held = (dep > 0.0) & ~sel & in_group(frame.phase, "solid")  # on the branch's samples
            x, vol = np.concatenate([x, frame.x[held]]), np.concatenate([vol, dep[held] / rho["ice"]])
        parts[name] = (x, vol)
    out = {}
    if "ice" in parts and "solid" in parts:  # the ice grows on the branch (reconstruct.Reconstructor.surface_on)
        out["ice"], out["solid"] = rec.surface_on(*parts["ice"], *parts["solid"], host=on_host,
                                                  solids=None if on_host else SOLIDS)
    for name, (x, vol) in parts.items():
        if name not in out:
            out[name] = rec.surface(x, vol, host=on_host)
    # the branch is not smoothed: its surface is the ice's inner face, which smoothing keeps in place
    with rec._phase("smoothing"):
        smooth = taubin if on_host else taubin_device
        out = {name: out[name] if name == "solid" else smooth(out[name], params.smooth) for name in params.phases}
    with rec._phase("mesh to host"):
        frame.surfaces = {name: out[name].host() for name in params.phases}
    return frame.surfaces


def _cached_solid_volumes(x: np.ndarray, device) -> np.ndarray:
    """``solid_volumes`` on the device, once per solid (``SOLIDS``, keyed by a hash of its samples)."""
    key = ("volumes", hashlib.blake2b(np.ascontiguousarray(x).tobytes(), digest_size=16).hexdigest(), str(device))
    if key not in SOLIDS:
        SOLIDS[key] = solid_volumes(x, device)
    return SOLIDS[key]


def run_paths(run: str | Path) -> tuple[Path, Path]:
    """``(index, surface file)`` of a run given its index path."""
    run = Path(run)
    return run, run.with_name(run.stem + ".surface.h5")


def read_run(run: str | Path, frames: list[int] | None = None, need_frames: bool = False) -> tuple[dict, list[Frame]]:
    """The config and the chosen snapshots (steps; all when ``None``) of a run's index file, read through
    ``glaze_core.output.read_snapshots`` (contained links, no external storage, a clear error on a
    malformed index); ``need_frames``: a run with no snapshot is an error too."""
    from glaze_core.output import read_snapshots

    path = Path(run)
    config, snaps = read_snapshots(path)
    steps = [s.step for s in snaps]
    if need_frames and not steps:
        raise GlazeError(f"{str(path)!r}: the run has no snapshot (0 steps saved); nothing to export or render")
    if frames is not None:
        missing = [s for s in frames if s not in steps]
        if missing:
            raise GlazeError(f"{str(path)!r}: no snapshot of step(s) {', '.join(map(str, missing))}; "
                             f"saved: {', '.join(map(str, steps)) or 'none'}")
        snaps = [s for s in snaps if s.step in frames]
    out = []
    for snap in snaps:
        if "particle_x" not in snap or "particle_phase" not in snap:
            raise GlazeError(f"{str(path)!r}: snapshot {snap.step} lacks particle_x or particle_phase (add them to "
                             "output.fields)")

        def opt(name, snap=snap):
            return snap[name] if name in snap else None

        out.append(Frame(snap.step, snap.time, snap["particle_x"], snap["particle_phase"], opt("particle_mass"),
                         opt("particle_T"), opt("particle_v"), opt("particle_id"), opt("particle_deposit")))
    return config, out


def materials_of(config: dict) -> Materials:
    return Materials.model_validate(config.get("materials") or {})


def particle_radius_of(config: dict) -> float:
    return float((config.get("particles") or {}).get("radius", 0.001))


def write_surfaces(path: Path, frames: list[Frame], params: SurfaceParams, particle_radius: float, **rule) -> Path:
    """Write (replace) the surface file with every frame's surfaces by glaze's file rule
    (``glaze_core.safe_files.write_hdf5``: built in memory, complete or absent; a file glaze did not write
    is replaced only with ``force`` in ``rule``)."""

    def fill(f: h5py.File) -> None:
        f.attrs["format"] = "glaze-surfaces-1"
        f.attrs["radius"] = params.radius * particle_radius
        f.attrs["voxel"] = params.voxel * particle_radius
        for fr in frames:
            g = f.create_group(f"step_{fr.step:06d}")
            g.attrs["step"] = fr.step
            g.attrs["time"] = fr.time
            for name, s in fr.surfaces.items():
                h = g.create_group(name)
                h.create_dataset("vertices", data=s.vertices.astype(np.float32), compression="gzip",
                                 compression_opts=1)
                h.create_dataset("faces", data=s.faces.astype(np.int32), compression="gzip", compression_opts=1)
                if s.on_base is not None:
                    h.create_dataset("on_base", data=s.on_base.astype(np.uint8), compression="gzip")
                for k in ("level", "volume", "target_volume", "particles", "voxel", "level_set_volume"):
                    h.attrs[k] = getattr(s, k)

    return write_hdf5(path, "surfaces", fill, **rule)


def _stored_inside(f: h5py.File) -> bool:
    """True when every member of ``f`` is a group or dataset stored in the file itself (no link of any
    kind but hard links, no external or virtual storage)."""
    inside = True

    def visit(name, link):
        nonlocal inside
        if not isinstance(link, h5py.HardLink):
            inside = False
            return True
        obj = f.get(name)
        if isinstance(obj, h5py.Dataset) and (obj.external is not None or obj.is_virtual):
            inside = False
            return True
        return None

    f.visititems_links(visit)
    return inside


def read_surfaces(path: Path, frames: list[Frame]) -> bool:
    """Fill ``frames[*].surfaces`` from a surface file; False when it lacks one of them, or is not a glaze
    surface file holding its data itself (then the frames are meshed again)."""
    if glaze_kind(path) != "surfaces":
        return False
    with h5py.File(path, "r") as f:
        if not _stored_inside(f) or any(f"step_{fr.step:06d}" not in f for fr in frames):
            return False
        for fr in frames:
            g = f[f"step_{fr.step:06d}"]
            fr.surfaces = {name: Surface(g[name]["vertices"][()], g[name]["faces"][()],
                                         *(type_(g[name].attrs[k]) for k, type_ in
                                           (("level", float), ("volume", float), ("target_volume", float),
                                            ("particles", int), ("voxel", float))),
                                         g[name]["on_base"][()].astype(bool) if "on_base" in g[name] else None,
                                         float(g[name].attrs["level_set_volume"])
                                         if "level_set_volume" in g[name].attrs else None)
                           for name in g}
    return True


def load_meshed(run: str | Path, frames: list[int] | None = None, params: SurfaceParams | None = None,
                device: str = "cpu", remesh: bool = False, log=None, write: bool = False,
                force: bool = False) -> tuple[dict, list[Frame]]:
    """The chosen snapshots with their surfaces: from the surface file when it is newer than the run and
    holds them all, else meshed now; ``write``: the surface file is (re)written with them (``glaze mesh``;
    exports and renders never write it unasked), ``force`` replacing a file glaze did not write there."""
    index, spath = run_paths(run)
    if write:  # refused before any meshing
        check_replace(spath, "surfaces", force=force, protect=(index,))
    config, fr = read_run(index, frames, need_frames=True)
    if not remesh and spath.is_file() and spath.stat().st_mtime >= index.stat().st_mtime and read_surfaces(spath, fr):
        return config, fr
    params = params or SurfaceParams()
    r, mats = particle_radius_of(config), materials_of(config)
    for f in fr:
        mesh_frame(f, params, r, mats, device, up_of(config.get("pipeline")))
        if log:
            log(f"meshed step {f.step}: " + ", ".join(f"{k} {len(s.faces)} triangles" for k, s in f.surfaces.items()))
    if write:
        write_surfaces(spath, fr, params, r, force=force, protect=(index,), record=False)
    return config, fr
