"""The graph-capture contract, checked on the CPU: a stage's ``step()`` is Warp launches only.

Every registered stage (built-in and third-party plugins alike) runs one substep under a guard
that fails on what CUDA-graph capture cannot take: allocation (``wp.zeros``, ``wp.empty``,
``wp.array``, ``wp.clone``...) and host read-back (``array.numpy()``, ``.list()``, host
``assign``). Warp's own internals are not guarded (only calls made from plugin or core code),
so capturable Warp utilities such as ``wp.utils.array_scan`` pass. A stage no scene here
covers fails the test too: a new stage must join one of the scenes below.
"""

from __future__ import annotations

import contextlib
import inspect
import sys

import pytest
import warp as wp

from glaze_core import simulate
from glaze_core.plugins import default_registry

from .conftest import small_disc

ALLOCATORS = ("zeros", "zeros_like", "empty", "empty_like", "ones", "ones_like", "full", "full_like", "clone",
              "from_numpy")
READBACKS = ("numpy", "list", "__array__")
ARRAY = wp.array  # the array class: its constructor allocates unless it wraps an existing pointer (a view)
ARRAY_SIGNATURE = inspect.signature(ARRAY.__init__)


class CaptureViolation(AssertionError):
    pass


def _outside_warp(depth: int = 2) -> bool:
    """True when the guarded function was called from code that is not Warp's own."""
    name = sys._getframe(depth).f_globals.get("__name__", "")
    return not (name == "warp" or name.startswith("warp."))


@contextlib.contextmanager
def capture_guard(stage_key: str, monkeypatch):
    """Within the block, an allocation or host read-back made by non-Warp code raises CaptureViolation."""
    with monkeypatch.context() as m:
        def forbid(what, original):
            def guarded(*args, **kwargs):
                if _outside_warp():
                    raise CaptureViolation(f"stage {stage_key}: step() calls {what} (not capturable in a CUDA graph)")
                return original(*args, **kwargs)
            return guarded

        for name in ALLOCATORS:
            if hasattr(wp, name):
                m.setattr(wp, name, forbid(f"wp.{name}", getattr(wp, name)))
        for name in READBACKS:
            if hasattr(ARRAY, name):
                m.setattr(ARRAY, name, forbid(f"array.{name}()", getattr(ARRAY, name)))
        original_init = ARRAY.__init__

        def init(self, *args, **kwargs):
            if _outside_warp() and ARRAY_SIGNATURE.bind(self, *args, **kwargs).arguments.get("ptr") is None:
                raise CaptureViolation(f"stage {stage_key}: step() allocates a wp.array (not capturable)")
            return original_init(self, *args, **kwargs)

        m.setattr(ARRAY, "__init__", init)
        original_assign = ARRAY.assign

        def assign(self, src):
            if _outside_warp() and not isinstance(src, ARRAY):
                raise CaptureViolation(f"stage {stage_key}: step() assigns host data to a device array")
            return original_assign(self, src)

        m.setattr(ARRAY, "assign", assign)
        yield


def guarded_substep(sim, monkeypatch) -> None:
    with wp.ScopedDevice(sim.device):
        for st in sim.stages:
            with capture_guard(st.key, monkeypatch):
                st.step(sim.state)


def _disc_docs():
    for impl, params in (("crank_nicolson", {}), ("backward_euler", {}), ("explicit_euler", {"held_boundary": "cell"}),
                         ("jacobi", {})):
        doc = small_disc(n=8, particles=40, steps=2)
        doc["pipeline"] = [{"slot": "exchange", "impl": "fourier"},
                           {"slot": "conduction", "impl": impl, "params": params}]
        yield f"disc+{impl}", doc


def _flip_docs():
    from glaze_flip.presets import flip_document, fuse_g2p

    for transfer in ("flip", "apic"):
        for projection in ("pcg", "jacobi"):
            yield f"flip {transfer}+{projection}", flip_document(
                shape=(8, 8, 1), cell_size=0.01, dt=1e-3, steps=2, liquid=[((0, 0, 0), (0.04, 0.04, 0.01))],
                drops=[(0.06, 0.07, 0.005)], transfer=transfer, projection=projection)
    doc = flip_document(shape=(8, 8, 1), cell_size=0.01, dt=1e-3, steps=2, liquid=[((0, 0.02, 0), (0.04, 0.06, 0.01))],
                        solid=[((0, 0, 0), (0.08, 0.02, 0.01))], p2g_params={"solid": "levelset"})
    doc["pipeline"].insert(2, {"slot": "adhesion", "impl": "wetting", "params": {}})
    yield "flip levelset+adhesion", doc
    yield "flip fused g2p", fuse_g2p(flip_document(  # advect/rk with gather = "flip": a parameter, not a stage
        shape=(8, 8, 1), cell_size=0.01, dt=1e-3, steps=2, liquid=[((0, 0, 0), (0.04, 0.04, 0.01))]))


def _ice_docs():
    from glaze_ice.lab import glaze_scene

    laws = [("paper", "heat_balance"), ("smooth", "threshold"), ("none", "heat_balance")]
    reg = default_registry()
    laws += [("capillary", "nucleation")] if ("sticking", "capillary") in reg.stages else []
    for sticking, freeze in laws:
        doc, _ = glaze_scene(8, "cpu", steps=2, sticking=sticking, freeze=freeze, particles=200, time_lapse=50.0)
        doc["simulation"]["cuda_graph"] = False
        yield f"glaze {sticking}+{freeze}", doc
    doc, _ = glaze_scene(8, "cpu", steps=2, particles=200, time_lapse=50.0)
    doc["pipeline"] = [st for st in doc["pipeline"] if st["slot"] in ("emit", "freeze")]
    doc["pipeline"].insert(1, {"slot": "advect", "impl": "ballistic", "params": {}})
    yield "glaze ballistic", doc
    for impingement in ("particles", "flux"):  # the surface film: rain particles that join it, or rain as a flux
        doc, _ = glaze_scene(8, "cpu", steps=2, particles=200, time_lapse=50.0)
        film = {"slot": "film", "impl": "lubrication", "params": {"impingement": impingement, "h_c": 10.0}}
        doc["pipeline"] = ([st for st in doc["pipeline"] if st["slot"] == "emit"]
                           + [{"slot": "advect", "impl": "ballistic", "params": {}}, film]
                           if impingement == "particles" else [film])
        yield f"glaze film {impingement}", doc


SCENES = [*_disc_docs(), *_flip_docs(), *_ice_docs()]


@pytest.mark.parametrize("label,doc", SCENES, ids=[s[0] for s in SCENES])
def test_every_stage_step_is_capturable(label, doc, monkeypatch):
    doc["simulation"]["device"] = "cpu"
    sim = simulate(doc)
    sim.step()  # module loads and first-use work happen outside the guard, as before a graph capture
    guarded_substep(sim, monkeypatch)


def test_the_scenes_cover_every_registered_stage():
    covered = {f"{st['slot']}/{st['impl']}" for _, doc in SCENES for st in doc["pipeline"]}
    registered = {f"{slot}/{name}" for slot, name in default_registry().stages}
    assert registered <= covered, f"stages no capture scene runs: {sorted(registered - covered)}"


def test_the_guard_catches_allocation_and_readback(monkeypatch):
    """The guard itself can fail: a step that allocates, and one that reads back, are both caught."""
    sim = simulate(small_disc(n=8, steps=1))
    st = sim.stages[0]
    for bad in (lambda state: wp.zeros(3, dtype=float), lambda state: state.cell_T.numpy(),
                lambda state: wp.array([1.0, 2.0], dtype=float)):
        monkeypatch.setattr(st, "step", bad)
        with pytest.raises(CaptureViolation, match=st.key):
            guarded_substep(sim, monkeypatch)


def test_the_particle_sort_is_capturable(monkeypatch):
    """``particles.sort_every``'s sort (between steps) is launches only, as its docstring says."""
    from glaze_flip.presets import flip_document

    doc = flip_document(shape=(8, 8, 1), cell_size=0.01, dt=1e-3, steps=2, liquid=[((0, 0, 0), (0.04, 0.04, 0.01))])
    doc["simulation"]["device"] = "cpu"
    doc["particles"]["sort_every"] = 1
    sim = simulate(doc)
    sim.step()  # first use (module loads) outside the guard
    with wp.ScopedDevice(sim.device), capture_guard("particles.sort_every", monkeypatch):
        sim.state.sorter.sort()
