"""Print the short tables of whatever ``glaze bench`` / ``glaze study`` / ``glaze study --extremes`` wrote under a folder.

    python benchmarks/summarize.py results/

Reads ``**/bench.json``, ``**/study.json`` and ``**/extremes.json``; prints the bench table (ms per step,
throughput, bytes per particle and cell, the peer ratio), the Pareto-optimal trials of every study problem,
and the stability matrix's counts and its failures.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    from glaze_lab.bench import short_table

    folder = Path((argv or sys.argv[1:] or ["results"])[0])
    found = False
    for path in sorted(folder.rglob("bench.json")):
        found = True
        r = json.loads(path.read_text())
        print(f"\n{path}")
        print(short_table(r))
        for row in r["scenes"]:
            if "stage_ms" in row:
                print(f"  {row['scene']:24s} " + " ".join(f"{k.split('/')[0]} {v:.3f}" for k, v in row["stage_ms"].items()))
    for path in sorted(folder.rglob("study.json")):
        found = True
        r = json.loads(path.read_text())
        print(f"\n{path} ({r['device']}, {r['device_name']}): Pareto-optimal trials")
        for t in r.get("trials", []):
            if t["pareto"] or t["status"] != "ok":
                err = f"{t['error']:.3g}" if t["error"] is not None else "-"
                cost = f"{t['cost_s']:.4g}" if t["cost_s"] is not None else "-"
                print(f"  {t['problem']:10s} {t['knob']:20s} {t['setting']:34s} cost {cost:>9s} s  error {err:>9s}"
                      f"{'' if t['status'] == 'ok' else '  ' + t['status'] + ': ' + t['message'][:90]}")
    for path in sorted(folder.rglob("extremes.json")):
        found = True
        r = json.loads(path.read_text())
        cells = r.get("cells", [])
        counts = {s: sum(c["status"] == s for c in cells) for s in ("completed", "clean_error", "failure")}
        print(f"\n{path} ({r['device']}): {counts['completed']} completed, {counts['clean_error']} clean errors, "
              f"{counts['failure']} failures of {len(cells)} cells")
        for c in cells:
            if c["status"] != "completed":
                print(f"  {c['status']:11s} {c['axis']:18s} {c['value']:>10s} {c['scene']:9s} {c['message'][:150]}")
    if not found:
        print(f"nothing found under {folder}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
