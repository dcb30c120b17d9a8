"""Shared by the bad-input tests: tiny scenes, a previous run to protect, and the promise
every bad input must keep (exit 2, or 3 for a run-time fault; one message naming the file
and the field or stage; no traceback; no raw control characters; the earlier run's output
byte-identical)."""

from __future__ import annotations

import copy
import json
import re
import shutil
from pathlib import Path

from typer.testing import CliRunner

from glaze_core.cli import app

TINY_DISC = {
    "simulation": {"device": "cpu", "dt": 10.0, "steps": 2},
    "grid": {"shape": [8, 8, 1], "cell_size": 0.0125},
    "scene": {"builder": "disc", "params": {"radius": 0.04, "T_disc": 283.15, "T_boundary": 273.15}},
    "pipeline": [{"slot": "conduction", "impl": "crank_nicolson", "params": {"tolerance": 1e-6}}],
    "output": {"path": "OUT", "every": 1},
}

TINY_BRANCH = {
    "simulation": {"device": "cpu", "dt": 0.002, "steps": 2},
    "grid": {"shape": [12, 12, 1], "cell_size": 0.004, "origin": [-0.024, -0.024, 0.0]},
    "particles": {"capacity": 2000, "radius": 0.001},
    "scene": {"builder": "branch", "params": {"T_air": 263.15, "rain_rate": 5.0e-5, "radius": 0.006,
                                              "polylines": [[[-0.02, 0.0, 0.002], [0.02, 0.0, 0.002]]]}},
    "pipeline": [{"slot": "emit", "impl": "marshall_palmer",
                  "params": {"emitter_min": [-0.02, 0.02, 0.0], "emitter_max": [0.02, 0.02, 0.004]}},
                 {"slot": "advect", "impl": "ballistic"},
                 {"slot": "sticking", "impl": "paper"},
                 {"slot": "freeze", "impl": "heat_balance"}],
    "observers": [{"name": "ice_ledger", "params": {"every": 1, "csv": "ledger.csv"}}],
    "output": {"path": "OUT", "every": 1},
}

CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f\u0080-\u009f\u202a-\u202e\u2066-\u2069]")


def scene(base: dict, out: Path, **edits) -> dict:
    """A copy of ``base`` writing to ``out``, with dotted-path edits (``scene.params.radius=...``;
    the value ``DELETE`` removes the key)."""
    doc = copy.deepcopy(base)
    doc["output"]["path"] = str(out)
    for dotted, value in edits.items():
        *head, last = dotted.split("__")
        node = doc
        for k in head:
            node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
        if value == "DELETE":
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return doc


def write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


def snapshot_tree(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


class Previous:
    """An earlier, complete run in ``folder`` (copied from one run made per session)."""

    _template: Path | None = None

    def __init__(self, folder: Path, factory):
        if Previous._template is None:
            Previous._template = factory()
        shutil.copytree(Previous._template, folder)
        self.folder = folder
        self.index = folder / "run.h5"
        self.before = snapshot_tree(folder)

    def intact(self) -> bool:
        return snapshot_tree(self.folder) == self.before


def make_template(root: Path) -> Path:
    folder = root / "previous"
    path = write_json(root / "previous.json", scene(TINY_DISC, folder / "run.h5"))
    result = CliRunner().invoke(app, ["run", str(path)])
    assert result.exit_code == 0, result.output
    return folder


def invoke(*args: str):
    return CliRunner().invoke(app, [str(a) for a in args])


def check_refused(result, *names: str, code: int = 2, previous: Previous | None = None) -> list[str]:
    """The promise: exit ``code``, error lines that each name what they should (all of ``names``
    appear in the message), no traceback, no raw control character; the previous run intact."""
    out = result.output
    assert result.exit_code == code, out
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in out, out
    assert not CONTROL.search(out), repr(out)
    errors = [line for line in out.splitlines() if line.startswith("error: ")]
    assert errors, out
    for name in names:
        assert name in "\n".join(errors), (name, out)
    if previous is not None:
        assert previous.intact(), "the earlier run's output changed"
    return errors
