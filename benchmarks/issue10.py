"""Issue 10's whole target table in one command: two ``glaze bench`` runs in one process, merged.

    python3 benchmarks/issue10.py --out results/issue10            # on one GPU (about 5 minutes on an H100)
    python3 benchmarks/issue10.py --out /tmp/i10 --device cpu --small   # a smoke run of the same code on a CPU

Run 1 (``main/``): ``paper_branch``, ``dam_break`` and ``dam_break_fused`` (G2P fused into the advection) at
128³, the empty-domain series ``scale_grid`` at
128³, 256³, 512³ (the same ~20,000-particle cube: ×8 and ×64 the box), the shipped ``default_scene``, and
Warp's APIC example beside the dam break. Run 2 (``large/``): ``scale_particles`` with 10 M particles in a
256³ box (issue 10: "10 M particles on a 256³ grid must fit and run"). The merged ``bench.json`` /
``bench.md`` under ``--out`` hold every row and the targets computed over all of them
(``glaze_lab.bench.check_targets``); the short table and the targets are printed last. Each run writes
its own folder after every scene, so a run cut short keeps what it finished. With ``--particle-order`` a
third run (``order/``) times the dam break with its particles shuffled, sorted on the host, and sorted by cell on
the device every 1 and 10 steps (``particles.sort_every``; the bench's ``particle_order`` group): whether keeping
the store sorted pays, and what the device sort costs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    from glaze_lab.bench import check_targets, run_bench, short_table, write_outputs
    from glaze_lab.cases import BenchOptions

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/issue10"))
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--no-peer", action="store_true", help="leave out Warp's APIC example (its own compile and run)")
    ap.add_argument("--peer-timeout", type=float, default=300.0, help="seconds the APIC example may take [s]")
    ap.add_argument("--particle-order", action="store_true",
                    help="a third run: the dam break shuffled, sorted, and sorted on the device every 1 and 10 steps")
    ap.add_argument("--small", action="store_true",
                    help="CPU-sized smoke run: 16³ named scenes, grid series 8, 16, 32, 20,000 particles in 32³")
    ap.add_argument("--grid-series", default="128,256,512", help="boxes of the empty-domain series (full size) [cells]")
    ap.add_argument("--main-scenes", default="paper_branch,dam_break,dam_break_fused,scale_grid,default_scene",
                    help="scene groups of run 1, in order")
    ap.add_argument("--no-large", action="store_true", help="leave out run 2 (10 M particles in 256³)")
    a = ap.parse_args(argv)
    command = "python3 benchmarks/issue10.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.small:
        main_opt = dict(n=16, paper_particles=1000, grid_series=(8, 16, 32), grid_series_particles=500, copy_mib=32)
        large_opt = dict(n=32, particle_series=(20_000,), copy_mib=32)
    else:
        main_opt = dict(n=128, grid_series=tuple(int(v) for v in a.grid_series.split(",")))
        large_opt = dict(n=256, particle_series=(10_000_000,))
    common = dict(device=a.device, steps=a.steps, warmup=a.warmup)
    t0 = time.perf_counter()
    main_scenes = tuple(a.main_scenes.split(","))
    runs = [run_bench(BenchOptions(scenes=main_scenes, peer=not a.no_peer, peer_timeout_s=a.peer_timeout, **main_opt,
                                   **common), a.out / "main",
                      command=command + "  [run 1: main]")]
    if not a.no_large:
        runs.append(run_bench(BenchOptions(scenes=("scale_particles",), peer=False, **large_opt, **common),
                              a.out / "large", command=command + "  [run 2: large]"))
    if a.particle_order:
        runs.append(run_bench(BenchOptions(scenes=("particle_order",), peer=False, **main_opt, **common),
                              a.out / "order", command=command + "  [run 3: particle order]"))
    merged = dict(runs[0])
    merged["command"] = command
    merged["scenes"] = [row for r in runs for row in r["scenes"]]
    merged["copy_bandwidth_runs"] = [r["copy_bandwidth"] for r in runs]
    merged["targets"] = check_targets(merged["scenes"], merged["peer"])
    merged["finished_utc"] = runs[-1]["finished_utc"]
    merged["wall_s"] = time.perf_counter() - t0
    write_outputs(merged, a.out)
    print(f"wrote {a.out / 'bench.json'} and {a.out / 'bench.md'} ({merged['wall_s']:.0f} s)")
    print(short_table(merged))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
