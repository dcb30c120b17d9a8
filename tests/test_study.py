"""``glaze study`` on the CPU at tiny sizes: finite costs and errors that behave as the physics says,
Pareto marking, plots, and the stability matrix (no timed assertions)."""

from __future__ import annotations

import json
import math

import pytest

from glaze_lab import study


def _ok(trials):
    bad = [(t.knob, t.setting, t.status, t.message) for t in trials if t.status != "ok"]
    assert not bad, bad
    for t in trials:
        assert math.isfinite(t.error) and t.error >= 0 and math.isfinite(t.cost_s) and t.cost_s > 0, t
        assert t.steps and t.steps > 0


def _by(trials, knob, setting):
    return next(t for t in trials if t.knob == knob and t.setting == setting)


def test_mark_pareto():
    ts = [study.Trial("p", "k", s, error=e, cost_s=c) for s, e, c in
          (("a", 1.0, 1.0), ("b", 0.5, 2.0), ("c", 0.6, 3.0), ("d", 0.1, 10.0), ("e", 1.0, 1.0))]
    ts.append(study.Trial("p", "k", "failed", status="failure"))
    study.mark_pareto(ts)
    assert [t.setting for t in ts if t.pareto] == ["a", "b", "d", "e"]  # c is dominated by b; ties both kept


def test_disc_study_converges_and_plots(tmp_path):
    trials = study.study_problems()["disc"]("cpu", quick=True)
    _ok(trials)
    coarse, fine = _by(trials, "resolution", "12² cells"), _by(trials, "resolution", "25² cells")
    assert fine.error < 0.5 * coarse.error  # second order: ~4× smaller at 2× the cells
    assert fine.cost_s > coarse.cost_s * 0.5
    cn1 = _by(trials, "scheme×dt", "crank_nicolson, dt×1")
    be1 = _by(trials, "scheme×dt", "backward_euler, dt×1")
    assert cn1.error < be1.error  # second vs first order in time
    ex = _by(trials, "scheme×dt", "explicit_euler, dt×4 (cell boundary)")
    assert ex.metrics["conduction/explicit_euler.substeps"] > 1  # beyond its limit it substeps
    study.mark_pareto(trials)
    assert any(t.pareto for t in trials)
    path = tmp_path / "pareto_disc.png"
    assert study.pareto_plot("disc", trials, path, "cpu")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_dam_break_study_tracks_the_experiment():
    trials = study.study_problems()["dam_break"]("cpu", quick=True)
    _ok(trials)
    for t in trials:
        assert t.error < 0.3, (t.setting, t.error)  # front within 30 % of Martin & Moyce, even this coarse
        assert math.isfinite(t.metrics["divergence_rms_per_s"])
        assert t.metrics["particle_loss"] == 0.0  # a closed tank keeps its particles
    coarse = _by(trials, "resolution", "h = a/6")
    assert 0.0 <= coarse.metrics["front_vs_finest"] < 0.3  # against the h = a/8 run
    pcg = _by(trials, "projection", "pcg tol 0.01")
    jac = _by(trials, "projection", "jacobi 10 sweeps")
    assert jac.metrics["divergence_rms_per_s"] > pcg.metrics["divergence_rms_per_s"]


def test_cylinder_study_against_jones():
    trials = study.study_problems()["cylinder"]("cpu", quick=True)
    _ok(trials)
    for t in trials:
        # within 3 sampling standard deviations plus 10 % of Jones's mass
        assert t.error < 3 * t.metrics["sampling_noise"] + 0.1, (t.setting, t.metrics)


def test_laws_study_conserves_water():
    trials = study.study_problems()["laws"]("cpu", quick=True)
    _ok(trials)
    assert {t.setting for t in trials} == {f"{s} × {f}" for s in ("paper", "smooth", "none")
                                           for f in ("heat_balance", "threshold")}
    for t in trials:
        assert t.metrics["emitted_kg"] > 0 and t.error < 1e-5


def test_extremes_matrix_quick():
    cells = study.run_extremes("cpu", quick=True, isolate=False, log=lambda *_: None)
    assert len(cells) >= 15
    # the quick matrix completes everywhere except where a stage refuses (dt = 1 s without substeps)
    assert {c.status for c in cells} == {"completed", "clean_error"}
    failures = [(c.axis, c.value, c.message) for c in cells if c.status == "failure"]
    assert not failures, failures
    by = {(c.axis, c.value): c for c in cells}
    refused = by[("dt [s]", "1")]
    assert refused.status == "clean_error" and "substeps" in refused.message
    for c in cells:
        if c.status == "completed":
            assert c.steps_done == c.steps and math.isfinite(c.ms_per_step)
    assert by[("particles", "0")].particles == 0 and by[("particles", "1")].particles == 1


def test_rain_is_not_born_inside_the_branch_at_10ms_substeps():
    """Regression: the emitter once moved a new drop by vel·frac·dt from the emitter top without a collision
    test, so at 10 ms substeps drops were born inside the branch (found by the matrix; fixed in emit)."""
    c = next(c for c in study.extremes_cells(quick=True) if (c.axis, c.value) == ("dt [s] + substeps", "1 / 100"))
    study.run_cell(c, "cpu")
    assert c.status == "completed", c.message
    assert c.checks["liquid_inside_solid"] == 0


def test_full_matrix_refuses_the_cpu(tmp_path):
    from glaze_core.errors import GlazeError

    with pytest.raises(GlazeError, match="--max-grid"):
        study.run_study(tmp_path / "x", device="cpu", extremes=True, log=lambda *_: None)


def test_extremes_cell_reports_a_crash_as_failure():
    c = study.Cell("bogus", "x", "flip_cube", {"n": 4, "particles": "many", "steps": 1})
    study.run_cell(c, "cpu")
    assert c.status == "failure" and c.message.startswith("crash:")


def test_cli_study_quick(glaze_cli, tmp_path):
    res = glaze_cli("study", "--quick", "--device", "cpu", "--problems", "disc", "--out", str(tmp_path / "s"))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "s" / "study.json").read_text())
    assert data["trials"] and all(t["problem"] == "disc" for t in data["trials"])
    assert (tmp_path / "s" / "pareto_disc.png").is_file()
    assert "## disc" in (tmp_path / "s" / "study.md").read_text()
    bad = glaze_cli("study", "--quick", "--problems", "nope", "--out", str(tmp_path / "t"))
    assert bad.returncode == 2 and "nope" in bad.stderr


@pytest.mark.parametrize("flag", ["--extremes"])
def test_cli_extremes_writes_matrix(glaze_cli, tmp_path, flag):
    res = glaze_cli("study", "--quick", flag, "--device", "cpu", "--out", str(tmp_path / "e"))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "e" / "extremes.json").read_text())
    assert {c["status"] for c in data["cells"]} == {"completed", "clean_error"}
    assert "completed" in res.stdout.strip().splitlines()[-1]


def test_extremes_resume_keeps_saved_cells(tmp_path):
    out = tmp_path / "e"
    first = study.run_study(out, device="cpu", quick=True, extremes=True, isolate=False, log=lambda *_: None)
    n = len(first["cells"])
    saved = json.loads((out / "extremes.json").read_text())
    saved["cells"] = saved["cells"][:3]
    for c in saved["cells"]:
        c["message"] = "kept from the earlier run"
    (out / "extremes.json").write_text(json.dumps(saved))
    again = study.run_study(out, device="cpu", quick=True, extremes=True, isolate=False, resume=True,
                            log=lambda *_: None)
    assert len(again["cells"]) == n
    assert [c["message"] for c in again["cells"][:3]] == ["kept from the earlier run"] * 3
    assert all(c["message"] != "kept from the earlier run" for c in again["cells"][3:])
