"""Plugin loading through entry points: listing, errors naming plugin and distribution, autoload switch."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from glaze_core import PluginError, Stage, hookimpl, simulate
from glaze_core.plugins import Registry, default_registry, plugin_module

from .conftest import SCENE_FILES, small_disc


def fake_distribution(root: Path, dist: str, module: str, source: str, entry: str = "fake") -> Path:
    """A minimal installed distribution (dist-info + module) on a directory put on PYTHONPATH."""
    info = root / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(f"[glaze]\n{entry} = {module}\n")
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    return root


def test_builtin_plugins_listed(glaze_cli):
    result = glaze_cli("plugins")
    assert result.returncode == 0, result.stderr
    for text in ("thermal", "glaze", "conduction/crank_nicolson", "exchange/fourier", "builder disc"):
        assert text in result.stdout


def test_third_party_plugin_listed_and_selected_from_config(glaze_cli, tmp_path):
    """The example distribution in examples/glaze-plugin-conduction (installed by the test command)."""
    result = glaze_cli("plugins")
    assert "glaze-conduction-jacobi" in result.stdout and "conduction/jacobi" in result.stdout
    ref_doc = small_disc(steps=20, held_boundary="cell")
    ref_doc["pipeline"][0]["impl"] = "backward_euler"  # the same discretisation, solved by CG
    reference = simulate(ref_doc)
    reference.run(progress=False)
    doc = small_disc(steps=20)
    doc["pipeline"] = [{"slot": "conduction", "impl": "jacobi", "params": {"sweeps": 60}}]
    sim = simulate(doc)
    sim.run(progress=False)
    assert type(sim.stages[0]).__module__ == "glaze_conduction_jacobi"
    T, T_ref = sim.state.cell_T.numpy(), reference.state.cell_T.numpy()
    assert np.abs(T - T_ref).max() < 2e-3  # Jacobi sweeps converge to the CG solution
    assert np.abs(T - 283.15).max() > 1.0  # and it really conducted


def test_plugin_failing_on_import_is_named(glaze_cli, tmp_path):
    site = fake_distribution(tmp_path / "site", "broken-plugin", "broken_glaze_plugin",
                             "raise RuntimeError('boom at import')\n", entry="broken")
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE_FILES["disc_grid"].read_text())
    for args in (("plugins",), ("validate", str(scene)), ("run", str(scene))):
        result = glaze_cli(*args, cwd=tmp_path, env={"PYTHONPATH": str(site)})
        assert result.returncode == 2, (args, result.stdout, result.stderr)
        assert "'broken'" in result.stderr and "broken-plugin 1.2.3" in result.stderr
        assert "boom at import" in result.stderr
    assert not (tmp_path / "out").exists()
    # The autoload switch skips third-party plugins: the same run now validates.
    result = glaze_cli("validate", str(scene), cwd=tmp_path,
                       env={"PYTHONPATH": str(site), "GLAZE_DISABLE_PLUGIN_AUTOLOAD": "1"})
    assert result.returncode == 0, result.stderr


def test_misspelled_hookimpl_is_named(glaze_cli, tmp_path):
    site = fake_distribution(tmp_path / "site", "typo-plugin", "typo_glaze_plugin", """
        from glaze_core import hookimpl

        @hookimpl
        def glaze_stagse():
            return []
    """, entry="typo")
    result = glaze_cli("plugins", env={"PYTHONPATH": str(site)})
    assert result.returncode == 2
    assert "'typo'" in result.stderr and "typo-plugin" in result.stderr and "glaze_stagse" in result.stderr


class _Copy(Stage):
    """A stage that only exists to collide."""

    slot = "conduction"
    name = "crank_nicolson"


def test_duplicate_stage_names_both_plugins():
    reg = Registry()
    reg.load_entry_points(autoload=False)
    plugin = plugin_module(glaze_stages=hookimpl(lambda: [_Copy]))
    with pytest.raises(PluginError) as err:
        reg.register(plugin, "copycat", "copycat-dist", "0.1")
    msg = str(err.value)
    assert "copycat" in msg and "copycat-dist" in msg and "'thermal'" in msg


def test_duplicate_plugin_name():
    reg = Registry()
    reg.load_entry_points(autoload=False)
    with pytest.raises(PluginError, match="already registered"):
        reg.register(plugin_module(), "thermal", "other-dist")


def test_registered_from_python_same_path():
    """A plugin object registered in code provides stages exactly like an entry point."""
    reg = Registry()
    reg.load_entry_points(autoload=False)

    class Halve(Stage):
        """Halves the cell temperatures (test stage)."""

        slot = "test"
        name = "halve"
        reads = ("cell_T",)
        writes = ("cell_T",)

        def step(self, state):
            import warp as wp

            wp.launch(_halve, dim=state.cell_T.shape, inputs=[state.cell_T], device=self.ctx.device)

    reg.register(plugin_module(glaze_stages=hookimpl(lambda: [Halve])), "halver")
    doc = small_disc(steps=1)
    doc["pipeline"] = [{"slot": "test", "impl": "halve"}]
    sim = simulate(doc, registry=reg)
    before = sim.state.cell_T.numpy().copy()
    sim.run(progress=False)
    assert np.allclose(sim.state.cell_T.numpy(), before / 2)
    assert "test/halve" in reg.plugins["halver"].stages
    assert default_registry() is not reg


import warp as wp  # noqa: E402


@wp.kernel
def _halve(T: wp.array3d(dtype=wp.float32)):
    i, j, k = wp.tid()
    T[i, j, k] = 0.5 * T[i, j, k]
