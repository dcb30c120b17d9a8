"""Shared fixtures: devices to run kernels on, small scene documents, a CLI runner."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path

import pytest

from glaze_core.config import read_document
from glaze_core.devices import available_devices
from glaze_disc.convergence import SCENE_FILES

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

DEVICES = available_devices()
"""The devices every ``device`` test runs on: the same list in every xdist worker (each worker starts Warp and
lists them itself), so that the workers collect the same test ids."""


def _serialise_kernel_builds() -> None:
    """Under pytest-xdist (``-n``): one worker at a time loads (and so compiles) a given Warp module.

    Warp's kernel cache is safe for concurrent processes (each builds in a folder of its own and renames it into
    place), but two workers that need the same module at once would both compile it, doubling the suite's longest
    waits on a 2-core machine. A lock file per module name in the cache makes the second wait for the first and
    then load the cached binary. Warp's ``Module.load`` is private: on a Warp without it nothing is changed."""
    import fcntl
    import re
    import threading

    import warp as wp

    Module = getattr(getattr(getattr(wp, "_src", None), "context", None), "Module", None)
    if Module is None or not hasattr(Module, "load") or getattr(Module.load, "_glaze_serialised", False):
        return
    locks = Path(wp.config.kernel_cache_dir or Path.home() / ".cache" / "warp") / "glaze-xdist-locks"
    locks.mkdir(parents=True, exist_ok=True)
    held = threading.local()
    original = Module.load

    def load(self, device, *args, **kwargs):
        name = re.sub(r"[^A-Za-z0-9_.-]", "_", str(self.name))[:200]
        if getattr(held, "names", None) is None:
            held.names = set()
        if name in held.names:
            return original(self, device, *args, **kwargs)
        with open(locks / f"{name}.lock", "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            held.names.add(name)
            try:
                return original(self, device, *args, **kwargs)
            finally:
                held.names.discard(name)
                fcntl.flock(fh, fcntl.LOCK_UN)

    load._glaze_serialised = True
    Module.load = load


if os.environ.get("PYTEST_XDIST_WORKER"):
    _serialise_kernel_builds()


def pytest_terminal_summary(terminalreporter):
    """Name the Warp and the devices the kernels ran on at the end of the log, also under -q (CI runs the newest
    Warp the pins allow)."""
    import warp as wp

    terminalreporter.write_line(f"warp-lang {wp.__version__}; kernels ran on: {', '.join(DEVICES)}")


def pytest_generate_tests(metafunc):
    """Every test taking a ``device`` argument runs on every device present (CPU always)."""
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", DEVICES)


def small_disc(n: int = 16, particles: int = 0, steps: int = 5, dt: float = 10.0, **conduction) -> dict:
    """The disc validation on an n×n grid (a few steps), as a config document."""
    doc = read_document(SCENE_FILES["disc_particles" if particles else "disc_grid"])
    doc = copy.deepcopy(doc)
    doc["simulation"].update(steps=steps, dt=dt, device="cpu", timing=False)
    doc["grid"] = {"shape": [n, n, 1], "cell_size": 0.1 / n}
    doc["observers"] = []
    doc.pop("output", None)
    if particles:
        doc["scene"]["params"]["particles"] = particles
        doc["particles"] = {"capacity": particles, "radius": 0.0005 * 50 / n}
    for st in doc["pipeline"]:
        if st["slot"] == "conduction":
            st["params"].update(conduction)
    return doc


@pytest.fixture
def disc_doc():
    return small_disc


def run_glaze(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the installed ``glaze`` CLI in a subprocess (a fresh plugin registry). A ``PYTHONPATH`` in ``env`` goes
    before the caller's, so that a test's extra plugin adds to the tree under test instead of hiding it."""
    env = dict(env or {})
    if env.get("PYTHONPATH") and os.environ.get("PYTHONPATH"):
        env["PYTHONPATH"] += os.pathsep + os.environ["PYTHONPATH"]
    full_env = {**os.environ, **env}
    return subprocess.run([sys.executable, "-m", "glaze_core.cli", *args], cwd=cwd, env=full_env,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture
def glaze_cli():
    return run_glaze
