"""The import graph of glaze_core, glaze_lab and the built-in plugins, read from the source (AST).

Every ``import`` counts, those inside functions too (an import moved into a function to dodge a cycle is
still a cycle); only imports under ``if TYPE_CHECKING:`` are left out, as they never run. The layers are
core → plugins → lab: the core imports no plugin and no tool, a plugin imports the core and itself only (no
other plugin, not the lab: the lab hands its case types to the plugins' hooks), the lab imports no plugin.
And no module imports itself back through others.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE, LAB = "glaze_core", "glaze_lab"
PLUGINS = tuple(sorted(p.name for p in (ROOT / "plugins").iterdir() if (p / "__init__.py").is_file()))


def package_dirs() -> dict[str, Path]:
    return {CORE: ROOT / CORE, LAB: ROOT / LAB, **{p: ROOT / "plugins" / p for p in PLUGINS}}


def modules() -> dict[str, Path]:
    """Dotted module name → source file of every module of the scanned packages."""
    out = {}
    for pkg, root in package_dirs().items():
        for path in sorted(root.rglob("*.py")):
            parts = [pkg, *path.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _type_checking_only(node: ast.AST) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    """Every Import / ImportFrom node, at any depth, except the bodies of ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking_only(child):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules ``name`` imports: known modules resolved exactly (``from pkg import sub`` → ``pkg.sub``),
    others by their dotted name (``numpy``, ``glaze_lab.cases`` when it is not scanned)."""
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in _import_nodes(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
            continue
        if node.level:
            base = name.split(".")
            base = base[:len(base) - node.level + (1 if is_package else 0)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module
        for a in node.names:
            sub = f"{mod}.{a.name}"
            out.add(sub if sub in known else mod)
    out.discard(name)
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def top(module: str) -> str:
    return module.split(".")[0]


def layer_violation(src: str, dst: str) -> str | None:
    """Why an import from module ``src`` of module ``dst`` breaks the layers, or None."""
    a, b = top(src), top(dst)
    if a == b or not b.startswith("glaze_"):
        return None
    if a == CORE:
        return "the core imports no plugin and no tool"
    if a in PLUGINS and b == LAB:
        return "a plugin never imports glaze_lab (the lab hands its case types to the hooks)"
    if a in PLUGINS and b in PLUGINS:
        return "a plugin imports no other plugin (share through glaze_core: fields, facts, hooks)"
    if a == LAB and b in PLUGINS:
        return "the lab reaches plugins only through the registry"
    return None


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in g:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    import sys

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_scan_sees_every_package_and_function_level_imports():
    g = graph()
    assert {CORE, LAB, *PLUGINS} <= {top(m) for m in g} and len(PLUGINS) >= 5
    # an import inside a function is an edge: the registry imports pluggy at module level, the runner's
    # simulate() is imported by glaze_lab.cases inside timed_run
    assert "glaze_core.runner" in g["glaze_lab.cases"]
    assert "glaze_core.hookspecs" in g["glaze_core.plugins"]


@pytest.mark.parametrize("src,dst,why", [
    ("glaze_ice.lab", "glaze_lab.cases", "never imports glaze_lab"),
    ("glaze_surface.observer", "glaze_ice.common", "no other plugin"),
    ("glaze_core.cli", "glaze_surface", "no plugin and no tool"),
    ("glaze_core.cli", "glaze_lab.bench", "no plugin and no tool"),
    ("glaze_lab.bench", "glaze_flip.lab", "only through the registry"),
])
def test_the_layer_rule_refuses_each_kind_of_upward_or_sideways_import(src, dst, why):
    assert why in layer_violation(src, dst)
    assert layer_violation(src, "glaze_core.fields") is None or src.startswith(CORE)


def test_the_cycle_finder_finds_a_cycle_through_three_modules():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_runs_against_the_layers():
    bad = [f"{src} imports {dst}: {why}" for src, dsts in sorted(graph().items()) for dst in sorted(dsts)
           if (why := layer_violation(src, dst))]
    assert not bad, "\n".join(bad)


def test_no_import_cycle_even_through_imports_inside_functions():
    found = cycles(graph())
    assert not found, "import cycles: " + "; ".join(" ⇄ ".join(c) for c in found)
