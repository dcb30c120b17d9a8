"""Bitwise comparison of two glaze runs: every dataset of every snapshot, and the JSON summary (minus timings).

Usage: python3 compare_runs.py BEFORE AFTER   (BEFORE.h5 + BEFORE.json from `glaze run ... --output BEFORE.h5 --json`)
"""
import json
import sys

import h5py
a, b = sys.argv[1], sys.argv[2]
fa, fb = h5py.File(a + ".h5"), h5py.File(b + ".h5")
bad = 0
assert list(fa["snapshots"]) == list(fb["snapshots"]), "snapshot lists differ"
for s in fa["snapshots"]:
    for k in fa["snapshots"][s]:
        x, y = fa["snapshots"][s][k][()], fb["snapshots"][s][k][()]
        if x.shape != y.shape or x.tobytes() != y.tobytes():
            bad += 1; print("DIFF", s, k, x.shape, y.shape)
ja, jb = json.load(open(a + ".json")), json.load(open(b + ".json"))
for k in sorted(set(ja) | set(jb)):
    if k in ("wall_s", "stage_ms_per_substep", "output") or "ms" in k: continue
    if ja.get(k) != jb.get(k):
        bad += 1; print("JSON DIFF", k, ja.get(k), jb.get(k))
ice = [k for k in ja if k.endswith("ice_mass_kg") or k == "ledger.ice_kg"]
for k in ice: print(f"{k}: before {ja[k]!r} after {jb.get(k)!r}")
print("IDENTICAL" if not bad else f"{bad} differences", len(list(fa['snapshots'])), "snapshots")
