"""Time glaze's surface reconstruction and the whole frame mesher against pysplashsurf, per cloud size.

For each size N in ``--sizes``, a porous slab of N particles (a layer of ice on a plane, particle
radius r = 1 mm, spacing 2r, each particle holding 60 % of its lattice cell, jittered by 0.3 r) is
meshed with the defaults of ``glaze mesh`` (kernel support 6 r) but a voxel of 2 r (one node per
particle spacing). Measured on ``--device``, each after one warm-up that compiles the kernels:

- ``surface()`` (``Reconstructor.surface``, ending with the host copy of its mesh): median wall time over
  the repeats, triangles, volume error against Σ m/ρ; then the median time of each phase from as many
  repeats again with ``Reconstructor.timings`` on (the device synchronised after each phase, so their
  sum exceeds the plain time a little);
- ``mesh_frame`` (what ``glaze mesh``, ``glaze render`` and the surface observer run): the same slab as
  ice on a one-particle layer of solid below it, so the ice is meshed on the branch (compaction, thin
  features), Taubin-smoothed, and the solid meshed too. ``first frame``: the run's first, the solid's
  cache (``meshing.SOLIDS``) empty; ``next frames``: the solid taken from the cache, as every later frame
  of a run. Both with a per-step breakdown (``mesh_frame(timings=...)``). ``--steps host`` adds the host
  path (scipy/numpy steps, ``SurfaceParams.steps``) it replaced;
- the peer, pysplashsurf (``pip install glazesim[bench]``), on the same particles in the same process, on
  all of the machine's cores: support 6 r (smoothing length 3 r), cube 2 r, iso-level 0.6, 10 passes of
  its weighted Laplacian smoothing (Löschner, Böttcher, Jeske & Bender 2023); median time and triangles.

Progress goes to stdout; ``--out`` writes every number as JSON.

    python benchmarks/bench_surface.py --sizes 100000,1000000 --device cuda:0 --out bench_surface.json
    python benchmarks/bench_surface.py --sizes 20000 --device cpu --steps device,host
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
import warp as wp


def porous_slab(n: int, r: float = 0.001, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    s = 2 * r
    side = int(np.ceil(np.sqrt(n / 8)))  # an 8-particle-thick layer
    g = np.arange(side) * s
    P = np.stack(np.meshgrid(g, np.arange(8) * s, g, indexing="ij"), -1).reshape(-1, 3)[:n]
    P = P + np.random.default_rng(seed).normal(0.0, 0.3 * r, P.shape)
    return P, np.full(len(P), 0.6 * s**3)


def log(msg: str) -> None:
    print(msg, flush=True)


def median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


def time_surface(P, V, r, a) -> dict:
    from glaze_surface.reconstruct import Reconstructor

    rec = Reconstructor(6 * r, a.voxel * r, device=a.device, max_nodes=a.max_nodes)
    rec.surface(P, V)  # warm-up: compiles
    times = []
    for _ in range(a.repeats):
        wp.synchronize_device(a.device)
        t0 = time.perf_counter()
        s = rec.surface(P, V)
        wp.synchronize_device(a.device)
        times.append(time.perf_counter() - t0)
    phases: dict[str, list[float]] = {}
    for _ in range(a.repeats):  # the same calls again, synchronised after each phase
        rec.timings = {}
        rec.surface(P, V)
        for k, v in rec.timings.items():
            phases.setdefault(k, []).append(v)
    _, dx, shape = rec.grid(P)
    return {"ms": median_ms(times), "triangles": int(len(s.faces)), "grid": list(shape), "voxel_mm": 1e3 * dx,
            "volume_error_percent": 100 * (s.volume / s.target_volume - 1),
            "phases": {k: (statistics.median(v) if k.endswith("passes") else median_ms(v)) for k, v in phases.items()}}


def slab_frame(P, r):
    from glaze_core.phases import ICE, SOLID
    from glaze_surface.meshing import Frame

    layer = P[P[:, 1] < P[:, 1].min() + r].copy()
    layer[:, 1] -= 2 * r
    x = np.concatenate([P, layer]).astype(np.float32)
    phase = np.concatenate([np.full(len(P), int(ICE)), np.full(len(layer), int(SOLID))]).astype(np.int32)
    mass = np.full(len(x), 917.0 * 0.6 * (2 * r) ** 3, dtype=np.float32)
    return Frame(step=0, time=0.0, x=x, phase=phase, mass=mass)


def time_mesh_frame(frame, r, a, steps: str) -> dict:
    """``mesh_frame`` on the slab over its solid layer: the first frame of a run (the solid's cache empty)
    and the next frames (the solid cached), median wall times and per-step breakdowns [ms]."""
    from glaze_core.materials import Materials
    from glaze_surface.meshing import SOLIDS, SurfaceParams, mesh_frame

    params = SurfaceParams(voxel=a.voxel, max_nodes=a.max_nodes, phases=["ice", "solid"], steps=steps)
    mats = Materials()
    mesh_frame(frame, params, r, mats, device=a.device)  # warm-up: compiles
    out = {}
    for case, clear in (("first frame", True), ("next frames", False)):
        times, phases = [], {}
        for timed in (False, True):
            for _ in range(a.repeats):
                if clear:
                    SOLIDS.clear()
                wp.synchronize_device(a.device)
                t0 = time.perf_counter()
                steps_t = {} if timed else None
                surfaces = mesh_frame(frame, params, r, mats, device=a.device, timings=steps_t)
                wp.synchronize_device(a.device)
                if timed:
                    for k, v in steps_t.items():
                        phases.setdefault(k, []).append(v)
                else:
                    times.append(time.perf_counter() - t0)
        ice = surfaces["ice"]
        out[case] = {"ms": median_ms(times), "ice_triangles": int(len(ice.faces)),
                     "solid_triangles": int(len(surfaces["solid"].faces)),
                     "ice_volume_error_percent": 100 * (ice.volume / ice.target_volume - 1),
                     "steps": {k: (statistics.median(v) if k.endswith("passes") else median_ms(v))
                               for k, v in phases.items()}}
    return out


def time_splashsurf(P, r, a) -> dict:
    try:
        import pysplashsurf
    except ImportError:
        return {"skipped": "pysplashsurf is not installed (pip install glazesim[bench])"}

    x = np.ascontiguousarray(P, dtype=np.float32)

    def run():
        return pysplashsurf.reconstruction_pipeline(x, particle_radius=r, smoothing_length=3.0, cube_size=a.voxel,
                                                    iso_surface_threshold=0.6, mesh_smoothing_iters=10,
                                                    mesh_smoothing_weights=True, mesh_cleanup=True,
                                                    multi_threading=True)[0]

    run()
    times = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        m = run()
        times.append(time.perf_counter() - t0)
    return {"ms": median_ms(times), "triangles": int(m.ncells), "threads": os.cpu_count(),
            "version": getattr(pysplashsurf, "__version__", None) or _version("pysplashsurf")}


def _version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def print_steps(steps: dict, indent: str = "    ") -> None:
    for k, v in steps.items():
        log(f"{indent}{k:32s} {v:8.0f}" if k.endswith("passes") else f"{indent}{k:32s} {v:9.2f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000", help="comma-separated particle counts")
    ap.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--voxel", type=float, default=2.0, help="grid spacing in particle radii")
    ap.add_argument("--max-nodes", type=int, default=2048)
    ap.add_argument("--steps", default="device", help="mesh_frame paths to time: device, host or device,host")
    ap.add_argument("--no-peer", action="store_true", help="leave pysplashsurf out")
    ap.add_argument("--out", help="write the results as JSON to this path")
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    paths = [s.strip() for s in a.steps.split(",") if s.strip()]
    bad = [p for p in paths if p not in ("device", "host")]
    if bad or not sizes:
        ap.error(f"--steps takes device and/or host (not {', '.join(bad)}); --sizes at least one count")
    r = 0.001
    result = {"device": str(a.device), "device_name": wp.get_device(a.device).name, "warp": wp.config.version,
              "cpu_count": os.cpu_count(), "repeats": a.repeats, "voxel_radii": a.voxel, "sizes": {}}
    for n in sizes:
        P, V = porous_slab(n, r)
        log(f"== {len(P)} particles on {a.device} ({result['device_name']})")
        res = result["sizes"][str(n)] = {"particles": int(len(P))}
        s = res["surface"] = time_surface(P, V, r, a)
        log(f"surface(): {s['ms']:.2f} ms, {s['triangles']} triangles, grid {tuple(s['grid'])}, "
            f"volume {s['volume_error_percent']:+.2f} % vs sum m/rho")
        print_steps(s["phases"])
        frame = slab_frame(P, r)
        for path in paths:
            mf = res[f"mesh_frame ({path})"] = time_mesh_frame(frame, r, a, path)
            for case, m in mf.items():
                log(f"mesh_frame, {path} path, {case}: {m['ms']:.2f} ms; ice {m['ice_triangles']} triangles "
                    f"({m['ice_volume_error_percent']:+.2f} % vs sum m/rho), solid {m['solid_triangles']}")
                print_steps(m["steps"])
        if not a.no_peer:
            peer = res["pysplashsurf"] = time_splashsurf(P, r, a)
            if "skipped" in peer:
                log(f"pysplashsurf: {peer['skipped']}")
            else:
                ours = res["mesh_frame (device)"]["next frames"]["ms"] if "device" in paths else s["ms"]
                log(f"pysplashsurf {peer['version']} ({peer['threads']} threads): {peer['ms']:.2f} ms, "
                    f"{peer['triangles']} triangles; ours (mesh_frame, next frames) {ours:.2f} ms: "
                    f"{peer['ms'] / ours:.2f}x")
        if a.out:  # written after each size: a later size that runs out of time keeps the earlier ones
            with open(a.out, "w") as f:
                json.dump(result, f, indent=1)
    if a.out:
        log(f"wrote {a.out}")


if __name__ == "__main__":
    main()
