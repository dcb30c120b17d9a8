"""Where the ice sits on a branch run, and whether it is aligned with the grid.

Usage: python examples/branch/ice_profile.py RUN.h5 [RUN2.h5 ...]

For the last snapshot of each run (the scene and grid are read from the file's ``config``):

- ice mass, and the ice within 4 cells of the branch surface ("on the branch");
- coverage and thickness around the branch: each ice particle's angle φ about the nearest
  point of the branch axis (0 = straight up, ±180° = straight down, in the plane normal to
  the axis), and its distance from the axis minus the branch radius; reported for the top
  (|φ| < 60°), the sides and the bottom (|φ| > 120°), as in the paper's Fig. 8;
- grid alignment, two measures: (1) the Rayleigh statistic R_a = |⟨exp(2πi·s_a)⟩| of the ice
  particles' fractional cell coordinates s_a = ((x_a − origin_a)/h) mod 1 along each axis a —
  ice stacked in grid-aligned rows (particles pushed to cell faces) clusters s_a and gives
  R_a ≫ 1/√N, uniformly spread ice gives R_a ≈ 1/√N; (2) the angular spectrum of the ice
  count over φ (72 bins): the ratio of the 4th harmonic (the grid's 90° symmetry) to the mean
  of the 3rd and 5th;
- packing of the top deposit: the volume fraction of ice in the shell over the top (|φ| < 60°) from
  the branch surface to the 90th-percentile thickness, ice particles counted as spheres of r_d, the
  shell as long as the ice's extent along the axis (random close packing of spheres: 0.64; a porous
  deposit of drops frozen where they touched: much less).
"""

from __future__ import annotations

import json
import sys

import h5py
import numpy as np

ICE = 2


def axis_frames(polylines):
    """Segments (a, b) of every branch polyline [m]."""
    segs = []
    for poly in polylines:
        p = np.asarray(poly, float)
        segs.extend(zip(p[:-1], p[1:], strict=True))
    return segs


def nearest_on_axis(x: np.ndarray, segs) -> tuple[np.ndarray, np.ndarray]:
    """(nearest axis point, unit tangent there) for each position."""
    best = np.full(len(x), np.inf)
    foot = np.zeros_like(x)
    tang = np.zeros_like(x)
    for a, b in segs:
        t = b - a
        L2 = float(t @ t)
        s = np.clip((x - a) @ t / L2, 0.0, 1.0)
        q = a + s[:, None] * t
        d = np.linalg.norm(x - q, axis=1)
        m = d < best
        best[m], foot[m], tang[m] = d[m], q[m], t / np.sqrt(L2)
    return foot, tang


def profile(path: str) -> dict:
    with h5py.File(path, "r") as f:
        cfg = json.loads(f.attrs["config"])
        last = sorted(f["snapshots"].keys())[-1]
        g = f["snapshots"][last]
        x = g["particle_x"][:]
        ph = g["particle_phase"][:]
        m = g["particle_mass"][:]
        t = float(g.attrs["time"])
    scene = cfg["scene"]["params"]
    R = float(scene["radius"])
    h = float(cfg["grid"]["cell_size"])
    origin = np.asarray(cfg["grid"]["origin"], float)
    ice = ph == ICE
    xi, mi = x[ice], m[ice]
    foot, tang = nearest_on_axis(xi, axis_frames(scene["polylines"]))
    r = xi - foot
    up = np.array([0.0, 1.0, 0.0])
    up_n = up[None, :] - (tang @ up)[:, None] * tang  # "up" in the plane normal to the axis
    up_n /= np.linalg.norm(up_n, axis=1, keepdims=True)
    side = np.cross(tang, up_n)
    phi = np.degrees(np.arctan2(np.einsum("ij,ij->i", r, side), np.einsum("ij,ij->i", r, up_n)))
    dist = np.linalg.norm(r, axis=1) - R
    on = dist < 4.0 * h  # on the branch: within 4 cells of its surface (hanging ice further down is not)
    regions = {"top": np.abs(phi) < 60, "sides": (np.abs(phi) >= 60) & (np.abs(phi) <= 120),
               "bottom": np.abs(phi) > 120}
    out = {"run": path, "time_s": t, "ice_g": 1e3 * float(mi.sum()), "ice_on_branch_g": 1e3 * float(mi[on].sum())}
    for name, sel in regions.items():
        s = sel & on
        out[f"{name}_ice_g"] = 1e3 * float(mi[s].sum())
        out[f"{name}_thickness_mm"] = 1e3 * float(np.percentile(dist[s], 90)) if s.sum() >= 5 else 0.0
    n = max(int(ice.sum()), 1)
    frac = ((xi - origin) / h) % 1.0
    dims = [a for a in range(3) if cfg["grid"]["shape"][a] > 1]
    out["rayleigh"] = {"xyz"[a]: float(np.abs(np.exp(2j * np.pi * frac[:, a]).mean())) for a in dims}
    out["rayleigh_uniform"] = 1.0 / np.sqrt(n)
    r_d = float(cfg["particles"]["radius"])
    top = regions["top"] & on & (dist <= out["top_thickness_mm"] * 1e-3)
    if top.sum() >= 5:
        axial = np.einsum("ij,ij->i", foot, tang)  # position along the (piecewise) axis, for its ice extent
        length = float(np.ptp(axial[top]))
        t90 = out["top_thickness_mm"] * 1e-3
        shell = (120.0 / 360.0) * np.pi * ((R + t90) ** 2 - R**2) * length
        out["top_packing"] = float(top.sum() * 4.0 / 3.0 * np.pi * r_d**3 / shell)
    hist, _ = np.histogram(phi[on], bins=72, range=(-180, 180))
    spec = np.abs(np.fft.rfft(hist - hist.mean()))
    out["harmonic4_over_3_5"] = float(spec[4] / max(0.5 * (spec[3] + spec[5]), 1e-12))
    return out


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(json.dumps(profile(p), indent=1))
