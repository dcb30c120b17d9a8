"""No plugin kernel takes more than 20 arguments.

A kernel with 30 loose arguments is read and launched by position, and one swapped pair of floats compiles
and runs. Constants go into a ``wp.struct`` built once at setup, and arrays read together into a struct of
arrays (``glaze_ice.emit.EmitConstants``, ``glaze_flip.advect.FlipFaces``). The test imports every module of
every plugin package and counts the arguments Warp sees (``kernel.adj.args``) of every ``wp.Kernel`` the module
defines; kernels built inside a function (a factory) are counted from the syntax tree, which also checks that
the import found every kernel written.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import warp as wp

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "plugins"
MAX_ARGS = 20


def plugin_packages() -> list[str]:
    return sorted(p.name for p in PLUGINS.iterdir() if (p / "__init__.py").is_file())


def plugin_modules() -> list[str]:
    names = []
    for pkg in plugin_packages():
        names.append(pkg)
        names += [m.name for m in pkgutil.walk_packages([str(PLUGINS / pkg)], pkg + ".")]
    return names


def kernels_of(module) -> list[tuple[str, wp.Kernel]]:
    """The ``wp.Kernel`` objects a module defines at its top level or in its classes."""
    found = []
    for name, value in vars(module).items():
        if isinstance(value, wp.Kernel) and value.func.__module__ == module.__name__:
            found.append((name, value))
        elif isinstance(value, type) and value.__module__ == module.__name__:
            found += [(f"{name}.{k}", v) for k, v in vars(value).items() if isinstance(v, wp.Kernel)]
    return found


def too_long(kernels) -> list[str]:
    return [f"{name}: {len(k.adj.args)} arguments" for name, k in kernels if len(k.adj.args) > MAX_ARGS]


def _is_kernel_decorator(node: ast.AST) -> bool:
    target = node.func if isinstance(node, ast.Call) else node
    return isinstance(target, ast.Attribute) and target.attr == "kernel" or \
        isinstance(target, ast.Name) and target.id == "kernel"


def kernel_defs(source: str, filename: str) -> list[tuple[str, int, bool]]:
    """(name, argument count, defined inside a function) of every ``@wp.kernel`` of ``source``."""
    tree = ast.parse(source, filename)
    nested = {id(node) for outer in ast.walk(tree) if isinstance(outer, (ast.FunctionDef, ast.AsyncFunctionDef))
              for node in ast.walk(outer) if node is not outer}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and any(_is_kernel_decorator(d) for d in node.decorator_list):
            a = node.args
            found.append((f"{filename}:{node.lineno} {node.name}", len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs),
                          id(node) in nested))
    return found


def test_every_plugin_kernel_takes_at_most_20_arguments():
    imported, long = 0, []
    for name in plugin_modules():
        kernels = kernels_of(importlib.import_module(name))
        imported += len(kernels)
        long += [f"{name}.{hit}" for hit in too_long(kernels)]
    written = [k for path in sorted(PLUGINS.rglob("*.py"))
               for k in kernel_defs(path.read_text(encoding="utf-8"), path.relative_to(ROOT).as_posix())]
    nested = [(name, n) for name, n, inside in written if inside]
    assert imported + len(nested) == len(written) > 50, \
        f"{imported} kernels imported + {len(nested)} built in functions ≠ {len(written)} written: the walk missed some"
    long += [f"{name}: {n} arguments" for name, n in nested if n > MAX_ARGS]
    assert not long, f"plugin kernels with more than {MAX_ARGS} arguments (use a constants wp.struct):\n" + \
        "\n".join(long)


def test_a_planted_long_kernel_fails(tmp_path, monkeypatch):
    """The count itself: a kernel of 21 arguments is reported, one of 20 is not, top level and nested."""
    args = ", ".join(f"a{i}: float" for i in range(21))
    ok = ", ".join(f"b{i}: float" for i in range(20))
    (tmp_path / "planted_kernels.py").write_text(
        f"import warp as wp\n\n\n@wp.kernel\ndef long_one({args}):\n    pass\n\n\n"
        f"@wp.kernel\ndef short_one({ok}):\n    pass\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("planted_kernels")
    assert too_long(kernels_of(module)) == ["long_one: 21 arguments"]
    factory = f"import warp as wp\n\ndef make():\n    @wp.kernel\n    def built({args}):\n        pass\n    return built\n"
    assert kernel_defs(factory, "f.py") == [("f.py:5 built", 21, True)]
