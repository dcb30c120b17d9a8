"""Where the ice of a finished icicle run sits: ``python examples/icicles/extent.py [glaze-out/icicles/icicles.h5]``.

Prints, for the last snapshot, the ice mass, the mass-weighted x of the ice against the
centre of the emitter (how far downslope it froze) and how far the lowest ice particle
lies below the lowest branch particle (> 0: ice hangs below the branch)."""

import sys

import numpy as np

from glaze_core.output import read_snapshots

path = sys.argv[1] if len(sys.argv) > 1 else "glaze-out/icicles/icicles.h5"
config, snaps = read_snapshots(path)
emit = next(st for st in config["pipeline"] if st["slot"] == "emit")["params"]
rain_x = 0.5 * (emit["emitter_min"][0] + emit["emitter_max"][0])
s = snaps[-1]
ph, x, m = s["particle_phase"], s["particle_x"], s["particle_mass"].astype(float)
ice, solid = ph == 2, ph == 3
if not ice.any():
    print(f"t = {s['time']:.3g} s: no ice")
    sys.exit(0)
cx = float(np.sum(x[ice, 0] * m[ice]) / m[ice].sum())
below = float(x[solid, 1].min() - x[ice, 1].min())
print(f"t = {s['time']:.3g} s: ice {m[ice].sum() * 1e3:.3f} g, centroid {1e3 * (cx - rain_x):.1f} mm downslope of the "
      f"rain centre, lowest ice {1e3 * below:.1f} mm below the branch's lowest point")
