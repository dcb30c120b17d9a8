"""Declared contracts between the core and its plugins, checked on the installed registry."""

from __future__ import annotations

from collections import defaultdict

import pytest

from glaze_core.plugins import Registry


def builtin_registry() -> Registry:
    reg = Registry()
    reg.load_entry_points(autoload=False)
    return reg


def test_fields_shared_by_plugins_are_declared_by_the_core():
    """A field two built-in plugins use (or that one plugin uses but another declares) belongs to the core."""
    reg = builtin_registry()
    users: dict[str, set[str]] = defaultdict(set)
    for (slot, name), cls in reg.stages.items():
        for f in (*cls.reads, *cls.writes):
            users[f].add(reg.stage_owner(slot, name))
    for name, cls in reg.builders.items():
        for f in cls.provides:
            users[f].add(reg.builder_owner(name))
    for f, who in users.items():
        owner = reg.field_owner(f)
        assert owner == "core" or who == {owner}, f"field {f!r} declared by {owner!r} is used by {sorted(who)}"


def _field_names_in_source(package_dir) -> dict[str, set[str]]:
    """field-like names a package's code uses → the files: string constants (not docstrings), attribute names
    (``state.particle_deposit``) and keyword names (``particle_in_flight=...``), by AST."""
    import ast

    out: dict[str, set[str]] = defaultdict(set)
    for path in sorted(package_dir.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                out[node.value].add(path.name)
            elif isinstance(node, ast.Attribute):
                out[node.attr].add(path.name)
            elif isinstance(node, ast.keyword) and node.arg:
                out[node.arg].add(path.name)
    return out


def test_no_plugin_uses_a_field_another_plugin_declares():
    """A plugin's code names only fields of the core or its own (in reads/writes, builder arrays, observers,
    ``state.X``): a field one plugin uses but another declares must move to ``glaze_core.fields.CORE_FIELDS``."""
    from pathlib import Path

    reg = builtin_registry()
    bad = []
    for name in reg.plugins:
        root = Path(reg.pm.get_plugin(name).__file__).parent  # the built-in plugins are modules
        if root.name == "glaze_core":
            continue
        for word, files in _field_names_in_source(root).items():
            owner = reg.field_owner(word) if word in reg.fields else None
            if owner not in (None, "core", name):
                bad.append(f"plugin {name!r} ({', '.join(sorted(files))}) uses {word!r}, declared by {owner!r}")
    assert not bad, "\n".join(bad)


def test_scene_facts_are_typed_and_validated():
    import pytest
    from pydantic import ValidationError

    from glaze_core import SceneFacts

    assert SceneFacts(rain_rate=1e-5).rain_rate == 1e-5 and SceneFacts().T_air is None
    for bad in ({"rain_rate": -1.0}, {"T_air": "cold"}, {"rain_mm_per_h": 25.0}):
        with pytest.raises(ValidationError):
            SceneFacts(**bad)


def test_weather_scene_publishes_its_facts_to_the_stages():
    from glaze_core import SceneBuilderAPI

    sim = (SceneBuilderAPI(dt=0.01, steps=1, grid=(4, 4, 4), cell_size=0.002, device="cpu")
           .particles(64, 1.0e-4).scene("rain_box", T_air=265.0, rain_rate=2.0e-6, wind=(1.0, 0.0, 0.0))
           .stage("emit", "marshall_palmer").build())
    facts = sim.plan.context.scene
    assert (facts.T_air, facts.T_rain, facts.rain_rate, facts.wind) == (265.0, 265.0, 2.0e-6, (1.0, 0.0, 0.0))
    assert sim.stages[0].rain_rate == 2.0e-6


def _imported_modules(package_dir):
    import ast

    for path in sorted(package_dir.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                yield path, [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                yield path, [node.module]


def test_core_imports_no_plugin_and_no_tool():
    """The engine knows no plugin: glaze_core imports only itself among glaze packages (AST scan, so an
    import inside a function counts too)."""
    from pathlib import Path

    import glaze_core

    bad = [(p.name, m) for p, mods in _imported_modules(Path(glaze_core.__file__).parent) for m in mods
           if m.split(".")[0].startswith("glaze_") and m.split(".")[0] != "glaze_core"]
    assert not bad, bad


def test_tools_reach_plugins_only_through_the_registry():
    """glaze_lab imports the core and itself, never a plugin package, and loads no file by path."""
    from pathlib import Path

    import glaze_lab

    root = Path(glaze_lab.__file__).parent
    bad = [(p.name, m) for p, mods in _imported_modules(root) for m in mods
           if m.split(".")[0].startswith("glaze_") and m.split(".")[0] not in ("glaze_core", "glaze_lab")]
    assert not bad, bad
    assert not [p.name for p in root.rglob("*.py") if "spec_from_file_location" in p.read_text()]


def test_stage_pairing_is_checked_at_assembly():
    """p2g/apic without g2p/apic (and the reverse) is refused before allocation, naming the pipeline entry."""
    import pytest

    from glaze_core import ConfigError, simulate
    from glaze_flip.presets import flip_document

    doc = flip_document(shape=(8, 8, 1), cell_size=0.01, dt=1e-3, steps=1, liquid=[((0, 0, 0), (0.04, 0.04, 0.01))])
    for slot, other in (("p2g", "g2p"), ("g2p", "p2g")):
        bad = {**doc, "pipeline": [dict(st) for st in doc["pipeline"]]}
        i = next(j for j, st in enumerate(bad["pipeline"]) if st["slot"] == slot)
        bad["pipeline"][i].update(impl="apic", params={})
        with pytest.raises(ConfigError) as err:
            simulate(bad)
        assert f"pipeline[{i}].impl" in str(err.value) and f"needs {other}/apic" in str(err.value)
        assert f"is {other}/flip" in str(err.value)
    paired = {**doc, "pipeline": [dict(st) for st in doc["pipeline"]]}
    for st in paired["pipeline"]:
        if st["slot"] in ("p2g", "g2p"):
            st.update(impl="apic", params={})
    simulate(paired)


def test_disc_error_reads_named_diagnostics_so_a_third_party_conduction_works():
    """disc_error once read ``stage.diffusivity`` and crashed with conduction/jacobi (which has no such attribute);
    it now reads the named diagnostic ``diffusivity_m2_s`` and falls back to the medium's."""
    from glaze_core import simulate

    from .conftest import small_disc

    doc = small_disc(steps=3)
    doc["pipeline"] = [{"slot": "conduction", "impl": "jacobi", "params": {"sweeps": 20}}]
    doc["observers"] = [{"name": "disc_error"}]
    sim = simulate(doc)
    summary = sim.run(progress=False)
    assert summary["disc.rmse_cells_final_K"] > 0
    ob = sim.observers[0]
    assert ob.a == sim.config.materials.medium.diffusivity


def test_disc_reference_diffusivity_is_the_discs_own():
    """The particles scene: cells (ρ lowered by the particles' 5.2 %) conduct with water's k, and the exact
    solution uses k over the disc's whole heat capacity, water's 1.349e-7 m²/s; not the cells' k/(ρc)."""
    import pytest

    from glaze_core import simulate
    from glaze_disc.observer import reference_diffusivity

    from .conftest import small_disc

    water = 0.569 / (999.8 * 4217.0)
    doc = small_disc(n=50, particles=1000, steps=1)
    doc["particles"]["radius"] = 0.0005  # the shipped scene's particles on its 50² grid of 2 mm cells
    doc["grid"]["cell_size"] = 0.002
    sim = simulate(doc)
    assert sim.config.materials.medium.diffusivity == pytest.approx(1.424e-7, rel=1e-3)
    assert reference_diffusivity(sim) == pytest.approx(water, rel=1e-3)
    grid = simulate(small_disc(steps=1))
    assert reference_diffusivity(grid) == pytest.approx(water, rel=1e-6)


def test_run_json_prints_only_json_and_warp_stays_quiet(glaze_cli, tmp_path):
    """``glaze run --json | python -m json.tool`` works: Warp's banner and module-load lines (INFO on
    Warp ≥ 1.20, which has no ``wp.config.quiet``) are filtered unless GLAZE_WARP_VERBOSE=1."""
    import json

    args = ("run", "disc_grid", "--steps", "2", "--device", "cpu", "--json")
    res = glaze_cli(*args, cwd=tmp_path, env={"GLAZE_WARP_VERBOSE": "0"})
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["steps"] == 2
    assert "Warp " not in res.stdout + res.stderr  # on a CPU-only machine too: no "no CUDA driver" line
    loud = glaze_cli(*args, cwd=tmp_path, env={"GLAZE_WARP_VERBOSE": "1"})
    assert loud.returncode == 0 and "Warp " in loud.stdout  # the switch is what silences it


def test_quiet_start_drops_only_the_no_driver_line(monkeypatch, capfd):
    """Quiet, Warp's native "no NVIDIA driver" line is dropped at start-up; any other line it writes is passed on,
    and with GLAZE_WARP_VERBOSE=1 nothing is dropped."""
    import os

    import glaze_core.devices as devices

    def fake_init():
        os.write(2, (devices.NO_DRIVER + "\nWarp CUDA error: something else\n").encode())

    for verbose, expect_no_driver in (("0", False), ("1", True)):
        monkeypatch.setattr(devices, "_started", False)
        monkeypatch.setattr(devices.wp, "init", fake_init)
        monkeypatch.setenv("GLAZE_WARP_VERBOSE", verbose)
        devices.init()
        devices.init()  # once only
        err = capfd.readouterr().err
        assert err.count("something else") == 1
        assert (devices.NO_DRIVER in err) == expect_no_driver


def _hookspecs():
    import inspect

    import glaze_core.hookspecs as core_specs
    import glaze_lab.hookspecs as lab_specs

    for mod in (core_specs, lab_specs):
        for name, fn in vars(mod).items():
            if name.startswith("glaze_") and inspect.isfunction(fn):
                yield mod.__name__, name, fn


def test_every_hookspec_is_typed_and_documented():
    """Like pytest's: a summary line, each parameter under ``:param name:``, the result under ``:return:``
    (``None`` hooks: none), and annotations on every parameter and the return."""
    import inspect

    for mod, name, fn in _hookspecs():
        doc = inspect.getdoc(fn) or ""
        sig = inspect.signature(fn)
        assert doc.splitlines() and doc.splitlines()[0].endswith("."), (mod, name, "summary line")
        assert sig.return_annotation is not inspect.Signature.empty, (mod, name, "return annotation")
        if sig.return_annotation != "None":
            assert ":return:" in doc, (mod, name)
        for p in sig.parameters.values():
            assert p.annotation is not inspect.Parameter.empty, (mod, name, p.name)
            assert f":param {p.name}:" in doc, (mod, name, p.name)


def test_every_hookspec_is_implemented_and_called_through_pluggy():
    """Each hook has a built-in implementation, and the registry, the CLI or the tools call it through pluggy."""
    import typer

    from glaze_lab import bench, study

    reg = Registry()
    called: list[str] = []
    reg.pm.add_hookcall_monitoring(lambda name, impls, kwargs: called.append(name), lambda *a: None)
    reg.load_entry_points(autoload=False)
    reg.pm.hook.glaze_commands(app=typer.Typer())
    bench.scene_groups(reg)
    study.study_problems(reg)
    study.stability_scenes(True, reg)
    for mod, name, _ in _hookspecs():
        impls = [i.plugin_name for i in getattr(reg.pm.hook, name).get_hookimpls()]
        assert impls, f"{mod}.{name}: no built-in plugin implements it"
        assert name in called, f"{mod}.{name} is never called through the plugin manager"


def test_help_and_plugin_listing_read_as_plain_text(glaze_cli, tmp_path):
    """No raw RST (``double backticks``) in ``glaze --help``, "1 stage" not "1 stages", and ``glaze plugins``
    lists the fields each stage reads and writes with unit, location and dtype."""
    from glaze_disc.convergence import SCENE_FILES

    from typer.testing import CliRunner

    from glaze_core.cli import add_plugin_commands, app

    helptext = glaze_cli("--help").stdout
    assert "``" not in helptext and "Usage" in helptext
    add_plugin_commands()
    for cmd in ("run", "validate", "scenes", "schema", "plugins", "bench", "study"):
        sub = CliRunner().invoke(app, [cmd, "--help"]).output
        assert "Usage" in sub and "``" not in sub, cmd
    one = glaze_cli("validate", str(SCENE_FILES["disc_grid"])).stdout
    assert "1 stage (" in one and "1 stages" not in one
    listing = glaze_cli("plugins").stdout
    assert "fields each stage reads and writes" in listing
    assert "cell_T [K] cell float32" in listing and "particle_x [m] particle vec3f" in listing


def test_nothing_cites_notes_outside_the_repository():
    """Facts are stated with their primary sources, not by pointing at design notes that do not ship."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True).stdout.split()
    notes = ("DESIGN" + ".md", "LAYOUT" + ".md")
    hits = [f for f in files if f.endswith((".py", ".md", ".toml")) and not f.startswith("docs/results/")
            and (root / f).is_file() and any(n in (root / f).read_text(errors="ignore") for n in notes)]
    assert not hits, hits


@pytest.mark.slow
def test_readme_plugin_snippet_installs_as_written(glaze_cli, tmp_path):
    """The README's pyproject.toml, copied as printed with a one-law module, pip-installs and registers."""
    import re
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"<!-- plugin-pyproject -->\s*```toml\n(.*?)```", readme, re.S)
    assert block, "README: the plugin pyproject snippet is missing its marker"
    from glaze_core.config import tomllib

    ours = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["name"]
    assert tomllib.loads(block.group(1))["project"]["dependencies"] == [ours], \
        f"README: the plugin snippet must depend on this distribution, {ours!r} ('glaze' on PyPI is another project)"
    src = tmp_path / "src"
    src.mkdir()
    (src / "pyproject.toml").write_text(textwrap.dedent(block.group(1)))
    (src / "my_glaze_law.py").write_text(textwrap.dedent('''
        import warp as wp
        from glaze_core import hookimpl
        from glaze_ice import StickingStage

        @wp.func
        def spring(d: wp.vec3, kappa: float, length: float) -> wp.vec3:
            return kappa * d / (length * length)

        class SpringSticking(StickingStage):
            """Linear spring toward each neighbour (README example)."""
            name = "spring"
            law = spring

        @hookimpl
        def glaze_stages():
            return [SpringSticking]
    '''))
    site = tmp_path / "site"
    # as a user would: pip builds it in an isolated environment with the [build-system] it declares
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(src)],
                         capture_output=True, text=True)
    assert pip.returncode == 0, pip.stdout + pip.stderr
    listing = glaze_cli("plugins", env={"PYTHONPATH": str(site)})
    assert listing.returncode == 0, listing.stderr
    assert "my-glaze-law" in listing.stdout and "sticking/spring" in listing.stdout


def test_scene_facts_are_read_as_attributes():
    """SceneFacts is a model, not a dict: ``ctx.scene.get(...)`` / ``ctx.scene[...]`` would crash at setup
    (it once did, in advect/rk, for every FLIP scene)."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    pattern = re.compile(r"\.scene\.get\(|\.scene\[|scene\.items\(\)")
    hits = [str(p.relative_to(root)) for d in ("glaze_core", "glaze_lab", "plugins", "examples")
            for p in (root / d).rglob("*.py") if pattern.search(p.read_text())]
    assert not hits, hits


def test_readme_phase_codes_and_law_base_classes_are_the_codes():
    """The plugin recipe (docs/plugins.md) states the phase codes and the law-only base classes; both are read
    here from the page as printed and checked against the code (a renumbered phase or a renamed hook fails)."""
    import re
    from pathlib import Path

    import glaze_core.phases as phases
    from glaze_ice import FreezeStage, StickingStage

    readme = (Path(__file__).resolve().parents[1] / "docs" / "plugins.md").read_text()
    printed = {name: int(code) for name, code in re.findall(r"`(SUPERCOOLED|WATER|ICE|SOLID) = (\d)`", readme)}
    assert printed == {name.upper(): int(getattr(phases, name.upper())) for name in phases.NAMES}
    assert "`glaze_ice.StickingStage`: set `law`" in readme and "`glaze_ice.FreezeStage`: set `criterion`" in readme
    assert StickingStage.law is None and FreezeStage.criterion is None  # the hooks a subclass sets
    assert callable(FreezeStage.criterion_constants)
