"""Windward/leeward ice of a finished wind run: ``python examples/wind/windward.py [glaze-out/wind/wind.h5]``.

Reads the last snapshot and prints the ice mass on the windward (x < cylinder centre) and
leeward halves and their ratio."""

import sys

from glaze_core.output import read_snapshots
from glaze_core.phases import ICE

path = sys.argv[1] if len(sys.argv) > 1 else "glaze-out/wind/wind.h5"
config, snaps = read_snapshots(path)
centre = config["scene"]["params"]["centre"][0]
wind = config["scene"]["params"]["wind"][0]
s = snaps[-1]
ice = s["particle_phase"] == ICE
x, m = s["particle_x"][ice], s["particle_mass"][ice].astype(float)
upwind = x[:, 0] < centre if wind > 0 else x[:, 0] > centre
w, l = m[upwind].sum(), m[~upwind].sum()
print(f"t = {s['time']:.3g} s: windward ice {w * 1e3:.3f} g, leeward {l * 1e3:.3f} g, ratio {w / max(l, 1e-30):.2f}")
