"""Every row of issue 9's table of bad inputs, at least one case each: exit 2 (3 for a fault
found while running), one message naming the file and the field or stage, no traceback,
no raw control characters, and the earlier run in the same place byte-identical."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest

from glaze_core import Stage, hookimpl
from glaze_core.output import read_snapshots
from glaze_core.plugins import default_registry

from .bad_inputs import (TINY_BRANCH, TINY_DISC, Previous, check_refused, invoke, make_template, scene,
                         snapshot_tree, write_json)


@pytest.fixture(scope="session")
def template(tmp_path_factory):
    root = tmp_path_factory.mktemp("template")
    return lambda: make_template(root)


@pytest.fixture
def prev(tmp_path, template):
    return Previous(tmp_path / "out", template)


def bad(tmp_path, prev, base=TINY_DISC, name="scene.json", **edits):
    return write_json(tmp_path / name, scene(base, prev.index, **edits))


# -- rich markup in user strings ---------------------------------------------------------------------

@pytest.mark.parametrize("text", ["[/x]", "[bold red]X", "[/]", "[link=file:///etc]y[/link]"])
def test_markup_in_a_name_is_shown_not_interpreted(tmp_path, prev, text):
    path = bad(tmp_path, prev, **{"pipeline__0__impl": text})
    errors = check_refused(invoke("run", path), str(path), "pipeline[0].impl", previous=prev)
    assert repr(text) in errors[0]


def test_markup_in_an_unknown_key(tmp_path, prev):
    path = bad(tmp_path, prev, **{"simulation__[bold]x[/]": 1})
    check_refused(invoke("validate", path), "simulation.[bold]x[/]", previous=prev)


def test_a_valid_scene_at_a_path_with_markup_runs_and_prints_its_summary(tmp_path):
    folder = tmp_path / "a[" / "[bold]b"
    folder.mkdir(parents=True)
    path = write_json(folder / "s[red].json", scene(TINY_DISC, folder / "run.h5"))
    result = invoke("run", path)
    assert result.exit_code == 0, result.output
    assert "a[/[bold]b" in result.output.replace("\n", "")


# -- control characters ------------------------------------------------------------------------------

@pytest.mark.parametrize("key", ["\u001b[2J\u001b[31mred", "a\nerror: forged", "\u202eevil", "bell\x07"])
def test_control_characters_in_a_key_are_escaped(tmp_path, prev, key):
    path = bad(tmp_path, prev, **{f"simulation__{key}": 1})
    errors = check_refused(invoke("run", path), str(path), previous=prev)
    assert len(errors) == 1  # a newline cannot forge a second error line


# -- nesting -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, suffix", [
    ('{"title": ' + "[" * 600 + "]" * 600 + "}", ".json"),
    ('{"title": ' + '{"a": ' * 600 + "1" + "}" * 600 + "}", ".json"),
    ("title = " + "[" * 600 + "]" * 600 + "\n", ".toml"),
    ("x = " + "{a = " * 600 + "1" + "}" * 600 + "\n", ".toml"),
    ("[" + ".".join(["a"] * 3000) + "]\nx = 1\n", ".toml"),
])
def test_deep_nesting_is_refused_before_parsing(tmp_path, prev, text, suffix):
    path = tmp_path / f"deep{suffix}"
    path.write_text(text)
    check_refused(invoke("validate", path), str(path), "nested deeper", previous=prev)


# -- JSON top level, duplicate keys ------------------------------------------------------------------

@pytest.mark.parametrize("doc", ["[]", "1", '"scene"', "null"])
@pytest.mark.parametrize("flags", [[], ["--steps", "3"], ["--output", "x.h5"], ["--device", "cpu"]])
def test_a_json_top_level_that_is_not_an_object(tmp_path, prev, doc, flags):
    path = tmp_path / "top.json"
    path.write_text(doc)
    check_refused(invoke("run", path, *flags), str(path), "<root>", previous=prev)


def test_duplicate_json_keys(tmp_path, prev):
    text = json.dumps(scene(TINY_DISC, prev.index)).replace('"dt": 10.0', '"dt": -5.0, "dt": 10.0')
    path = tmp_path / "dup.json"
    path.write_text(text)
    check_refused(invoke("run", path), str(path), "duplicate key 'dt'", previous=prev)


def test_duplicate_output_fields(tmp_path, prev):
    path = bad(tmp_path, prev, **{"output__fields": ["cell_T", "cell_T"]})
    check_refused(invoke("validate", path), str(path), "output.fields[1]", previous=prev)
    check_refused(invoke("run", path), str(path), "output.fields[1]", previous=prev)


# -- numbers that passed validation and crashed later -------------------------------------------------

@pytest.mark.parametrize("edit, field", [
    ({"scene__params__polylines": [[[0.0, 0.0, 0.0], [1e308, 0.0, 0.0]]]}, "scene.params.polylines"),
    ({"scene__params__polylines": [[[0.0, 0.0, 0.0], [2**63, 0.0, 0.0]]]}, "scene.params.polylines"),
    ({"pipeline__0__params__emitter_min": [-1e308, 0.02, 0.0]}, "pipeline[0].params.emitter_min"),
    ({"grid__cell_size": 1e-320}, "grid.cell_size"),
    ({"particles__radius": 1e-320}, "particles.radius"),
    ({"materials": {"solid": {"density": 1e-320, "specific_heat": 2000.0, "conductivity": 0.2}}},
     "materials.solid.density"),
    ({"scene__params__wind": [1e308, 0.0, 0.0]}, "scene.params.wind"),
    ({"pipeline__1__params": {"gravity": [0.0, -1e308, 0.0]}}, "pipeline[1].params.gravity"),
])
def test_numbers_out_of_physical_bounds(tmp_path, prev, edit, field):
    path = bad(tmp_path, prev, TINY_BRANCH, **edit)
    check_refused(invoke("run", path), str(path), field, previous=prev)


@pytest.mark.parametrize("base, edit, field", [
    (TINY_DISC, {"scene__params__radius": 1e-320}, "scene.params.radius"),  # was a ZeroDivisionError in disc_error
    (TINY_DISC, {"scene__params__radius": 0.0}, "scene.params.radius"),
    (TINY_BRANCH, {"scene__params__radius": 5e-324}, "scene.params.radius"),
    (TINY_BRANCH, {"pipeline__3__params__tube_width": 1e-310}, "pipeline[3].params.tube_width"),
    (TINY_BRANCH, {"pipeline__2__params__length": 1e-320}, "pipeline[2].params.length"),
])
def test_denormal_and_zero_lengths_are_refused_with_the_unit(tmp_path, prev, base, edit, field):
    path = bad(tmp_path, prev, base, **edit)
    res = invoke("run", path)
    check_refused(res, str(path), field, previous=prev)
    assert " m" in res.output or "greater than" in res.output, res.output


def test_every_number_of_every_builtin_model_is_bounded_with_a_unit():
    """Walk the JSON schema of every built-in model: each number has both bounds and a unit
    ([...]) in its description, each list a maximum length, each length [m] a lower bound of 1 nm."""
    from .bounds import unbounded

    problems = unbounded(default_registry())
    assert not problems, "\n".join(problems)


# -- sizes that cannot be allocated, unbounded plan work ---------------------------------------------

@pytest.mark.parametrize("edit, field", [
    ({"grid__shape": [2048, 2048, 511]}, "grid.shape"),
    ({"particles__capacity": 500_000_000}, "particles.capacity"),
    ({"scene__params__polylines": [[[-1e4, 0.0, 0.002], [1e4, 0.0, 0.002]]]}, "scene.params.polylines"),
    ({"scene__params__polylines": [[[1e-3 * i, 0.0, 0.002] for i in range(100_000)]]}, "scene.params.polylines"),
])
def test_sizes_refused_before_allocation(tmp_path, prev, edit, field, monkeypatch):
    import glaze_core.pipeline as pipeline

    monkeypatch.setattr(pipeline, "free_memory", lambda device: 8 * 2**30)  # the same answer on any machine
    path = bad(tmp_path, prev, TINY_BRANCH, **edit)
    check_refused(invoke("run", path), str(path), field, previous=prev)


def test_a_mesh_scaled_up_is_refused_before_sampling(tmp_path, prev):
    base = {**TINY_BRANCH, "scene": {"builder": "mesh", "params": {"path": "twig.obj", "scale": 1000.0}}}
    path = bad(tmp_path, prev, base)
    check_refused(invoke("validate", path), str(path), "scene.params.scale", previous=prev)


# -- output paths ------------------------------------------------------------------------------------

@pytest.mark.parametrize("where", ["dir", ".", "/", "below_file", "/proc/x.h5", "/proc/self/x.h5", "no_suffix",
                                   "h5_dir", "foreign_hdf5", "text_file", "dangling"])
def test_output_paths_refused_up_front(tmp_path, prev, where, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir.h5").mkdir()
    (tmp_path / "afile").write_text("keep me")
    (tmp_path / "notes.h5").write_text("keep me too")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["data"] = np.arange(3)
    os.symlink(tmp_path / "nowhere" / "x", tmp_path / "dangling.h5")
    out = {"dir": "adir.h5", ".": ".", "/": "/", "below_file": "afile/run.h5", "/proc/x.h5": "/proc/x.h5",
           "/proc/self/x.h5": "/proc/self/x.h5", "no_suffix": "run.hdf", "h5_dir": str(prev.folder),
           "foreign_hdf5": "other.h5", "text_file": "notes.h5", "dangling": "dangling.h5"}[where]
    path = bad(tmp_path, prev)
    before = snapshot_tree(tmp_path)
    check_refused(invoke("run", path, "--output", out), str(path), "output.path", previous=prev)
    assert snapshot_tree(tmp_path) == before
    assert not (tmp_path / "adir.h5.d").exists()


def test_output_at_the_scene_file_itself(tmp_path, prev):
    path = bad(tmp_path, prev)
    text = path.read_bytes()
    check_refused(invoke("run", path, "--output", path), str(path), "output.path", previous=prev)
    assert path.read_bytes() == text


def test_output_path_with_tilde_is_expanded(tmp_path, prev, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    path = bad(tmp_path, prev)
    result = invoke("run", path, "--output", "~/runs/x.h5")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "home" / "runs" / "x.h5").is_file() and not (tmp_path / "~").exists()
    assert prev.intact()


@pytest.mark.parametrize("csv, message", [(".", "is a directory"), ("ledger.txt", ".csv"),
                                           ("/proc/ledger.csv", "cannot create")])
def test_observer_paths_checked_up_front(tmp_path, prev, csv, message):
    path = bad(tmp_path, prev, TINY_BRANCH, **{"observers__0__params__csv": csv})
    check_refused(invoke("run", path), str(path), "observers[0].params.csv", message, previous=prev)


def test_observer_paths_go_to_the_run_folder(tmp_path, prev, monkeypatch):
    """--output moves everything: the ledger lands beside the index, not in the working folder."""
    monkeypatch.chdir(tmp_path)
    path = bad(tmp_path, prev, TINY_BRANCH)
    result = invoke("run", path, "--output", tmp_path / "elsewhere" / "run.h5")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "elsewhere" / "ledger.csv").is_file() and not (tmp_path / "ledger.csv").exists()
    assert prev.intact()


# -- builder errors ----------------------------------------------------------------------------------

FLIP = {**TINY_DISC, "particles": {"capacity": 1000, "radius": 0.003},
        "scene": {"builder": "flip_blocks", "params": {"liquid": [[[0.0, 0.0, 0.0], [0.05, 0.05, 0.0125]]]}},
        "pipeline": [{"slot": "p2g", "impl": "flip"}]}


@pytest.mark.parametrize("edit, field", [
    ({"scene__params__drops": [[5.0, 0.05, 0.005]]}, "scene.params.drops[0]"),
    ({"scene__params__liquid": [[[1.0, 1.0, 0.0], [2.0, 2.0, 0.0125]]]}, "scene.params.liquid[0]"),
])
def test_builder_geometry_errors_are_config_errors(tmp_path, prev, edit, field):
    path = bad(tmp_path, prev, FLIP, **edit)
    errors = check_refused(invoke("validate", path), str(path), field, previous=prev)
    assert all("<scene>" not in e for e in errors)  # the file is named, not a placeholder


def test_a_bad_scene_param_gives_one_error_not_a_spurious_second(tmp_path, prev):
    path = bad(tmp_path, prev, TINY_BRANCH, **{"scene__params__rain_rate": -1.0})
    errors = check_refused(invoke("validate", path), str(path), "scene.params.rain_rate", previous=prev)
    assert len(errors) == 1, errors


def test_builder_errors_name_the_file(tmp_path, prev):
    path = bad(tmp_path, prev, TINY_BRANCH, **{"scene__params__radius": 0.0005})
    errors = check_refused(invoke("validate", path), str(path), "scene.params.radius", previous=prev)
    assert all(e.startswith(f"error: {path}: ") for e in errors)


# -- run-time faults: exit 3, the stage named, snapshots so far kept, no NaN indexed ------------------

class Raises(Stage):
    """Raises on its third substep."""

    slot, name = "conduction", "raises_test"
    reads = writes = ("cell_T",)

    def setup(self, state):
        self.n = 0

    def step(self, state):
        self.n += 1
        if self.n == 3:
            raise ZeroDivisionError("division by zero in a test stage")


class WritesNaN(Stage):
    """Writes NaN into cell_T from its third substep on."""

    slot, name = "conduction", "nan_test"
    reads = writes = ("cell_T",)

    def setup(self, state):
        self.n = 0

    def step(self, state):
        self.n += 1
        if self.n >= 3:  # broken from then on (a replay from an earlier state meets it again)
            state.cell_T.fill_(float("nan"))


class SetupRaises(Stage):
    """Fails while setting up (after allocation, before anything is written)."""

    slot, name = "conduction", "setup_raises_test"
    reads = writes = ("cell_T",)

    def setup(self, state):
        raise KeyError("no such table")


class _Plugin:
    @hookimpl
    def glaze_stages(self):
        return [Raises, WritesNaN, SetupRaises]


@pytest.fixture
def fault_stages():
    reg = default_registry()
    reg.register(_Plugin(), "bad_inputs_faults")
    yield
    reg.pm.unregister(name="bad_inputs_faults")
    for key in (("conduction", "raises_test"), ("conduction", "nan_test"), ("conduction", "setup_raises_test")):
        reg.stages.pop(key, None)
    reg.plugins.pop("bad_inputs_faults", None)


@pytest.mark.parametrize("impl, message", [
    ("raises_test", "stage conduction/raises_test raised ZeroDivisionError"),
    ("nan_test", "first written by stage conduction/nan_test"),
])
def test_run_time_faults_exit_3_naming_the_stage_and_keep_the_snapshots(tmp_path, fault_stages, impl, message):
    doc = scene(TINY_DISC, tmp_path / "out" / "run.h5", **{"simulation__steps": 6, "simulation__check_every": 5})
    doc["pipeline"].append({"slot": "conduction", "impl": impl})
    path = write_json(tmp_path / "scene.json", doc)
    check_refused(invoke("run", path), message, code=3)
    _, snaps = read_snapshots(tmp_path / "out" / "run.h5")
    assert [s["step"] for s in snaps] == [0, 1, 2]  # the snapshots before the fault, none after
    assert all(np.isfinite(s["cell_T"]).all() for s in snaps)


def test_a_stage_failing_in_setup_exits_3_and_writes_nothing(tmp_path, prev, fault_stages):
    doc = scene(TINY_DISC, prev.index)
    doc["pipeline"].append({"slot": "conduction", "impl": "setup_raises_test"})
    path = write_json(tmp_path / "scene.json", doc)
    check_refused(invoke("run", path), "stage conduction/setup_raises_test (setup) raised KeyError", code=3,
                  previous=prev)


# -- temp files, shipped scenes ----------------------------------------------------------------------

def test_a_planted_symlink_at_an_old_temp_name_is_not_followed(tmp_path, prev):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    for name in (f".run.h5.tmp-{os.getpid()}", ".run.h5.tmp-1", ".tmp.tmp-0"):
        os.symlink(victim, prev.folder / name)
    result = invoke("run", bad(tmp_path, prev))
    assert result.exit_code == 0, result.output
    assert victim.read_text() == "precious"


def test_a_local_file_named_like_a_shipped_scene_does_not_replace_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "default").write_text("not a scene")
    result = invoke("validate", "default")
    assert result.exit_code == 0 and "scenes/default.toml: ok" in result.output, result.output
    check_refused(invoke("validate", tmp_path / "default"), str(tmp_path / "default"))


def test_shipped_scenes_are_listed_and_run_by_name():
    result = invoke("scenes")
    assert result.exit_code == 0
    for name in ("default", "icicles", "branch", "wind", "dam_break", "disc_grid"):
        assert name in result.output
    assert invoke("validate", "icicles").exit_code == 0


def test_read_snapshots_is_lazy(tmp_path, prev):
    _, snaps = read_snapshots(prev.index)
    assert "cell_T" in snaps[0] and isinstance(snaps[0]["cell_T"], np.ndarray)
    assert snaps[0]["step"] == 0
