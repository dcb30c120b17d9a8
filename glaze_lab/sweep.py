"""``glaze sweep SWEEP.toml``: many runs of one scene with some parameters varied, on Dask distributed.

A sweep file (strict: unknown keys, wrong types and bad paths are errors naming the field)::

    scene = "default"                 # base scene: a file (relative to the sweep file) or a shipped name
    mode = "product"                  # product | zip | random (``samples`` draws, ``seed``)
    steps = 2000                      # optional: override simulation.steps
    device = "cpu"                    # cpu | cuda | auto (CUDA: one worker per GPU, trial on cuda:<worker>)
    out = "sweep-out"                 # results folder (relative to the working directory)

    [[parameters]]
    path = "scene.params.T_air"       # a path in the scene document
    values = [263.15, 268.15]         # product/zip; random: low/high (log = true) or values to pick from

    [[parameters]]
    path = "pipeline[sticking].params.kappa_liquid"   # [slot], [impl], [name] or [index] picks a list entry

    [metrics]                         # name = a key of the run's summary (glaze run --json) ...
    ice_kg = "ledger.ice_kg"
    ice_peak = { csv = "glaze-out/default/ledger.csv", column = "ice_kg", reduce = "max" }   # ... or a CSV column

    [pareto]                          # optional: the front of cost against error
    cost = "wall_s"
    error = "residual"

Every trial is a ``glaze run`` in its own process, with its own folder
``OUT/trials/<id>/`` (its scene ``scene.json``, output ``run.h5``, ``run.log``,
``result.json``) as its working directory; ``<id>`` is a digest of the trial's scene, so
running a sweep again skips every trial whose ``result.json`` says ok (a repeated trial, the
same scene twice, gets ``<id>-2``, ``<id>-3``: each its own folder). Each finished trial
is saved at once, then the table ``OUT/results.csv`` and ``OUT/results.parquet`` (one row
per trial: parameters, metrics, status, attempts, error), ``OUT/metrics.png`` (each metric
against each parameter) and, with ``[pareto]``, ``OUT/pareto.png`` are rewritten. Every
trial scene is validated before anything runs. With ``checkpoint_every``, a trial retried
after a fault resumes from its newest checkpoint (``glaze run --resume``).

Bounds, checked before any trial is built: at most ``MAX_TRIALS`` trials (the count is
printed first; ``--trials N`` keeps the first N), no setting reached by two parameters
(``pipeline[conduction]`` and ``pipeline[0]`` are one entry), ``out`` a folder, ``--workers``
from 1 to ``MAX_WORKERS``; a scheduler that cannot be reached is an error in seconds. The
plots show °C, mm/h and g where the parameter or metric is in K, m/s (a rain rate) or kg.
"""

from __future__ import annotations

import copy
import ctypes
import hashlib
import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, model_validator

from glaze_core.config import parse_document, pydantic_problems, read_document, validate_strict
from glaze_core.errors import ConfigError, GlazeError
from glaze_core.model import StrictModel

from .engine import Job, cuda_count, dask_client, run_jobs, worker_device
from .shown_units import metric_unit, parameter_unit, shown

Scalar = float | int | str | bool
MAX_TRIALS = 10_000  # trials of one sweep: each is validated up front and gets a folder
MAX_WORKERS = 1024


class Parameter(StrictModel):
    """One varied parameter: its path in the scene and its values (or a range for random sampling)."""

    path: str = Field(min_length=1, description="path in the scene: scene.params.T_air, pipeline[sticking].params.x")
    values: list[Scalar] | None = Field(None, min_length=1, description="the values (product, zip; random: picked)")
    low: float | None = Field(None, description="random: lower bound")
    high: float | None = Field(None, description="random: upper bound")
    log: bool = Field(False, description="random: log-uniform between low and high (both > 0); plots: log axis")


class CsvMetric(StrictModel):
    """A metric read from a CSV file a trial writes (an observer's ledger)."""

    csv: str = Field(min_length=1, description="path relative to the trial folder (the run's working directory)")
    column: str = Field(min_length=1, description="column name")
    reduce: Literal["last", "first", "max", "min", "mean"] = Field("last", description="how rows become one number")


class Pareto(StrictModel):
    cost: str = Field(min_length=1, description="metric to minimise as the cost (e.g. wall_s)")
    error: str = Field(min_length=1, description="metric to minimise as the error")


class SweepConfig(StrictModel):
    """A sweep file."""

    scene: str = Field(min_length=1, description="base scene file (relative to the sweep file) or shipped name")
    mode: Literal["product", "zip", "random"] = "product"
    samples: int | None = Field(None, ge=1, le=1_000_000, description="random: number of trials")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="random: sampling seed")
    steps: int | None = Field(None, ge=0, le=100_000_000, description="override simulation.steps")
    device: str = Field("cpu", pattern=r"^(auto|cpu|cuda)$", description="cpu, cuda (one worker per GPU) or auto")
    out: str = Field("sweep-out", min_length=1, description="results folder (relative to the working directory)")
    retries: int = Field(1, ge=0, le=10, description="attempts after a failed trial or a dead worker")
    checkpoint_every: int | None = Field(None, ge=1, description="trials checkpoint every N steps; a retry resumes")
    timeout_s: float | None = Field(None, gt=0.0, description="a trial running longer fails (then is retried)")
    parameters: list[Parameter] = Field(min_length=1)
    metrics: dict[str, str | CsvMetric] = Field(min_length=1, description="name -> summary key or CSV column")
    pareto: Pareto | None = None

    @model_validator(mode="after")
    def _consistent(self):
        problems = []
        for i, p in enumerate(self.parameters):
            if self.mode != "random" and p.values is None:
                problems.append(f"parameters[{i}].values: needed in mode {self.mode!r}")
            if self.mode == "random" and p.values is None:
                if p.low is None or p.high is None or not p.high > p.low:
                    problems.append(f"parameters[{i}]: random sampling needs values, or low < high")
                elif p.log and p.low <= 0:
                    problems.append(f"parameters[{i}].low: log sampling needs low > 0")
        if self.mode == "zip" and len({len(p.values or []) for p in self.parameters}) > 1:
            problems.append("parameters: mode 'zip' needs the same number of values for every parameter")
        if self.mode == "random" and self.samples is None:
            problems.append("samples: needed in mode 'random'")
        if len({p.path for p in self.parameters}) < len(self.parameters):
            problems.append("parameters: a path is given twice")
        if self.pareto is not None:
            for k in ("cost", "error"):
                name = getattr(self.pareto, k)
                if name not in self.metrics and name != "wall_s":
                    problems.append(f"pareto.{k}: {name!r} is not a metric (metrics: {', '.join(self.metrics)}, wall_s)")
        if problems:
            raise ValueError("; ".join(problems))
        return self


# ------------------------------------------------------------------------------------------- scene paths

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[[^\[\]]+\])*)$")


def parse_path(path: str) -> list[str | int | tuple[str]]:
    """``pipeline[sticking].params.kappa`` -> ``["pipeline", ("sticking",), "params", "kappa"]``; ``[2]`` -> 2."""
    parts: list[str | int | tuple[str]] = []
    for seg in path.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            raise ValueError(f"bad path segment {seg!r} (expected name, name[entry] or name[index])")
        parts.append(m.group(1))
        for sel in re.findall(r"\[([^\[\]]+)\]", m.group(2)):
            parts.append(int(sel) if sel.lstrip("-").isdigit() else (sel,))
    return parts


def _select(items: list, sel: tuple[str], where: str) -> int:
    """Index of the list entry whose slot, impl or name is ``sel`` (exactly one)."""
    hits = [i for i, e in enumerate(items) if isinstance(e, dict) and sel[0] in (e.get("slot"), e.get("impl"),
                                                                                  e.get("name"))]
    if len(hits) != 1:
        have = ", ".join(str(e.get("slot") or e.get("name")) for e in items if isinstance(e, dict))
        raise ValueError(f"{where}[{sel[0]}]: {'no' if not hits else len(hits)} entries match "
                         f"(entries: {have or 'none'})")
    return hits[0]


def set_path(doc: dict, path: str, value: Any) -> str:
    """Set ``value`` at ``path`` in a scene document (missing tables on the way are created); return
    where it went, list entries by index (``pipeline[sticking].x`` -> ``pipeline[2].x``)."""
    parts = parse_path(path)
    target: Any = doc
    where = ""
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(part, str):
            if not isinstance(target, dict):
                raise ValueError(f"{where or '<root>'} is not a table")
            where = f"{where}.{part}" if where else part
            if last:
                target[part] = value
            else:
                target = target.setdefault(part, {} if isinstance(parts[i + 1], str) else [])
        else:
            if not isinstance(target, list):
                raise ValueError(f"{where} is not a list")
            idx = part if isinstance(part, int) else _select(target, part, where)
            if not -len(target) <= idx < len(target):
                raise ValueError(f"{where}[{idx}]: the list has {len(target)} entries")
            where = f"{where}[{idx}]"
            if last:
                target[idx] = value
            else:
                target = target[idx]
    return where


def _aliases(places: list[str]) -> tuple[int, int] | None:
    """The first pair of parameters (indices) whose settings are the same, or one inside the other."""
    for j, b in enumerate(places):
        for i, a in enumerate(places[:j]):
            if a == b or b.startswith((a + ".", a + "[")) or a.startswith((b + ".", b + "[")):
                return i, j
    return None


# ------------------------------------------------------------------------------------------- trials


def trial_count(cfg: SweepConfig) -> int:
    """How many trials the sweep file asks for (computed, not built: a 10¹⁰ product is only a number)."""
    if cfg.mode == "product":
        return math.prod(len(p.values) for p in cfg.parameters)
    if cfg.mode == "zip":
        return len(cfg.parameters[0].values)
    return cfg.samples


def check_size(cfg: SweepConfig, source: str, limit: int | None = None) -> int:
    """The number of trials to run (the first ``limit`` of them with ``--trials``); more than
    ``MAX_TRIALS`` is a ConfigError naming the count."""
    n = trial_count(cfg)
    run = n if limit is None else min(n, limit)
    if run > MAX_TRIALS:
        shape = " × ".join(str(len(p.values)) for p in cfg.parameters) if cfg.mode == "product" else str(n)
        raise ConfigError(source, [("parameters" if cfg.mode != "random" else "samples",
                                    f"{n:,} trials ({shape}), more than the {MAX_TRIALS:,} a sweep may have: use fewer "
                                    f"values, mode 'random' with samples, or --trials N")])
    return run


def trial_values(cfg: SweepConfig, limit: int | None = None) -> list[dict[str, Any]]:
    """Each trial's ``{path: value}`` (the first ``limit``)."""
    paths = [p.path for p in cfg.parameters]
    if cfg.mode == "product":
        combos = itertools.product(*(p.values for p in cfg.parameters))
    elif cfg.mode == "zip":
        combos = zip(*(p.values for p in cfg.parameters))
    else:
        rng = np.random.default_rng(cfg.seed)
        cols = []
        for p in cfg.parameters:
            if p.values is not None:
                cols.append([p.values[int(k)] for k in rng.integers(0, len(p.values), cfg.samples)])
            elif p.log:
                cols.append(np.exp(rng.uniform(math.log(p.low), math.log(p.high), cfg.samples)).tolist())
            else:
                cols.append(rng.uniform(p.low, p.high, cfg.samples).tolist())
        combos = zip(*cols)
    return [dict(zip(paths, c)) for c in itertools.islice(combos, limit)]


def trial_id(doc: dict) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:12]


def load_sweep(path: str | Path) -> tuple[SweepConfig, Path]:
    """Read and validate a sweep file; errors name the file and the field (exit 2 in the CLI)."""
    data = read_document(path)
    try:
        cfg = validate_strict(SweepConfig, data)
    except ValidationError as exc:
        raise ConfigError(str(path), pydantic_problems(exc)) from None
    problems = []
    for i, p in enumerate(cfg.parameters):
        try:
            parse_path(p.path)
        except ValueError as exc:
            problems.append((f"parameters[{i}].path", str(exc)))
    if problems:
        raise ConfigError(str(path), problems)
    return cfg, Path(path).resolve().parent


def plan_trials(cfg: SweepConfig, base_dir: Path, source: str, limit: int | None = None) -> tuple[list[dict], Path]:
    """Every trial's scene document (the first ``limit``), validated against the installed plugins before
    anything runs."""
    from glaze_core.pipeline import plan
    from glaze_core.plugins import default_registry
    from glaze_core.runner import resolve_scene_path

    reg = default_registry()
    scene = Path(cfg.scene)
    scene_path = resolve_scene_path(str(base_dir / scene) if (base_dir / scene).exists() else cfg.scene, reg)
    base = read_document(scene_path)
    parse_document(base, str(scene_path))  # the base scene itself first: its own errors name its file
    out = Path(cfg.out).resolve()
    if os.path.lexists(out) and not out.is_dir():
        raise ConfigError(source, [("out", f"{str(out)!r} exists and is not a folder")])
    check_size(cfg, source, limit)
    trials = []
    seen: dict[str, int] = {}
    for i, values in enumerate(trial_values(cfg, limit)):
        doc = copy.deepcopy(base)
        places = []
        for j, (p, v) in enumerate(values.items()):
            try:
                places.append(set_path(doc, p, v))
            except ValueError as exc:
                raise ConfigError(source, [(f"parameters[{j}].path", f"{p!r} in {scene_path}: {exc}")]) from None
        if pair := _aliases(places):
            a, b = pair
            raise ConfigError(source, [(f"parameters[{b}].path", f"{cfg.parameters[b].path!r} reaches {places[b]}, "
                                        f"as parameters[{a}].path {cfg.parameters[a].path!r} does ({places[a]}): "
                                        f"one setting, varied twice")])
        sim = doc.setdefault("simulation", {})
        if cfg.steps is not None:
            sim["steps"] = cfg.steps
        sim["device"] = "cpu" if cfg.device == "cpu" else "auto"
        doc.pop("checkpoint", None)
        try:
            plan(parse_document(doc, str(scene_path)), reg, source=str(scene_path))
        except ConfigError as exc:
            shown = ", ".join(f"{k} = {v!r}" for k, v in values.items())
            raise ConfigError(source, [(f"trial {i} ({shown})", f"scene {loc}: {msg}")
                                       for loc, msg in exc.problems]) from None
        tid = trial_id(doc)
        seen[tid] = seen.get(tid, 0) + 1
        if seen[tid] > 1:  # the same scene again (repeated values): its own folder all the same
            tid = f"{tid}-{seen[tid]}"
        trials.append({"index": i, "id": tid, "values": values, "document": doc,
                       "folder": str(out / "trials" / tid)})
    return trials, out


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: the trial process is killed when the worker that started it dies (no orphan keeps writing)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _metric(summary: dict, spec: str | dict, folder: Path) -> float | str | None:
    if isinstance(spec, str):
        value = summary.get(spec)
        if value is None and "." in spec:  # a nested summary entry: stage_ms_per_substep.emit/marshall_palmer
            head, _, tail = spec.partition(".")
            value = summary.get(head, {}).get(tail) if isinstance(summary.get(head), dict) else None
        return value
    import csv

    path = folder / spec["csv"]
    if not path.is_file():
        return None
    with path.open() as f:
        col = [float(r[spec["column"]]) for r in csv.DictReader(f) if r.get(spec["column"]) not in (None, "")]
    if not col:
        return None
    return {"last": col[-1], "first": col[0], "max": max(col), "min": min(col), "mean": sum(col) / len(col)}[
        spec["reduce"]]


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


def run_trial(spec: dict) -> dict:
    """One trial (on a worker): ``glaze run scene.json --json`` in the trial folder, metrics from its summary."""
    folder = Path(spec["folder"])
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "worker.pid").write_text(str(os.getpid()))
    _write_json(folder / "scene.json", spec["document"])
    args = [sys.executable, "-m", "glaze_core.cli", "run", "scene.json", "--json", "--output", "run.h5"]
    if spec.get("device") != "cpu" and cuda_count() > 0:
        args += ["--device", worker_device("cuda")]
    if spec.get("checkpoint_every"):
        args += ["--checkpoint-every", str(spec["checkpoint_every"])]
        if any((folder / "run.h5.ckpt").glob("ckpt_*.h5")):
            args += ["--resume", "run.h5"]  # a retry continues from where the fault left it
    t0 = time.perf_counter()
    record = {"index": spec["index"], "id": spec["id"], "values": spec["values"], "folder": str(folder)}
    try:
        proc = subprocess.run(args, cwd=folder, capture_output=True, text=True, timeout=spec.get("timeout_s"),
                              preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    except subprocess.TimeoutExpired:
        return {**record, "status": "failed", "error": f"timeout after {spec['timeout_s']} s"}
    wall = time.perf_counter() - t0
    (folder / "run.log").write_text(f"$ {' '.join(args)}\n{proc.stdout}\n{proc.stderr}")
    if proc.returncode != 0:
        tail = " | ".join(ln for ln in proc.stderr.strip().splitlines()[-4:])
        return {**record, "status": "failed", "error": f"glaze run exited {proc.returncode}: {tail}"[:800]}
    text = proc.stdout[proc.stdout.find("{"):]
    summary = json.loads(text)
    record.update(status="ok", wall_s=wall, summary=summary, **collect_metrics(summary, spec["metrics"], folder))
    _write_json(folder / "result.json", record)
    return record


def collect_metrics(summary: dict, specs: dict, folder: Path) -> dict:
    """``{"metrics": {name: value}, "error": note of the metrics not found}`` of a finished trial."""
    metrics = {name: _metric(summary, m, folder) for name, m in specs.items()}
    missing = [k for k, v in metrics.items() if v is None]
    return {"metrics": metrics, "error": f"metrics not found: {', '.join(missing)}" if missing else ""}


# ------------------------------------------------------------------------------------------- the table


def table_rows(cfg: SweepConfig, records: list[dict]) -> list[dict]:
    rows = []
    for r in sorted(records, key=lambda r: r["index"]):
        row = {"trial": r["index"], "id": r["id"]}
        row.update({p.path: r["values"].get(p.path) for p in cfg.parameters})
        row.update({m: (r.get("metrics") or {}).get(m) for m in cfg.metrics})
        row.update(wall_s=r.get("wall_s"), status=r.get("status"), attempts=r.get("attempts", 1),
                   error=" / ".join(r.get("errors", [])) or r.get("error", ""))
        rows.append(row)
    if cfg.pareto is not None:
        mark_front(rows, cfg.pareto.cost, cfg.pareto.error)
    return rows


def _finite(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def mark_front(rows: list[dict], cost: str, error: str) -> None:
    """``row["pareto"]``: no other ok trial is at least as cheap and as accurate, and better in one."""
    pts = [(r[cost], r[error]) if r["status"] == "ok" and _finite(r[cost]) and _finite(r[error]) else None
           for r in rows]
    for r, p in zip(rows, pts):
        r["pareto"] = p is not None and not any(
            q is not None and q[0] <= p[0] and q[1] <= p[1] and q != p for q in pts)


def write_table(rows: list[dict], out: Path) -> list[Path]:
    """``results.csv`` and ``results.parquet`` (atomic renames)."""
    import csv

    import pyarrow as pa
    import pyarrow.parquet as pq

    keys = list(dict.fromkeys(k for r in rows for k in r))
    tmp = out / f".results.csv.tmp-{os.getpid()}"
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, out / "results.csv")
    cols = {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        if all(v is None or (isinstance(v, int) and not isinstance(v, bool)) for v in vals):
            cols[k] = pa.array(vals, pa.int64())  # trial, attempts, integer parameters
        elif all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in vals):
            cols[k] = pa.array([None if v is None else float(v) for v in vals], pa.float64())
        elif all(v is None or isinstance(v, bool) for v in vals):
            cols[k] = pa.array(vals, pa.bool_())
        else:
            cols[k] = pa.array([None if v is None else str(v) for v in vals], pa.string())
    tmp = out / f".results.parquet.tmp-{os.getpid()}"
    pq.write_table(pa.table(cols), tmp)
    os.replace(tmp, out / "results.parquet")
    return [out / "results.csv", out / "results.parquet"]


def units_of(cfg: SweepConfig, doc: dict) -> dict[str, str | None]:
    """The SI unit of each parameter (from the model of the field it sets in scene ``doc``) and metric."""
    from glaze_core.plugins import default_registry

    reg = default_registry()
    units = {p.path: parameter_unit(doc, parse_path(p.path), reg) for p in cfg.parameters}
    units.update({m: metric_unit(m, spec if isinstance(spec, str) else spec.model_dump())
                  for m, spec in cfg.metrics.items()})
    units["wall_s"] = "s"
    return units


def plot_metrics(cfg: SweepConfig, rows: list[dict], path: Path, units: dict[str, str | None] | None = None) -> None:
    """Each metric (rows of panels) against each parameter (columns); with two parameters, one line per
    value of the other. Axes in °C, mm/h and g where the SI unit is K, m/s (rain) or kg (``units``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    params, metrics = [p for p in cfg.parameters], list(cfg.metrics)
    show = {k: shown(u, k) for k, u in (units or {}).items()}

    def axis(key: str, v):
        return show[key][1](v) if key in show and _finite(v) else v

    def label(key: str) -> str:
        unit = show.get(key, ("",))[0]
        return f"{key} [{unit}]" if unit else key

    fig, axes = plt.subplots(len(metrics), len(params), figsize=(3.6 * len(params), 2.7 * len(metrics)),
                             squeeze=False)
    for j, p in enumerate(params):
        other = next((q.path for q in params if q.path != p.path), None) if len(params) == 2 else None
        groups = sorted({r[other] for r in ok}, key=str) if other else [None]
        for i, m in enumerate(metrics):
            ax = axes[i][j]
            for gi, g in enumerate(groups):
                sel = sorted((r for r in ok if other is None or r[other] == g), key=lambda r: r[p.path])
                xs = [axis(p.path, r[p.path]) for r in sel if _finite(r[m])]
                ys = [axis(m, r[m]) for r in sel if _finite(r[m])]
                unit = show.get(other, ("",))[0] if other else ""
                legend = f"{other.split('.')[-1]} = {axis(other, g):.5g}{' ' + unit if unit else ''}" if (
                    other and isinstance(g, float)) else (f"{other.split('.')[-1]} = {g}" if other else None)
                ax.plot(xs, ys, "o-" if cfg.mode != "random" else "o", ms=4, label=legend,
                        color=f"C{gi % 10}")
            if p.log:
                ax.set_xscale("log")
            ax.set_xlabel(label(p.path), fontsize=8)
            ax.set_ylabel(label(m), fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if other and i == 0 and len(groups) <= 8:
                ax.legend(fontsize=6)
    fig.suptitle(f"glaze sweep: {len(ok)} of {len(rows)} trials ok", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_pareto(cfg: SweepConfig, rows: list[dict], path: Path, units: dict[str, str | None] | None = None
                ) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c, e = cfg.pareto.cost, cfg.pareto.error
    pts = [r for r in rows if r["status"] == "ok" and _finite(r[c]) and _finite(r[e])]
    front = sorted((r for r in pts if r["pareto"]), key=lambda r: r[c])
    fig, ax = plt.subplots(figsize=(5, 3.8))
    show = {k: shown(u, k) for k, u in (units or {}).items()}
    cx, ex = (show.get(k, ("", lambda v: v)) for k in (c, e))
    ax.scatter([cx[1](r[c]) for r in pts], [ex[1](r[e]) for r in pts], s=18, c="0.6", label="trials")
    ax.plot([cx[1](r[c]) for r in front], [ex[1](r[e]) for r in front], "o-", color="C3", ms=5, label="Pareto front")
    for r in front:
        ax.annotate(", ".join(f"{k.split('.')[-1]}={v:.3g}" if isinstance(v, float) else f"{k.split('.')[-1]}={v}"
                              for k, v in ((p.path, show.get(p.path, ("", lambda x: x))[1](r[p.path])
                                            if _finite(r[p.path]) else r[p.path]) for p in cfg.parameters)),
                    (cx[1](r[c]), ex[1](r[e])), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel(f"cost: {c}" + (f" [{cx[0]}]" if cx[0] else ""))
    ax.set_ylabel(f"error: {e}" + (f" [{ex[0]}]" if ex[0] else ""))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ------------------------------------------------------------------------------------------- the command


def prepare(path: str | Path, steps: int | None = None, limit: int | None = None, workers: int | None = None,
            log=print) -> tuple[SweepConfig, list[dict], Path]:
    """Check a sweep and its options, print its trial count at once, then build and validate every
    trial (``glaze sweep --dry-run`` stops here). ``steps`` overrides the sweep's ``steps``
    (``--steps``), ``limit`` keeps its first trials (``--trials``)."""
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise GlazeError(f"--workers: from 1 to {MAX_WORKERS}, got {workers}")
    if limit is not None and limit < 1:
        raise GlazeError(f"--trials: at least 1, got {limit}")
    if steps is not None and not 0 <= steps <= 100_000_000:
        raise GlazeError(f"--steps: from 0 to 100000000, got {steps}")
    cfg, base_dir = load_sweep(path)
    if steps is not None:
        cfg = cfg.model_copy(update={"steps": steps})
    n = check_size(cfg, str(path), limit)
    log(f"sweep {path}: {n} trials" + (f" (the first of {trial_count(cfg)})" if n < trial_count(cfg) else "")
        + "; validating them")
    trials, out = plan_trials(cfg, base_dir, str(path), limit)
    return cfg, trials, out


def run_sweep(path: str | Path, scheduler: str | None = None, workers: int | None = None, client=None,
              sequential: bool = False, log=print, steps: int | None = None, limit: int | None = None) -> list[dict]:
    """Run (the missing trials of) a sweep; return the table rows. See the module docstring and :func:`prepare`."""
    cfg, trials, out = prepare(path, steps, limit, workers, log)
    out.mkdir(parents=True, exist_ok=True)
    records: dict[int, dict] = {}
    jobs = []
    specs = {k: (v if isinstance(v, str) else v.model_dump()) for k, v in cfg.metrics.items()}
    for t in trials:
        res = Path(t["folder"]) / "result.json"
        if res.is_file():
            old = json.loads(res.read_text())
            if old.get("status") == "ok" and old.get("id") == t["id"]:
                # done before: its metrics are read again from its summary, so a metric added since counts
                records[t["index"]] = {**old, "index": t["index"], "values": t["values"],
                                       **collect_metrics(old.get("summary", {}), specs, res.parent)}
                continue
        payload = {k: t[k] for k in ("index", "id", "values", "document", "folder")}
        payload.update(metrics=specs, device=cfg.device, checkpoint_every=cfg.checkpoint_every,
                       timeout_s=cfg.timeout_s)
        jobs.append(Job(f"trial-{t['index']:03d}-{t['id']}", payload))
    log(f"sweep {path}: {len(trials)} trials, {len(records)} done before, {len(jobs)} to run -> {out}")

    def save(job: Job | None, result: dict | None) -> None:
        if job is not None:
            records[job.payload["index"]] = {**job.payload, **result, "attempts": job.attempts,
                                             "errors": job.errors}
        rows = table_rows(cfg, list(records.values()))
        write_table(rows, out)
        _write_json(out / "sweep.json", {"sweep": str(path), "rows": rows})

    t0 = time.perf_counter()
    if sequential:  # the same trials one after another in this process's children (no Dask): a baseline
        for job in jobs:
            job.attempts = 1
            save(job, run_trial(job.payload))
            log(f"  [{len(records)}/{len(trials)}] {job.name}: {records[job.payload['index']]['status']}")
    elif jobs:
        if client is not None:
            run_jobs(client, run_trial, jobs, save, retries=cfg.retries, log=log, skipped=len(records))
        else:
            with dask_client(scheduler, workers, cfg.device, log=log) as c:
                run_jobs(c, run_trial, jobs, save, retries=cfg.retries, log=log, skipped=len(records))
    save(None, None)
    rows = table_rows(cfg, list(records.values()))
    units = units_of(cfg, trials[0]["document"]) if trials else {}
    plot_metrics(cfg, rows, out / "metrics.png", units)
    if cfg.pareto is not None:
        plot_pareto(cfg, rows, out / "pareto.png", units)
    failed = sum(r["status"] != "ok" for r in rows)
    log(f"sweep done in {time.perf_counter() - t0:.1f} s: {len(rows) - failed} ok, {failed} failed; "
        f"wrote {out / 'results.csv'}, {out / 'results.parquet'}, {out / 'metrics.png'}"
        + (f", {out / 'pareto.png'}" if cfg.pareto is not None else ""))
    return rows
