"""Time the surface reconstruction (glaze_surface.reconstruct) of N particles on one device.

A porous slab of N particles (a layer of ice on a plane, particle radius r = 1 mm, spacing
2r, each particle holding 60 % of its lattice cell, jittered by 0.3 r) is meshed with the
defaults of ``glaze mesh`` (kernel support 6 r) but a voxel of 2 r (one node per particle
spacing). Printed: the median wall time of ``Reconstructor.surface`` over the repeats (after
one warm-up that compiles the kernels), the triangle count and the volume error against
Σ m/ρ; then, from as many repeats again with ``Reconstructor.timings`` on (the device
synchronised after each phase, so their sum exceeds the plain time a little), the median
time of each phase: upload of the points, neighbourhoods + anisotropy (hash grid, Yu & Turk
kernels), splat, histogram, marching cubes (all passes of the level search) and their count,
mesh volume (a read-back per pass), mesh to host. ``surface()`` ends with a host copy of the
mesh, so the time is what a caller waits for. Last, the whole path that ``glaze mesh`` and the surface
observer run on a frame (``meshing.mesh_frame``): the same slab as ice on a one-particle layer of
solid below it, so the ice is meshed on the branch (compaction of the porous layer, thin features) and
Taubin-smoothed, and the solid meshed too; its median over the repeats.

    python benchmarks/bench_surface.py --particles 1000000 --device cuda:0   # the H100 target: <= 20 ms
    python benchmarks/bench_surface.py --particles 20000 --device cpu
"""

from __future__ import annotations

import argparse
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


def time_mesh_frame(P: np.ndarray, r: float, a) -> float:
    """Median seconds of ``mesh_frame`` on the slab as ice over a solid layer one spacing below it."""
    from glaze_core.materials import Materials
    from glaze_core.phases import ICE, SOLID
    from glaze_surface.meshing import Frame, SurfaceParams, mesh_frame

    layer = P[P[:, 1] < P[:, 1].min() + r].copy()
    layer[:, 1] -= 2 * r
    x = np.concatenate([P, layer]).astype(np.float32)
    phase = np.concatenate([np.full(len(P), int(ICE)), np.full(len(layer), int(SOLID))]).astype(np.int32)
    mass = np.full(len(x), 917.0 * 0.6 * (2 * r) ** 3, dtype=np.float32)
    params = SurfaceParams(voxel=a.voxel, max_nodes=a.max_nodes, phases=["ice", "solid"])
    frame = Frame(step=0, time=0.0, x=x, phase=phase, mass=mass)
    mesh_frame(frame, params, r, Materials(), device=a.device)  # warm-up
    times = []
    for _ in range(a.repeats):
        wp.synchronize_device(a.device)
        t0 = time.perf_counter()
        mesh_frame(frame, params, r, Materials(), device=a.device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=1_000_000)
    ap.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--voxel", type=float, default=2.0, help="grid spacing in particle radii")
    ap.add_argument("--max-nodes", type=int, default=2048)
    a = ap.parse_args()

    from glaze_surface.reconstruct import Reconstructor

    r = 0.001
    P, V = porous_slab(a.particles, r)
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
    rec.timings = None
    whole = time_mesh_frame(P, r, a)
    lower, dx, shape = rec.grid(P)
    print(f"device {a.device} ({wp.get_device(a.device).name}), {len(P)} particles, grid {tuple(shape)} "
          f"nodes, voxel {dx * 1e3:.3g} mm")
    print(f"surface(): median {1e3 * statistics.median(times):.2f} ms over {a.repeats}; {len(s.faces)} triangles; "
          f"volume {s.volume:.5g} m^3 vs sum m/rho {s.target_volume:.5g} m^3 "
          f"({100 * (s.volume / s.target_volume - 1):+.2f} %)")
    print("per phase (median of the synchronised repeats):")
    for k, v in phases.items():
        if k.endswith("passes"):
            print(f"  {k:30s} {statistics.median(v):8.0f}")
        else:
            print(f"  {k:30s} {1e3 * statistics.median(v):8.2f} ms")
    print(f"mesh_frame() (ice on a solid layer: compaction, thin features, Taubin; solid meshed too): median "
          f"{1e3 * whole:.2f} ms over {a.repeats}")

if __name__ == "__main__":
    main()
