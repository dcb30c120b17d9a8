"""What a new user reads first: scene names and listings, and refusals that say what was meant."""

from __future__ import annotations

from typer.testing import CliRunner

from glaze_core.cli import app
from glaze_core.config import parse_document, read_document
from glaze_core.errors import ConfigError
from glaze_core.plugins import default_registry


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_a_mistyped_scene_name_gets_a_did_you_mean():
    result = invoke("run", "icicle")
    assert result.exit_code == 2, result.output
    assert "did you mean 'icicles'?" in result.output and "glaze scenes" in result.output
    assert "Traceback" not in result.output


def test_shipped_scene_titles_are_distinct_and_the_listing_says_2d_or_3d():
    reg = default_registry()
    titles = {name: read_document(path).get("title", "") for name, path in reg.scenes.items()}
    assert len(set(titles.values())) == len(titles), titles
    result = CliRunner().invoke(app, ["scenes"], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    rows = {line.split("│")[1].strip(): line for line in result.output.splitlines() if line.count("│") > 3}
    for name, path in reg.scenes.items():
        shape = read_document(path)["grid"]["shape"]
        assert ("(2-D)" if 1 in shape else "(3-D)") in rows[name], (name, rows.get(name))


def _refusal(doc: dict) -> str:
    try:
        parse_document(doc)
    except ConfigError as exc:
        return str(exc)
    raise AssertionError("accepted")


def _with_T_air(value: float) -> str:
    doc = read_document(default_registry().scenes["default"])
    doc["scene"]["params"]["T_air"] = value
    from glaze_core.pipeline import plan

    try:
        plan(parse_document(doc))
    except ConfigError as exc:
        return str(exc)
    raise AssertionError("accepted")


def test_a_temperature_bound_is_given_in_kelvin_and_celsius_and_a_celsius_value_is_recognised():
    msg = _with_T_air(-5.0)
    assert "scene.params.T_air" in msg and "greater than 150 K (-123.15 °C)" in msg, msg
    assert "-5 looks like °C: -5 °C is 268.15 K" in msg, msg
    msg = _with_T_air(5000.0)  # too hot either way: no °C guess
    assert "400 K" in msg and "looks like °C" not in msg, msg


def test_a_bound_of_the_core_config_carries_its_unit():
    doc = read_document(default_registry().scenes["default"])
    doc["simulation"]["dt"] = -1.0
    msg = _refusal(doc)
    assert "simulation.dt: Input should be greater than 0 s" in msg, msg


def test_an_unknown_stage_key_lists_what_the_stage_takes():
    doc = read_document(default_registry().scenes["default"])
    freeze = next(st for st in doc["pipeline"] if st["slot"] == "freeze")
    freeze["params"]["contact_distanse"] = 2.0
    from glaze_core.pipeline import plan

    try:
        plan(parse_document(doc))
    except ConfigError as exc:
        msg = str(exc)
    else:
        raise AssertionError("accepted")
    assert "freeze/heat_balance (plugin 'ice') takes" in msg and "did you mean 'contact_distance'?" in msg, msg
