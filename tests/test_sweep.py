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
    assert again[0].endswith(": 6 trials; validating them") and "6 done before, 0 to run" in again[1]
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


def _edited(tmp_path, old: str, new: str):
    return sweep_dir(tmp_path, SWEEP.replace(old, new))


def test_a_sweep_too_big_is_refused_at_once_by_its_count(tmp_path):
    """10 parameters × 10 values (10¹⁰ trials) and 10⁶ random samples are refused by the bound, before
    any trial is built (no MemoryError); --trials N keeps the first N, and the count is the first line."""
    params = "".join(f'\n[[parameters]]\npath = "scene.params.p{i}"\nvalues = {list(range(10))}\n' for i in range(10))
    text = SWEEP.split("[[parameters]]")[0] + params + "\n[metrics]\nemitted_kg = \"ledger.emitted_kg\"\n"
    path = sweep_dir(tmp_path, text)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"10,000,000,000 trials \(10 × 10 × 10"):
        run_sweep(path, log=lambda s: None)
    rnd = _edited(tmp_path, 'mode = "product"', 'mode = "random"\nsamples = 1000000')
    with pytest.raises(ConfigError, match=r"samples: 1,000,000 trials"):
        run_sweep(rnd, log=lambda s: None)
    assert time.perf_counter() - t0 < 5
    log: list[str] = []
    cfg, base = load_sweep(rnd)
    trials, _ = plan_trials(cfg, base, str(rnd), limit=3)
    assert len(trials) == 3


def test_aliased_parameters_are_refused(tmp_path):
    """The same setting reached two ways (by slot and by index) is one parameter varied twice."""
    doc = small_branch(steps=30)
    index = next(i for i, st in enumerate(doc["pipeline"]) if st["slot"] == "emit")
    path = _edited(tmp_path, 'path = "scene.params.T_air"', f'path = "pipeline[{index}].params.rain_rate"')
    cfg, base = load_sweep(path)
    with pytest.raises(ConfigError, match=rf"parameters\[1\].path: 'pipeline\[emit\].params.rain_rate' reaches "
                                          rf"pipeline\[{index}\].params.rain_rate"):
        plan_trials(cfg, base, str(path))
    inside = sweep_dir(tmp_path, SWEEP.replace('path = "scene.params.T_air"', 'path = "pipeline[emit].params.rain_rate"')
                       .replace('path = "pipeline[emit].params.rain_rate"\nvalues = [2.5e-5, 5.0e-5]',
                                f'path = "pipeline[{index}].params"\nvalues = [1]'))
    cfg, base = load_sweep(inside)
    with pytest.raises(ConfigError, match="one setting, varied twice"):
        plan_trials(cfg, base, str(inside))


def test_repeated_values_get_their_own_trial_folders(tmp_path):
    path = _edited(tmp_path, "values = [263.15, 268.15, 271.15]", "values = [263.15, 263.15]")
    cfg, base = load_sweep(path)
    trials, _ = plan_trials(cfg, base, str(path))
    assert len(trials) == 4 and len({t["folder"] for t in trials}) == 4 and len({t["id"] for t in trials}) == 4


def test_parquet_keeps_integers_and_plots_show_people_units(tmp_path):
    from glaze_lab.sweep import units_of, write_table
    from glaze_lab.shown_units import shown

    rows = [{"trial": 0, "id": "a", "x": 1.5, "attempts": 1, "status": "ok"},
            {"trial": 1, "id": "b", "x": 2.0, "attempts": 2, "status": "ok"}]
    write_table(rows, tmp_path)
    schema = pq.read_table(tmp_path / "results.parquet").schema
    assert str(schema.field("attempts").type) == "int64" and str(schema.field("trial").type) == "int64"
    assert str(schema.field("x").type) == "double"

    path = sweep_dir(tmp_path)
    cfg, base = load_sweep(path)
    trials, _ = plan_trials(cfg, base, str(path))
    units = units_of(cfg, trials[0]["document"])
    assert units["scene.params.T_air"] == "K" and units["emitted_kg"] == "kg" and units["liquid_peak_kg"] == "kg"
    label, to = shown(units["scene.params.T_air"], "scene.params.T_air")
    assert label == "°C" and abs(to(263.15) + 10.0) < 1e-9
    label, to = shown(units["pipeline[emit].params.rain_rate"], "pipeline[emit].params.rain_rate")
    assert label == "mm/h" and abs(to(2.5e-5) - 90.0) < 1e-9
    assert shown("kg", "ice_kg")[0] == "g" and shown("kg", "ice_kg")[1](0.0012) == pytest.approx(1.2)


@pytest.mark.parametrize("args, message", [
    (("--workers", "-1"), "--workers: from 1 to"),
    (("--workers", "0"), "--workers: from 1 to"),
    (("--scheduler", "tcp://127.0.0.1:1"), "no Dask scheduler answers there"),
    (("--scheduler", "::bogus::"), "not a Dask scheduler address"),
    (("--trials", "0"), "--trials: at least 1"),
])
def test_bad_sweep_options_exit_2_with_one_line_quickly(tmp_path, glaze_cli, args, message):
    path = sweep_dir(tmp_path)
    t0 = time.perf_counter()
    res = glaze_cli("sweep", str(path), *args, cwd=tmp_path)
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert time.perf_counter() - t0 < 30  # the scheduler's timeout is 5 s, not Dask's 30


def test_sweep_out_at_an_existing_file_exits_2(tmp_path, glaze_cli):
    path = sweep_dir(tmp_path)
    (tmp_path / "out").write_text("mine")
    res = glaze_cli("sweep", str(path), cwd=tmp_path)
    assert res.returncode == 2 and "out: " in res.stderr and "is not a folder" in res.stderr, res.stderr[-2000:]
    assert (tmp_path / "out").read_text() == "mine"
