"""Bad input makes ``glaze run`` / ``glaze validate`` exit 2 naming the file and field, writing nothing."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from glaze_core.cli import app

GOOD = textwrap.dedent("""
    [simulation]
    device = "cpu"
    dt = 10.0
    steps = 2

    [grid]
    shape = [8, 8, 1]
    cell_size = 0.0125

    [scene]
    builder = "disc"
    params = { radius = 0.04, T_disc = 283.15, T_boundary = 273.15 }

    [[pipeline]]
    slot = "conduction"
    impl = "crank_nicolson"
    params = { tolerance = 1e-6 }

    [output]
    path = "OUT/run.h5"
    every = 1
""")

# name -> (replace this, with that, text expected in the message)
CASES = {
    "malformed toml": ("dt = 10.0", "dt = = 10.0", "invalid TOML"),
    "truncated toml": (None, GOOD[: GOOD.index("[[pipeline]]") + 5], "invalid TOML"),
    "unknown key": ("steps = 2", "steps = 2\nstepz = 3", "simulation.stepz"),
    "string for number": ("dt = 10.0", 'dt = "10.0"', "simulation.dt"),
    "nan": ("dt = 10.0", "dt = nan", "simulation.dt: NaN and infinity"),
    "infinity": ("cell_size = 0.0125", "cell_size = inf", "grid.cell_size: NaN and infinity"),
    "nan in stage params": ("tolerance = 1e-6", "tolerance = nan", "pipeline[0].params.tolerance"),
    "out of range": ("dt = 10.0", "dt = -1.0", "simulation.dt"),
    "out of range param": ("tolerance = 1e-6", "tolerance = 2.0", "pipeline[0].params.tolerance"),
    "unknown stage param": ("tolerance = 1e-6", "tolerence = 1e-6", "pipeline[0].params.tolerence"),
    "unknown impl": ('impl = "crank_nicolson"', 'impl = "crank_nicholson"', "did you mean 'crank_nicolson'"),
    "unknown slot": ('slot = "conduction"', 'slot = "conductoin"', "pipeline[0].slot"),
    "unknown builder": ('builder = "disc"', 'builder = "disk"', "scene.builder"),
    "bad device": ('device = "cpu"', 'device = "gpu"', "simulation.device"),
    "bad grid": ("shape = [8, 8, 1]", "shape = [8, 0, 1]", "grid.shape"),
}


def _write(tmp_path: Path, case: str) -> Path:
    old, new, _ = CASES[case]
    text = new if old is None else GOOD.replace(old, new)
    assert text != GOOD
    path = tmp_path / "scene.toml"
    path.write_text(text.replace("OUT", str(tmp_path / "out")))
    return path


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_config_exits_2_naming_file_and_field(tmp_path, case, command):
    path = _write(tmp_path, case)
    result = CliRunner().invoke(app, [command, str(path)])
    assert result.exit_code == 2, result.output
    assert str(path) in result.output
    assert CASES[case][2] in result.output
    assert not (tmp_path / "out").exists()


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    for command in ("validate", "run"):
        result = CliRunner().invoke(app, [command, str(path)])
        assert result.exit_code == 2
        assert "nope.toml" in result.output and "no such file" in result.output


def test_good_config_validates_and_runs(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD.replace("OUT", str(tmp_path / "out")))
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 0, result.output
    assert not (tmp_path / "out").exists()  # validate writes nothing
    result = CliRunner().invoke(app, ["run", str(path)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "run.h5").is_file()


def test_read_before_write_is_rejected(tmp_path):
    """A stage reading a field that nothing earlier writes names the stage and the field."""
    text = GOOD.replace('slot = "conduction"\nimpl = "crank_nicolson"\nparams = { tolerance = 1e-6 }',
                        'slot = "exchange"\nimpl = "fourier"')
    path = tmp_path / "scene.toml"
    path.write_text(text.replace("OUT", str(tmp_path / "out")))
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "pipeline[0]" in result.output and "'particle_x'" in result.output


def test_output_field_not_held(tmp_path):
    text = GOOD.replace("every = 1", 'every = 1\nfields = ["particle_T"]')
    path = tmp_path / "scene.toml"
    path.write_text(text.replace("OUT", str(tmp_path / "out")))
    result = CliRunner().invoke(app, ["run", str(path)])
    assert result.exit_code == 2 and "output.fields[0]" in result.output
    assert not (tmp_path / "out").exists()


def test_json_config_and_nan_literal(tmp_path):
    import json

    from glaze_core.config import read_document

    doc = read_document(_write(tmp_path, "unknown key").with_name("scene.toml"))
    doc["simulation"].pop("stepz")
    good = tmp_path / "scene.json"
    good.write_text(json.dumps(doc))
    assert CliRunner().invoke(app, ["validate", str(good)]).exit_code == 0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc).replace('"dt": 10.0', '"dt": NaN'))
    result = CliRunner().invoke(app, ["validate", str(bad)])
    assert result.exit_code == 2 and "simulation.dt" in result.output
