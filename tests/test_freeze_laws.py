"""The freezing stage's laws (``glaze_ice.freeze.laws``, docs/freeze-laws.md): chosen by name, registered through the
hook ``glaze_freeze_laws``, fused into the kernels at assembly; a third party's law runs with no kernel edit.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from glaze_core.errors import PluginError
from glaze_core.phases import ICE, WATER
from glaze_core.physics import T_MELT
from glaze_core.plugins import Registry, plugin_module
from glaze_core.hookspecs import hookimpl
from glaze_ice.common import ice_mass
from glaze_ice.freeze import laws

from .conftest import ROOT
from .test_layer_growth import hanging_drop, steps_to_new_particle
from .test_surface_balance import DT, K, L_F, M, Q, R_D

FREEZE = ROOT / "plugins" / "glaze_ice" / "freeze"


def kernels_of(path: Path):
    """(name, argument count) of every ``@wp.kernel`` in a module, nested (kernel factories) included."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef) and any("kernel" in ast.unparse(d) for d in node.decorator_list):
            yield node.name, len(node.args.args)


def test_no_freeze_kernel_takes_more_than_20_arguments():
    found = {f"{p.name}:{name}": n for p in sorted(FREEZE.glob("*.py")) for name, n in kernels_of(p)}
    assert len(found) >= 10  # the folder's kernels were found
    assert {k: n for k, n in found.items() if n > 20} == {}


def test_no_kernel_branches_on_a_law_name_or_code():
    """The laws differ in their functions and host flags only: no kernel compares a ``tip``, ``growth`` or
    ``balance`` (a name or an integer code) and the stage passes none to a launch."""
    for p in sorted(FREEZE.glob("*.py")):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Compare):
                names = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
                assert not names & {"tip", "growth", "balance"}, f"{p.name}:{node.lineno}: {ast.unparse(node)}"


def test_the_built_in_laws_are_registered_through_the_hook():
    reg = Registry()
    reg.load_entry_points(autoload=False)
    table = laws.collect(reg)
    assert {k: sorted(v) for k, v in table.items()} == {"balance": ["particle", "surface"],
                                                        "growth": ["layer", "whole"],
                                                        "tip": ["dense", "spongy", "tube"]}
    assert {plugin for kind in table.values() for _, plugin in kind.values()} == {"ice"}


def test_a_law_name_given_twice_is_an_error_naming_the_plugin():
    reg = Registry()
    reg.load_entry_points(autoload=False)
    tube = laws.lookup("tip", "tube")

    @hookimpl
    def glaze_freeze_laws():
        return [laws.TipLaw("tube", pendant=True, ice=tube.ice, takes=tube.takes, waits=tube.waits)]

    reg.register(plugin_module("my_tubes", glaze_freeze_laws=glaze_freeze_laws), "my_tubes")
    with pytest.raises(PluginError, match="my_tubes.*tip law 'tube' is already registered by plugin 'ice'"):
        laws.collect(reg)

    @hookimpl
    def glaze_freeze_laws():  # noqa: F811 - a second plugin, returning something that is no law
        return ["tube"]

    reg = Registry()
    reg.load_entry_points(autoload=False)
    reg.register(plugin_module("not_laws", glaze_freeze_laws=glaze_freeze_laws), "not_laws")
    with pytest.raises(PluginError, match="not_laws.*not a BalanceLaw, GrowthLaw or TipLaw"):
        laws.collect(reg)


def test_an_unknown_law_is_a_config_error_naming_it(glaze_cli, tmp_path):
    """``glaze validate`` exits 2 naming the parameter, the registered laws and the one meant."""
    scene = (ROOT / "examples" / "icicles" / "icicles_flip_feed.toml").read_text()
    assert 'tip = "tube"' in scene
    bad = tmp_path / "bad.toml"
    bad.write_text(scene.replace('tip = "tube"', 'tip = "tubes"'))
    r = glaze_cli("validate", str(bad))
    assert r.returncode == 2, r.stderr
    assert "tip = 'tubes' is no registered tip law" in r.stderr and "did you mean 'tube'?" in r.stderr
    assert "Traceback" not in r.stderr


def test_a_third_party_tip_law_runs_in_a_scene_with_no_kernel_edit(device):
    """examples/glaze-example-law's ``fixed_sponge`` tip (a ``TipLaw`` from its ``glaze_freeze_laws`` hook; its
    ice before the next tip particle is SPONGE_ICE·m_0 whatever the water's temperature) on the hanging drop of
    test_layer_growth, at T_m: the built-in spongy tip makes no sponge of water at T_m (the tip is dense, and no
    particle comes before a full one), the fixed sponge makes its tip particle once the patch has frozen a quarter
    of a particle, below the patch, holding the rest of M as water (its stored heat (M − SPONGE_ICE·M)·L_f). Mass
    is exact."""
    from glaze_example_law import FIXED_SPONGE, SPONGE_ICE

    assert laws.lookup("tip", "fixed_sponge") is FIXED_SPONGE
    sim, pos = hanging_drop(device, "fixed_sponge", T_drop=T_MELT)
    assert type(sim.stages[0]).__module__ == "glaze_ice.freeze.stage"  # glaze_ice's own stage and kernels
    sim.step()
    patch = float(sim.state.particle_surface_area.numpy()[13])
    per_step = K * Q * patch * DT / L_F  # kg of deposit a substep
    ice = SPONGE_ICE * M
    assert ice / per_step > 5  # the sponge's ice takes several substeps
    first = steps_to_new_particle(sim, 19, 400)
    assert first is not None and first + 1 == pytest.approx(ice / per_step, abs=1.01)
    st = sim.state
    ph, m, x = st.live_particles("particle_phase"), st.live_particles("particle_mass"), st.live_particles("particle_x")
    assert ph[19] == ICE and m[19] == pytest.approx(M, rel=1e-6)
    assert x[19] == pytest.approx(np.asarray(pos[13]) - np.array([0.0, 2 * R_D, 0.0]), abs=1e-7)  # plumb below
    held = float(st.particle_cooling.numpy()[19]) * 4 * math.pi * R_D**2
    assert held == pytest.approx((M - ice) * L_F, rel=1e-3)
    assert ice_mass(st) + float(m[ph <= WATER].sum()) == pytest.approx(1.2 * M, rel=1e-5)
    spongy, _ = hanging_drop(device, "spongy", T_drop=T_MELT)  # the built-in law on the same drop: dense at T_m
    assert steps_to_new_particle(spongy, 19, first + 1) is None
