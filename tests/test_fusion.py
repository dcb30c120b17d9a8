"""G2P fused into the advection (``advect/rk`` with ``gather = "flip"``) on every device present: the same
run as the separate ``g2p/flip`` + ``advect/rk`` pair, and a clear error for a pipeline that would gather twice."""

from __future__ import annotations

import numpy as np
import pytest

from glaze_core import ConfigError, simulate
from glaze_core.config import read_document
from glaze_core.phases import WATER
from glaze_core.plugins import default_registry
from glaze_flip.presets import flip_document, fuse_g2p

FIELDS = ("particle_x", "particle_v", "particle_phase", "particle_in_flight")


def final_state(doc):
    sim = simulate(doc)
    sim.run(progress=False)
    return sim, {name: sim.state.live_particles(name) for name in FIELDS if sim.state.has(name)}


def assert_same_run(doc, fused_doc):
    sim_a, a = final_state(doc)
    sim_b, b = final_state(fused_doc)
    assert "g2p" not in [st.slot for st in sim_b.stages] and "g2p" in [st.slot for st in sim_a.stages]
    assert a["particle_x"].shape == b["particle_x"].shape
    np.testing.assert_array_equal(a["particle_phase"], b["particle_phase"])
    np.testing.assert_allclose(b["particle_x"], a["particle_x"], rtol=0, atol=1e-6)  # [m]
    np.testing.assert_allclose(b["particle_v"], a["particle_v"], rtol=0, atol=1e-5)  # [m/s]
    return sim_a, a


@pytest.mark.parametrize("flip_ratio", [0.95, 0.0])
def test_fused_g2p_is_the_separate_pair_on_a_sloshing_block(device, flip_ratio):
    """A 3-D block released off-centre in a closed box: the liquid sloshes against walls and floor."""
    h = 0.02
    doc = flip_document(shape=(10, 10, 6), cell_size=h, dt=4e-3, steps=40, device=device,
                        liquid=[((0.0, 0.0, 0.0), (0.08, 0.12, 0.12))], jitter=0.3,
                        g2p_params={"flip_ratio": flip_ratio}, advect_params={"max_speed": 5.0})
    sim, a = assert_same_run(doc, fuse_g2p(doc))
    assert np.abs(a["particle_v"]).max() > 0.3  # it really moved: the comparison is not of a liquid at rest


def test_fused_g2p_is_the_separate_pair_on_the_default_scene(device):
    """The shipped default scene (ballistic rain landing on the branch and on its film, exchange, conduction,
    sticking, freeze), 150 steps."""
    doc = read_document(default_registry().scenes["default"])
    doc["simulation"].update(device=device, steps=150)
    doc["observers"] = []
    doc.pop("output", None)
    doc.pop("checkpoint", None)
    sim, a = assert_same_run(doc, fuse_g2p(doc))
    film = (a["particle_phase"] <= int(WATER)) & (a["particle_in_flight"] == 0)
    assert film.sum() >= 20, film.sum()  # rain landed: a film on the grid, which both paths gathered


def test_a_g2p_stage_beside_the_fused_gather_is_refused():
    doc = flip_document(shape=(4, 4, 1), cell_size=0.01, dt=4e-3, steps=1, liquid=[((0, 0, 0), (0.02, 0.02, 0.01))])
    for st in doc["pipeline"]:
        if st["slot"] == "advect":
            st["params"]["gather"] = "flip"
    with pytest.raises(ConfigError) as err:
        simulate(doc)
    msg = str(err.value)
    assert "pipeline[3].slot" in msg and "advect/rk" in msg and "g2p/flip" in msg, msg


def test_a_flip_ratio_without_the_fused_gather_is_refused():
    doc = flip_document(shape=(4, 4, 1), cell_size=0.01, dt=4e-3, steps=1, liquid=[((0, 0, 0), (0.02, 0.02, 0.01))],
                        advect_params={"flip_ratio": 0.5})
    with pytest.raises(ConfigError, match=r"pipeline\[4\].*flip_ratio is the fused gather's"):
        simulate(doc)


def test_fuse_g2p_names_what_it_cannot_fuse():
    doc = flip_document(shape=(4, 4, 1), cell_size=0.01, dt=4e-3, steps=1, transfer="apic")
    with pytest.raises(ValueError, match="g2p/flip directly followed by advect/rk.*g2p/apic"):
        fuse_g2p(doc)
