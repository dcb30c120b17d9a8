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
mesh, so the time is what a caller waits for.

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

if __name__ == "__main__":
    main()
