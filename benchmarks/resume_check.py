"""Does a run stopped and resumed from its checkpoint end where the uninterrupted run ends, on a device?

Runs the scene three times with ``glaze run`` (each in its own process): A and B straight
through, C stopped after ``--stop`` steps and resumed (``--resume``) to the end. Compares
the final checkpoints field by field (particle fields as sorted values): C against A (what resuming costs) beside B against
A (how far two identical runs already differ: on CUDA, atomic additions in a different
order make runs differ in the last bits). On the CPU both must be exactly zero.

    python benchmarks/resume_check.py --device cuda:0            # the default scene, 2000 steps
    python benchmarks/resume_check.py --device cpu --steps 200   # bitwise on CPU

Prints one line per field (max |C-A|, max |B-A|) and exits 1 if C-A exceeds
``--rtol`` × max|A| + B-A anywhere.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np


def glaze(*args: str, cwd: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "glaze_core.cli", "run", *args], cwd=cwd, capture_output=True,
                          text=True)
    if proc.returncode != 0:
        sys.exit(f"glaze run {' '.join(args)} failed:\n{proc.stderr[-3000:]}")


def fields(path: Path) -> dict[str, np.ndarray]:
    """Every field of a checkpoint; particle fields as their live values sorted per component (on CUDA the
    slot a new drop gets depends on the order of atomic additions, so slots are not comparable)."""
    with h5py.File(path, "r") as f:
        n = int(f["particle_count"][0])
        out = {}
        for k, ds in f["fields"].items():
            a = ds[()]
            if ds.attrs.get("location") == "particle" or (k.startswith("particle_") and a.ndim >= 1
                                                          and a.shape[0] == f["fields/particle_x"].shape[0]):
                a = np.sort(a[:n].reshape(n, -1), axis=0)
            out[k] = a
        out["particle_count"] = f["particle_count"][()]
        return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="default")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--stop", type=int, default=None, help="stop C after this step (default: steps/2 + 1)")
    ap.add_argument("--rtol", type=float, default=1e-4)
    a = ap.parse_args()
    stop = a.stop or a.steps // 2 + 1
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        common = ["--device", a.device, "--checkpoint-every", str(a.steps)]
        for run in ("A", "B"):
            glaze(a.scene, *common, "--steps", str(a.steps), "--output", f"{run}/run.h5", cwd=d)
        glaze(a.scene, *common, "--steps", str(stop), "--output", "C/run.h5", cwd=d)
        glaze(a.scene, *common, "--steps", str(a.steps), "--resume", "C/run.h5", cwd=d)
        final = f"run.h5.ckpt/ckpt_{a.steps:06d}.h5"
        A, B, C = (fields(d / r / final) for r in "ABC")
    print(f"scene {a.scene}, device {a.device}, {a.steps} steps, C stopped after step {stop} and resumed")
    print(f"{'field':28s} {'max|C-A|':>12s} {'max|B-A|':>12s} {'max|A|':>12s}")
    bad = False
    for k in A:
        if A[k].shape != C[k].shape or A[k].shape != B[k].shape:
            print(f"{k:28s} shapes differ: A {A[k].shape}, B {B[k].shape}, C {C[k].shape}")
            bad = True
            continue
        ca = float(np.max(np.abs(C[k].astype(np.float64) - A[k]))) if A[k].size else 0.0
        ba = float(np.max(np.abs(B[k].astype(np.float64) - A[k]))) if A[k].size else 0.0
        scale = float(np.max(np.abs(A[k]))) if A[k].size else 0.0
        flag = ca > a.rtol * scale + ba
        bad |= flag
        print(f"{k:28s} {ca:12.4g} {ba:12.4g} {scale:12.4g}{'  <- beyond tolerance' if flag else ''}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
