import numpy as np
from glaze_core import simulate
from glaze_core.config import read_document
from glaze_core.plugins import default_registry
reg = default_registry()
doc = read_document(reg.scenes["paper_fig8"])
doc["simulation"].update(steps=30, device="cpu", check_every=10)
doc["output"] = {"path": "/tmp/paper_fig8_probe.h5", "every": 30, "fields": ["particle_x", "particle_phase"]}
doc["observers"] = []
sim = simulate(doc)
s = sim.run(progress=False)
n = int(sim.state.particle_count.numpy()[0]) if hasattr(sim.state, "particle_count") else None
ph = sim.state.fields["particle_phase"].numpy()[:n]
print("particles", n, "capacity", doc["particles"]["capacity"], "phases", np.unique(ph, return_counts=True))
print({k: v for k, v in s.items() if "emit" in k or "overflow" in k or "discard" in k or "throttl" in k})
