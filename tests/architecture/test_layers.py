"""The package's architecture, checked from the source: layers, cycles, private names.

- The maths core (kinematics, statics, estimation, render, sim, robot) never imports
  devices, UI, I/O or the runtime.
- No import cycle among the modules (module-level imports; a function-level import is a
  deliberate late binding and does not count).
- No private name (a leading underscore) is imported across subpackages; shared numba
  kernels live in the private package ``cathsense._kernels`` under public names.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "src" / "cathsense"
CORE = ("kinematics", "statics", "estimation", "render", "sim", "robot", "util")
OUTER = ("devices", "ui", "io", "runtime", "cli", "study", "sweep", "reproduce", "viz")
STRICT_CYCLES = True  # function-level and TYPE_CHECKING imports count too
SHARED_PRIVATE = ("cathsense._kernels",)


def _module_name(path: Path) -> str:
    parts = ("cathsense", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts).removesuffix(".__init__")


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _imports(path: Path, top_level_only: bool) -> Iterator[tuple[str, list[str], int]]:
    """(imported module, names, line) for every cathsense import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    module = _module_name(path)
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    pkg = module if _is_package(path) else module.rsplit(".", 1)[0]
    for node in nodes:
        if isinstance(node, ast.If) and top_level_only:  # `if TYPE_CHECKING:` is not a cycle
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("cathsense"):
                    yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.rsplit(".", node.level - 1)[0] if node.level > 1 else pkg
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            if target.startswith("cathsense"):
                yield target, [a.name for a in node.names], node.lineno


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _subpackage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_core_imports_no_outer_layer() -> None:
    bad = []
    for name, path in _modules().items():
        if _subpackage(name) not in CORE:
            continue
        for target, _, line in _imports(path, top_level_only=False):
            if _subpackage(target) in OUTER:
                bad.append(f"{path.relative_to(PACKAGE)}:{line}: {name} imports {target}")
    assert not bad, "\n".join(bad)


def test_no_private_name_is_imported_across_subpackages() -> None:
    mods = _modules()
    bad = []
    for name, path in mods.items():
        for target, names, line in _imports(path, top_level_only=False):
            if any(target == s or target.startswith(s + ".") for s in SHARED_PRIVATE):
                continue
            if _subpackage(target) == _subpackage(name):
                continue
            private = [p for p in target.split(".")[1:] if p.startswith("_") and p != "__init__"]
            private += [n for n in names if n.startswith("_") and f"{target}.{n}" not in mods]
            private += [n for n in names if n.startswith("_") and f"{target}.{n}" in mods]
            if private:
                bad.append(f"{path.relative_to(PACKAGE)}:{line}: {target} {sorted(set(private))}")
    assert not bad, "\n".join(bad)


def test_there_is_no_import_cycle() -> None:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for target, names, _ in _imports(path, top_level_only=STRICT_CYCLES is False):
            for t in [target, *(f"{target}.{n}" for n in names)]:
                if t in mods and t != name:
                    graph[name].add(t)
    # a package's __init__ importing its own modules is no cycle of ideas: drop those edges
    for name in mods:
        if _is_package(mods[name]):
            graph[name] = {t for t in graph[name] if not t.startswith(name + ".")}
    cycles: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append([*stack[stack.index(t) :], t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "\n".join(" → ".join(c) for c in cycles)
