"""Property-based fuzzing of every shipped scene and sweep file: mutants (a value replaced by a
hostile one or scaled, a key removed or added, a value nested deep) go through ``glaze validate``
(scenes) or ``glaze sweep --dry-run`` (sweeps) in-process. Each must either pass or be refused
the way bad input is promised to be (exit 2, error lines naming the file, no traceback, no raw
control characters), and an earlier run's output beside it stays byte-identical. Validation
only: nothing is simulated."""

from __future__ import annotations

import copy
import json
import math
import os

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from glaze_core.cli import add_plugin_commands
from glaze_core.config import read_document
from glaze_core.plugins import default_registry

from .bad_inputs import CONTROL, Previous, invoke, make_template
from .conftest import EXAMPLES as EXAMPLE_FOLDER

SCENES = {name: read_document(path) for name, path in sorted(default_registry().scenes.items())}
SWEEPS = {path.stem: read_document(path) for path in sorted(EXAMPLE_FOLDER.glob("**/sweeps/*.toml"))}

HOSTILE_TEXT = ["[/x]", "[bold red]X", "\u001b[2J", "a\nerror: forged", "\u202e", "../../etc/passwd", "", " ",
                "~/x.h5", "/", ".", "nan", "1e308", "\x00"]
HOSTILE_NUMBERS = [0, -1, 1, 2**31, 2**63, -(2**63), 0.0, -0.0, 1e-320, -1e-320, 1e308, -1e308, math.nan,
                   math.inf, -math.inf, 0.5, 3.0e4, 1e-7]

leaf = st.one_of(
    st.sampled_from(HOSTILE_NUMBERS),
    st.sampled_from(HOSTILE_TEXT),
    st.text(max_size=8),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.booleans(),
    st.none(),
)
value = st.recursive(leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                   st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                     max_leaves=6)


def _paths(node, prefix=()):
    """Every (container path, key) in a document, containers included."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.append((prefix, k))
        out.extend(_paths(v, prefix + (k,)))
    return out


def _at(doc, path):
    for k in path:
        doc = doc[k]
    return doc


@st.composite
def mutants(draw, corpus=SCENES):
    name = draw(st.sampled_from(sorted(corpus)))
    doc = copy.deepcopy(corpus[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        where, key = draw(st.sampled_from(paths))
        parent = _at(doc, where)
        op = draw(st.sampled_from(["replace", "replace", "scale", "scale", "delete", "add", "nest"]))
        if op == "scale" and isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from([-1, 0, 1e-3, 0.5, 2, 10, 1e3, 1e6]))
        elif op in ("replace", "scale"):
            parent[key] = draw(value)
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            parent[draw(st.sampled_from(HOSTILE_TEXT) | st.text(max_size=6))] = draw(value)
        elif op == "nest":
            inner = parent[key]
            for _ in range(draw(st.integers(1, 80))):
                inner = [inner]
            parent[key] = inner
    return name, doc


@pytest.fixture(scope="module")
def previous(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    return Previous(root / "out", lambda: make_template(tmp_path_factory.mktemp("template")))


EXAMPLES = int(os.environ.get("GLAZE_FUZZ_EXAMPLES", "300"))  # CI: 300 (about 10 s on one CPU core)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(case=mutants())
def test_mutants_of_shipped_scenes_are_accepted_or_refused_cleanly(case, previous, tmp_path_factory):
    name, doc = case
    if isinstance(doc.get("output"), dict):
        doc["output"]["path"] = str(previous.index)  # a mutant that validates would replace this run
    path = tmp_path_factory.getbasetemp() / f"mutant_{name}.json"
    path.write_text(json.dumps(doc))
    result = invoke("validate", path)
    event(f"exit {result.exit_code}")
    out = result.output
    assert result.exit_code in (0, 2), out
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in out and not CONTROL.search(out), repr(out)
    if result.exit_code == 2:
        errors = [line for line in out.splitlines() if line.startswith("error: ")]
        assert errors and all(line.startswith(f"error: {path}: ") for line in errors), out
    assert previous.intact()


@settings(max_examples=max(EXAMPLES // 10, 10), deadline=None,  # each plans up to 2 trials: ~1 s
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=mutants(SWEEPS))
def test_mutants_of_shipped_sweeps_are_accepted_or_refused_cleanly(case, previous, tmp_path_factory):
    """A sweep file's mutant, checked with ``glaze sweep --dry-run`` (its first 2 trials at most: the
    bound on trials has its own test): exit 0 or 2 with error lines, nothing written."""
    add_plugin_commands()
    name, doc = case
    assert SWEEPS, "no shipped sweep file found"
    base = tmp_path_factory.getbasetemp()
    if doc.get("out") == SWEEPS[name].get("out"):
        doc["out"] = str(previous.folder / "sweep")  # a mutant that validates must not create it either
    path = base / f"sweep_{name}.json"
    path.write_text(json.dumps(doc))
    result = invoke("sweep", path, "--dry-run", "--trials", "2")
    event(f"exit {result.exit_code}")
    out = result.output
    assert result.exit_code in (0, 2), out
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in out and not CONTROL.search(out), repr(out)
    if result.exit_code == 2:
        assert any(line.startswith("error: ") for line in out.splitlines()), out
    assert previous.intact() and not (previous.folder / "sweep").exists()


# -- the surface commands on malformed run indexes ---------------------------------------------------

def _malform(index, how: str) -> None:
    """Damage a copy of a run's index the way a file from elsewhere may be."""
    import h5py

    if how == "not_hdf5":
        index.write_text("not an index")
        return
    if how == "truncated":
        index.write_bytes(index.read_bytes()[:300])
        return
    with h5py.File(index, "r+") as f:
        first = f"snapshots/step_{int(f['steps'][0]):06d}"
        if how == "config_not_json":
            f.attrs["config"] = "{not json"
        elif how == "no_snapshots_group":
            del f["snapshots"]
        elif how == "no_steps":
            del f["steps"]
        elif how == "dangling_link":
            del f[first]
            f[first] = h5py.ExternalLink("run.h5.d/nowhere/step.h5", "/")
        elif how == "absolute_link":
            del f[first]
            f[first] = h5py.ExternalLink("/etc/hostname", "/")
        elif how == "parent_link":
            del f[first]
            f[first] = h5py.ExternalLink("../../outside.h5", "/")
        elif how == "soft_link":
            del f[first]
            f[first] = h5py.SoftLink("/steps")
        elif how == "no_format":
            del f.attrs["format"]
        elif how == "step_without_link":
            f["steps"].resize((f["steps"].shape[0] + 1,))
            f["steps"][-1] = 999_999


MALFORMED = ["not_hdf5", "truncated", "config_not_json", "no_snapshots_group", "no_steps", "dangling_link",
             "absolute_link", "parent_link", "soft_link", "no_format", "step_without_link"]
SURFACE_COMMANDS = [("mesh",), ("export", "--to", "ply"), ("export", "--to", "usd"), ("export", "--to", "vtkhdf"),
                    ("render", "--width", "16", "--height", "16", "--spp", "1", "--no-gif")]


@settings(max_examples=max(EXAMPLES // 10, 10), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(how=st.sampled_from(MALFORMED), command=st.sampled_from(SURFACE_COMMANDS))
def test_surface_commands_refuse_a_malformed_index_cleanly(how, command, previous, tmp_path_factory):
    """``glaze mesh``, ``export`` and ``render`` on a damaged copy of a run's index: exit 2 with error lines,
    no traceback, and nothing written beside it (issue 32: one contained reader for run files)."""
    import shutil

    add_plugin_commands()
    folder = tmp_path_factory.mktemp("malformed")
    shutil.copytree(previous.folder, folder / "run")
    index = folder / "run" / "run.h5"
    _malform(index, how)
    before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    out = ["--out", str(folder / "export")] if command[0] in ("export", "render") else []
    result = invoke(command[0], index, *command[1:], *out)
    event(f"{how} {command[0]}: exit {result.exit_code}")
    text = result.output
    assert result.exit_code == 2, (how, command, text)
    assert result.exception is None or isinstance(result.exception, SystemExit), (how, command, repr(result.exception))
    assert "Traceback" not in text and any(line.startswith("error: ") for line in text.splitlines()), text
    assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before, (how, command)
