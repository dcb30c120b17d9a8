"""The README's freezing-law recipe, followed as a new user would: its pyproject.toml, a ``FreezeStage`` subclass
that sets ``criterion`` and ``criterion_constants()``, installed with pip, and the shipped default scene copied
with only the freeze stage's ``impl`` changed.

``FreezeStage.Params`` is ``FreezeParams``, so the law as printed takes the copied scene's freeze parameters as
they are (``preset`` and ``contact_distance`` included), and a fault in them is one exit-2 line naming the plugin;
naming ``Params = glaze_ice.FreezeParams`` explicitly changes nothing.
"""

from __future__ import annotations

import re
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
LAW_NAME = "early"


def readme_recipe() -> tuple[str, str]:
    """(the plugin pyproject.toml, the criterion's parameter list) as the README and the recipe it links to,
    docs/plugins.md, print them."""
    text = README.read_text()
    block = re.search(r"<!-- plugin-pyproject -->\s*```toml\n(.*?)```", text, re.S)
    assert block, "README: the plugin pyproject snippet is missing its marker"
    recipe = (ROOT / "docs" / "plugins.md").read_text()  # the README's "The whole recipe" link
    sig = re.search(r"`@wp\.func\s+criterion\((.*?)\)\s*->\s*int`", recipe, re.S)
    assert sig, "docs/plugins.md: the freezing-law step (a @wp.func criterion(...) -> int) is missing"
    return textwrap.dedent(block.group(1)), " ".join(sig.group(1).split())


def law_module(signature: str, with_params: bool) -> str:
    """A law written from the recipe: freeze once the heat lost per area passes c[0]."""
    return textwrap.dedent(f'''
        import warp as wp
        from glaze_core import hookimpl
        from glaze_ice import {"FreezeParams, " if with_params else ""}FreezeStage

        @wp.func
        def early_criterion({signature}) -> int:
            if cooling >= c[0]:
                return 1
            return 0

        class EarlyFreeze(FreezeStage):
            """Freeze once 100 J/m² are lost (README recipe)."""
            name = "{LAW_NAME}"
            criterion = early_criterion
            {"Params = FreezeParams" if with_params else ""}

            def criterion_constants(self):
                return (100.0, 0.0, 0.0, 0.0)

        @hookimpl
        def glaze_stages():
            return [EarlyFreeze]
    ''')


def install(site: Path, with_params: bool) -> Path:
    """The README's distribution as pip would lay it out in ``site``: the module and its dist-info with the
    entry points of the printed pyproject.toml (``tests/test_contracts.py`` pip-installs the same file)."""
    pyproject, signature = readme_recipe()
    project = tomllib.loads(pyproject)
    meta = project["project"]
    module = project["tool"]["setuptools"]["py-modules"][0]
    site.mkdir(parents=True)
    (site / f"{module}.py").write_text(law_module(signature, with_params))
    info = site / f"{meta['name'].replace('-', '_')}-{meta['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {meta['name']}\nVersion: {meta['version']}\n")
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items())
        for group, eps in meta["entry-points"].items()))
    return site


def copied_default_scene(tmp_path: Path, params: str | None = None, steps: int | None = None) -> Path:
    """The shipped default scene with only the freeze stage's impl changed (its params kept as shipped, or
    replaced by ``params``; ``steps`` shortens the run)."""
    text = (ROOT / "glaze_core" / "scenes" / "default.toml").read_text()
    new, n = re.subn(r'(slot = "freeze"\s*\nimpl = )"[a-z_]+"(\s*\nparams = )(\{[^\n]*\})',
                     lambda m: f'{m.group(1)}"{LAW_NAME}"{m.group(2)}{params if params is not None else m.group(3)}',
                     text)
    assert n == 1, "the default scene has one freeze stage, its params on one line"
    if steps is not None:
        new = re.sub(r"(\[simulation\][^\[]*?\nsteps = )\d+", rf"\g<1>{steps}", new, count=1, flags=re.S)
    path = tmp_path / "my_scene.toml"
    path.write_text(new)
    return path


@pytest.fixture(scope="module")
def law_as_printed(tmp_path_factory):
    return install(tmp_path_factory.mktemp("as_printed") / "site", with_params=False)


@pytest.fixture(scope="module")
def law_with_params(tmp_path_factory):
    return install(tmp_path_factory.mktemp("with_params") / "site", with_params=True)


def _one_line_errors(res) -> list[str]:
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    return res.stderr.strip().splitlines()


def test_law_as_printed_takes_the_copied_default_scene_and_its_faults_name_the_plugin(glaze_cli, tmp_path,
                                                                                      law_as_printed):
    env = {"PYTHONPATH": str(law_as_printed)}
    listing = glaze_cli("plugins", env=env)
    assert listing.returncode == 0, listing.stderr
    assert f"freeze/{LAW_NAME}" in listing.stdout
    # FreezeStage's Params is FreezeParams: the copied default scene's freeze params are taken as shipped
    res = glaze_cli("validate", str(copied_default_scene(tmp_path)), cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr
    # a misspelt key: exit 2, one line naming the plugin, the key and the closest one it takes
    lines = _one_line_errors(glaze_cli("validate", str(copied_default_scene(tmp_path, params="{ contact_distnce = 1.0 }")),
                                       cwd=tmp_path, env=env))
    assert len(lines) == 1 and "plugin 'mylaw'" in lines[0] and "contact_distnce" in lines[0], lines
    assert "contact_distance" in lines[0], lines


def test_law_with_freeze_params_takes_the_copied_default_scene(glaze_cli, tmp_path, law_with_params):
    res = glaze_cli("validate", str(copied_default_scene(tmp_path)), cwd=tmp_path,
                    env={"PYTHONPATH": str(law_with_params)})
    assert res.returncode == 0, res.stderr


@pytest.mark.slow
def test_law_with_freeze_params_runs_the_copied_default_scene(glaze_cli, tmp_path, law_with_params):
    res = glaze_cli("run", str(copied_default_scene(tmp_path)), "--steps", "3", "--json", cwd=tmp_path,
                    env={"PYTHONPATH": str(law_with_params)})
    assert res.returncode == 0, res.stdout + res.stderr
