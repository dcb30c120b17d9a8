"""glaze sweep: 6 tiny trials on a LocalCluster of 2 workers, one worker killed mid-trial; validation."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pyarrow.parquet as pq
import pytest

from glaze_core.errors import ConfigError
from glaze_lab.engine import dask_client
from glaze_lab.sweep import load_sweep, parse_path, plan_trials, run_sweep, set_path

from .test_ice_validation import small_branch

SWEEP = """
scene = "base.json"
mode = "product"
steps = 30
device = "cpu"
out = "out"
checkpoint_every = 10

[[parameters]]
path = "scene.params.T_air"
values = [263.15, 268.15, 271.15]

[[parameters]]
path = "pipeline[emit].params.rain_rate"
values = [2.5e-5, 5.0e-5]

[metrics]
emitted_kg = "ledger.emitted_kg"
liquid_kg = "ledger.liquid_kg"
liquid_peak_kg = { csv = "ledger.csv", column = "liquid_kg", reduce = "max" }

[pareto]
cost = "wall_s"
error = "liquid_kg"
"""


def sweep_dir(tmp_path, text: str = SWEEP):
    doc = small_branch(steps=30)
    doc["observers"] = [{"name": "ice_ledger", "params": {"every": 5, "csv": "ledger.csv"}}]
    (tmp_path / "base.json").write_text(json.dumps(doc))
    (tmp_path / "sweep.toml").write_text(text)
    return tmp_path / "sweep.toml"


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2, device="cpu", dashboard=":0", log=lambda s: None) as c:
        yield c


@pytest.mark.slow
def test_sweep_survives_a_killed_worker_and_skips_done_trials(tmp_path, client, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = sweep_dir(tmp_path)
    log: list[str] = []
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(rows=run_sweep(path, client=client, log=log.append)))
    thread.start()
    killed = None
    deadline = time.time() + 300
    while killed is None and time.time() < deadline and thread.is_alive():
        for pid_file in (tmp_path / "out/trials").glob("*/worker.pid"):
            if not (pid_file.parent / "result.json").exists():  # a trial in flight: kill its worker
                killed = pid_file.parent.name
                os.kill(int(pid_file.read_text()), signal.SIGKILL)
                break
        time.sleep(0.05)
    thread.join(600)
    assert killed is not None
    rows = result["rows"]
    assert [r["status"] for r in rows] == ["ok"] * 6
    hit = next(r for r in rows if r["id"] == killed)
    assert hit["attempts"] == 2 and "worker running it died" in hit["error"]
    assert all(r["emitted_kg"] > 0 and r["liquid_peak_kg"] >= r["liquid_kg"] for r in rows)
    # twice the rain rate, twice the water, at every air temperature
    by = {(r["scene.params.T_air"], r["pipeline[emit].params.rain_rate"]): r["emitted_kg"] for r in rows}
    assert all(1.9 < by[(T, 5.0e-5)] / by[(T, 2.5e-5)] < 2.1 for T in (263.15, 268.15, 271.15))
    table = pq.read_table(tmp_path / "out/results.parquet")
    assert table.num_rows == 6 and "liquid_peak_kg" in table.column_names
    assert (tmp_path / "out/results.csv").read_text().count("\n") == 7
    assert (tmp_path / "out/metrics.png").stat().st_size > 10_000 and (tmp_path / "out/pareto.png").is_file()
    assert sum(r["pareto"] for r in rows) >= 1

    # the same sweep again, with one more metric: every trial is skipped and the new metric read from its files
    path.write_text(SWEEP.replace("[metrics]", '[metrics]\nremoved_kg = "ledger.removed_kg"'))
    again: list[str] = []
    rows2 = run_sweep(path, client=client, log=again.append)
    assert "6 done before, 0 to run" in again[0]
    assert [r["emitted_kg"] for r in rows2] == [r["emitted_kg"] for r in rows]
    assert all(r["removed_kg"] is not None and r["removed_kg"] >= 0 for r in rows2)


def test_scene_paths():
    assert parse_path("pipeline[sticking].params.kappa") == ["pipeline", ("sticking",), "params", "kappa"]
    doc = {"pipeline": [{"slot": "emit", "impl": "a"}, {"slot": "sticking", "impl": "paper"}]}
    set_path(doc, "pipeline[sticking].params.kappa_liquid", 0.3)
    set_path(doc, "pipeline[0].impl", "b")
    assert doc["pipeline"] == [{"slot": "emit", "impl": "b"},
                               {"slot": "sticking", "impl": "paper", "params": {"kappa_liquid": 0.3}}]
    with pytest.raises(ValueError, match=r"pipeline\[freeze\]: no entries match"):
        set_path(doc, "pipeline[freeze].params.x", 1.0)


@pytest.mark.parametrize("change, where", [
    (("metricz = 1\n", ""), "metricz: Extra inputs are not permitted"),
    (('path = "scene.params.T_air"', 'path = "scene.params.T_ari"'), "scene scene.params.T_ari: Extra inputs"),
    (('path = "scene.params.T_air"', 'path = "pipeline[sticky].params.kappa"'),
     "parameters[0].path: 'pipeline[sticky].params.kappa'"),
    (("values = [263.15, 268.15, 271.15]", "values = [-3.0]"), "trial 0 (scene.params.T_air = -3.0"),
    (('mode = "product"', 'mode = "zip"'), "mode 'zip' needs the same number of values"),
    (('error = "liquid_kg"', 'error = "rmse"'), "pareto.error: 'rmse' is not a metric"),
])
def test_bad_sweep_files_name_the_field(tmp_path, change, where):
    old, new = change
    text = old + SWEEP if not new else SWEEP.replace(old, new)
    path = sweep_dir(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        cfg, base = load_sweep(path)
        plan_trials(cfg, base, str(path))
    assert where in str(exc.value) and str(path) in str(exc.value)


def test_bad_sweep_file_exits_2(tmp_path, glaze_cli):
    path = sweep_dir(tmp_path, SWEEP.replace("steps = 30", "steps = -1"))
    res = glaze_cli("sweep", str(path), cwd=tmp_path)
    assert res.returncode == 2 and "steps: Input should be greater than or equal to 0" in res.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_extremes_cells_run_in_parallel_on_the_cluster(client):
    """glaze study on the same engine: matrix cells as Dask jobs, each in its own process, in matrix order."""
    from glaze_lab import study

    cells = study.run_extremes("cpu", quick=True, isolate=True, max_grid=8, client=client, log=lambda *_: None)
    assert [(c.scene, c.axis, c.value) for c in cells] == [("glaze", "grid [n³] (glaze)", "8"),
                                                           ("flip_cube", "grid [n³]", "8")]
    assert [c.status for c in cells] == ["completed", "completed"] and all(c.steps_done == c.steps for c in cells)
