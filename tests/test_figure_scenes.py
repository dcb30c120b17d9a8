"""The paper's figure scenes (``paper_fig8|9|10`` and their ``_storm`` twins) and ``glaze run --refine K``."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from glaze_core.plugins import default_registry
from glaze_core.refine import refine_document
from glaze_ice import figure_scenes as fs

from .conftest import run_glaze

NAMES = fs.scene_names()


def test_the_six_figure_scenes_are_shipped_and_are_what_the_builder_makes():
    reg = default_registry()
    assert set(NAMES) == {"paper_fig8", "paper_fig9", "paper_fig10", "paper_fig8_storm", "paper_fig9_storm",
                          "paper_fig10_storm"}
    for name in NAMES:
        path = reg.scenes[name]
        text = open(path, encoding="utf-8").read()
        assert text == fs.scene_text(name), f"{path} is stale: run python -m glaze_ice.figure_scenes"
        parsed = tomllib.loads(text)
        want = json.loads(json.dumps(fs.figure_document(name.removesuffix("_storm"), name.endswith("_storm"))))
        assert parsed.keys() == want.keys() and parsed["pipeline"][0]["impl"] == want["pipeline"][0]["impl"]
        for key in ("grid", "particles", "output", "observers"):
            assert parsed[key] == want[key]
        assert parsed["scene"]["params"]["radius"] == pytest.approx(want["scene"]["params"]["radius"], rel=1e-11)


def test_figure_scenes_have_the_papers_set_up_and_the_storm_twin_differs_only_in_the_freezing_preset():
    for base in ("paper_fig8", "paper_fig9", "paper_fig10"):
        paper, storm = fs.figure_document(base), fs.figure_document(base, storm=True)
        assert paper["grid"]["shape"] == [128, 128, 128] and paper["simulation"]["steps"] == 10_000
        assert paper["scene"]["builder"] == "branch"
        assert paper["scene"]["params"]["rain_rate"] == pytest.approx(25.0 / 3.6e6)  # Table 2's 25 mm/h
        fz = {st["slot"]: st for st in paper["pipeline"]}["freeze"]["params"]
        fz_storm = {st["slot"]: st for st in storm["pipeline"]}["freeze"]["params"]
        assert fz["preset"] == "paper" and fz["L_e"] == pytest.approx(2.498e6)
        assert fz_storm == {"contact_distance": fz["contact_distance"], "preset": "physical"}
        strip = [{k: v for k, v in st.items() if st["slot"] != "freeze"} for st in storm["pipeline"]]
        assert strip == [{k: v for k, v in st.items() if st["slot"] != "freeze"} for st in paper["pipeline"]]
    fig9 = fs.figure_document("paper_fig9")["scene"]["params"]
    assert fig9["T_air"] > 273.15 > fig9["T_solid"]
    fig10 = fs.figure_document("paper_fig10")
    emit = {st["slot"]: st for st in fig10["pipeline"]}["emit"]["params"]
    centre_x = fig10["scene"]["params"]["polylines"][0][0][0]
    assert fig10["scene"]["params"]["wind"] == [5.0, 0.0, 0.0] and emit["emitter_max"][0] < centre_x  # upwind


@pytest.mark.parametrize("name", ["paper_fig8", "paper_fig9_storm", "paper_fig10"])
def test_a_figure_scene_runs_a_few_steps_at_its_full_size(tmp_path, name):
    r = run_glaze("run", name, "--steps", "2", "--device", "cpu", "--output", str(tmp_path / f"{name}.h5"), "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / f"{name}.h5").is_file()


# ----------------------------------------------------------------------------- --refine


def tiny_glaze(steps: int = 20) -> dict:
    from glaze_ice.lab import glaze_scene

    doc, _ = glaze_scene(8, "cpu", steps=steps, time_lapse=50.0)
    doc["simulation"]["check_every"] = steps
    return doc


def test_refine_keeps_the_box_and_the_rain_and_makes_cells_and_particles_finer():
    reg = default_registry()
    doc = tiny_glaze()
    ref = refine_document(doc, 2, reg)
    assert doc == tiny_glaze(), "the original document is not changed"
    g0, g1 = doc["grid"], ref["grid"]
    assert np.allclose(np.multiply(g1["shape"], g1["cell_size"]), np.multiply(g0["shape"], g0["cell_size"]))
    assert g1["shape"] == [16, 16, 16] and ref["particles"]["radius"] == pytest.approx(doc["particles"]["radius"] / 2)
    assert ref["particles"]["capacity"] == 8 * doc["particles"]["capacity"]
    assert ref["scene"] == doc["scene"]  # weather, rain rate, time-lapse and geometry in metres: unchanged
    st0 = {st["slot"]: st["params"] for st in doc["pipeline"]}
    st1 = {st["slot"]: st["params"] for st in ref["pipeline"]}
    assert st1["emit"]["emitter_min"] == st0["emit"]["emitter_min"] and st1["emit"]["emitter_max"] == st0["emit"]["emitter_max"]
    assert st1["emit"]["max_particles_per_drop"] == 8 * 64
    assert st1["advect"]["max_substeps"] == 2 * 64
    assert st1["sticking"]["kappa_scale"] == pytest.approx(st0["sticking"].get("kappa_scale", 1.0) / 4)
    assert refine_document(doc, 1, reg) is doc
    assert ref["simulation"] == doc["simulation"]  # same dt, steps: step N is the same time


def test_a_refined_run_delivers_the_same_rain_mass(tmp_path):
    """×1 and ×2 of a tiny glaze scene: the emitted rain mass after 20 steps is k·ρ_w·R·A·t in both."""
    from glaze_core import simulate

    reg = default_registry()
    masses = []
    for k in (1, 2):
        doc = refine_document(tiny_glaze(), k, reg)
        doc["output"] = {"path": str(tmp_path / f"x{k}.h5"), "every": 20, "fields": ["rain_mass_emitted"]}
        sim = simulate(doc)
        sim.run(progress=False)
        masses.append(float(sim.state.fields["rain_mass_emitted"].numpy().sum()))
    doc = tiny_glaze()
    p = doc["scene"]["params"]
    emit = {st["slot"]: st["params"] for st in doc["pipeline"]}["emit"]
    area = (emit["emitter_max"][0] - emit["emitter_min"][0]) * (emit["emitter_max"][2] - emit["emitter_min"][2])
    want = 1000.0 * p["rain_rate"] * p["time_lapse"] * area * doc["simulation"]["dt"] * 20
    drop = 1000.0 * np.pi / 6 * 0.006 ** 3  # the largest drop's mass: the account is exact to a drop
    assert masses[0] == pytest.approx(want, abs=drop) and masses[1] == pytest.approx(want, abs=drop)
    assert abs(masses[0] - masses[1]) < drop


def test_refine_from_the_command_line_and_its_refusals(tmp_path):
    doc = tiny_glaze(steps=2)
    doc["output"] = {"path": str(tmp_path / "out" / "tiny.h5"), "every": 2}
    (tmp_path / "tiny.json").write_text(json.dumps(doc))
    r = run_glaze("run", str(tmp_path / "tiny.json"), "--refine", "2", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "out_x2" / "tiny.h5").is_file() and not (tmp_path / "out").exists()  # the ×1 run is kept
    for bad in ("0", "9"):
        r = run_glaze("run", str(tmp_path / "tiny.json"), "--refine", bad)
        assert r.returncode == 2 and f"--refine {bad}" in r.stderr
    r = run_glaze("run", "branch", "--refine", "2")  # a 2-D section
    assert r.returncode == 2 and "2-D" in r.stderr
