"""Physics has one home: no literal 273.15, 9.81, π digits or integer phase comparison outside it.

The melting point, gravity and π are ``glaze_core.physics``'s ``T_MELT``, ``G`` and ``PI``; a phase is tested
with ``is_liquid``/``is_fixed``/``is_ice``/``is_solid`` in a kernel and compared with ``glaze_core.phases``'
``SUPERCOOLED``/``WATER``/``ICE``/``SOLID`` on the host. A literal written elsewhere drifts from the one home
(issue 29 counted 273.15 in 45 lines of 14 files while ``T_MELT`` existed). The test reads every ``.py`` file
of the core, the lab and the plugins as a syntax tree, so docstrings and comments (which may name 273.15 K
for a reader) are not flagged, and ``-9.81`` or ``T_air=273.15 + T`` are.
"""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("glaze_core", "glaze_lab", "plugins")

ALLOWED = ("glaze_core/physics.py", "glaze_core/phases.py", "plugins/*/physics.py",
           "plugins/glaze_ice/freeze/physics.py")
"""The physics homes: the only files that may write these numbers."""

PHASE_NAME = re.compile(r"(?:^|_)(?:ph|phases?)(?:\d*|_\w*)$")
"""A name that holds a particle phase: ``ph``, ``phase``, ``particle_phase``, ``ph_j``, ``phase_i``, ``ph2``."""

PHASE_CODES = range(4)  # SUPERCOOLED, WATER, ICE, SOLID


def _number(node: ast.AST) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return node.value
    return None


def _forbidden_number(value) -> str | None:
    if isinstance(value, float):
        if value == 273.15:
            return "273.15 (use glaze_core.physics.T_MELT)"
        if value == 9.81:
            return "9.81 (use glaze_core.physics.G)"
        if abs(value - math.pi) < 1e-5:
            return f"{value!r}: π digits (use glaze_core.physics.PI or math.pi)"
    return None


def _phase_like(node: ast.AST) -> bool:
    """``ph``, ``self.phase``, ``particle_phase[i]``, ``phase[i]``, ``snap["phase"]``: a name, attribute or
    subscript named like a phase, or a subscript by such a key."""
    if isinstance(node, ast.Subscript):
        key = node.slice
        if isinstance(key, ast.Constant) and isinstance(key.value, str) and PHASE_NAME.search(key.value):
            return True
        return _phase_like(node.value)
    if isinstance(node, ast.Name):
        return bool(PHASE_NAME.search(node.id))
    if isinstance(node, ast.Attribute):
        return bool(PHASE_NAME.search(node.attr))
    return False


def _phase_code(node: ast.AST) -> int | None:
    """An int literal 0–3, bare or cast (``2``, ``wp.int32(2)``)."""
    if isinstance(node, ast.Call) and len(node.args) == 1 and not node.keywords:
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if name in ("int", "int32", "int8", "int64"):
            node = node.args[0]
    value = _number(node)
    if isinstance(value, int) and value in PHASE_CODES:
        return value
    return None


def offenders(source: str, filename: str = "<source>") -> list[str]:
    """Every forbidden literal and integer phase comparison in ``source``, as ``file:line: what``."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Constant):
            why = _forbidden_number(_number(node))
            if why:
                found.append(f"{filename}:{node.lineno}: literal {why}")
        elif isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            for a, b in zip(sides, sides[1:]):
                for name, code in ((a, b), (b, a)):
                    if _phase_like(name) and _phase_code(code) is not None:
                        found.append(f"{filename}:{node.lineno}: integer phase comparison {ast.unparse(node)!r} "
                                     "(use the glaze_core.physics phase tests, or glaze_core.phases' constants)")
    return found


def allowed(rel: str) -> bool:
    return any(Path(rel).match(pattern) and len(Path(rel).parts) == len(Path(pattern).parts)
               for pattern in ALLOWED)


def scanned_files() -> list[Path]:
    files = [p for top in SCANNED for p in sorted((ROOT / top).rglob("*.py"))]
    return [p for p in files if not allowed(p.relative_to(ROOT).as_posix())]


def test_no_physics_literal_outside_its_home():
    found = [hit for p in scanned_files()
             for hit in offenders(p.read_text(encoding="utf-8"), p.relative_to(ROOT).as_posix())]
    assert not found, "physics written outside its home:\n" + "\n".join(found)


def test_the_scan_covers_the_tree_and_spares_only_the_homes():
    names = {p.relative_to(ROOT).as_posix() for p in scanned_files()}
    assert "glaze_core/particles.py" in names and "plugins/glaze_ice/emit.py" in names
    assert "glaze_lab/study.py" in names
    assert "glaze_core/physics.py" not in names and "glaze_core/phases.py" not in names
    assert allowed("plugins/glaze_flip/physics.py") and allowed("plugins/glaze_ice/freeze/physics.py")
    assert not allowed("plugins/glaze_ice/freeze/kernels.py") and not allowed("plugins/glaze_ice/physics_extra.py")
    assert not allowed("plugins/glaze_ice/sub/deeper/physics.py")


PLANTED = '''
"""A docstring may say 273.15 K, 9.81 m/s² and 3.14159."""
import math
T = 268.15 - 273.15
g = (0.0, -9.81, 0.0)
m = rho * 3.14159265358979 / 6.0 * D ** 3
if ph == 2:
    pass
liquid = mass[phase <= 1]
frozen = particle_phase[i] >= wp.int32(2)
if 3 == self.phase:
    pass
solid = x[ph_j != 3]
branch = snap["phase"] == 3
'''

CLEAN = '''
"""Nothing here is forbidden: T_MELT = 273.15 K in prose."""
import math
from glaze_core.physics import G, PI, T_MELT, is_liquid
from glaze_core.phases import ICE, SUPERCOOLED, WATER
T = 268.15 - T_MELT
g = (0.0, -G, 0.0)
area = math.pi * r * r
if ph == ICE:
    pass
liquid = np.isin(ph, (SUPERCOOLED, WATER))
n = count == 2
k = phase_count >= 4
step = 2 * PI
name = snap["title"] == 3
'''


def test_a_planted_offender_fails_the_scan():
    found = offenders(PLANTED, "planted.py")
    lines = sorted(int(hit.split(":")[1]) for hit in found)
    assert lines == [4, 5, 6, 7, 9, 10, 11, 13, 14], found
    assert offenders(CLEAN, "clean.py") == []


def test_a_planted_file_in_the_tree_is_found(tmp_path, monkeypatch):
    """The file walk itself: an offender in a new plugin module is reported with its path."""
    plugin = tmp_path / "plugins" / "glaze_new"
    plugin.mkdir(parents=True)
    (plugin / "stage.py").write_text("T_MELT = 273.15\n", encoding="utf-8")
    (plugin / "physics.py").write_text("T_MELT = 273.15\n", encoding="utf-8")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    hits = [hit for p in scanned_files() for hit in offenders(p.read_text(), p.relative_to(tmp_path).as_posix())]
    assert hits == ["plugins/glaze_new/stage.py:1: literal 273.15 (use glaze_core.physics.T_MELT)"]

