"""The package's architecture, checked from the source: layers, cycles, private names.

- The maths core (kinematics, statics, estimation, render, sim, robot) never imports
  devices, UI, I/O or the runtime.
- No import cycle among the modules (module-level imports; a function-level import is a
  deliberate late binding and does not count).
- No private name (a leading underscore) is imported across subpackages; shared numba
  kernels live in the private package ``cathsense._kernels`` under public names.
- No private name is imported from another module at all, even inside one subpackage: what
  two modules share gets a public name (in a private module such as
  ``reproduce._common`` if it is the package's business only). Private *modules* of one's
  own subpackage (``estimation._rod_kernels``) are fine; their names inside are public.
- No module is longer than ``MAX_LINES`` except those listed in ``LONG_MODULES``, each
  with its reason.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "src" / "cathsense"
CORE = ("kinematics", "statics", "estimation", "render", "sim", "robot", "util")
OUTER = ("devices", "ui", "io", "runtime", "cli", "study", "sweep", "reproduce", "viz")
STRICT_CYCLES = True  # function-level and TYPE_CHECKING imports count too
SHARED_PRIVATE = ("cathsense._kernels",)

# Private names another module may import, as "importing.module: target.module._name" with
# the reason in a comment. Empty: nothing needs it (check_h and check_r took their helpers
# from reproduce.checks until those became reproduce._common's public names).
PRIVATE_NAME_IMPORTS: frozenset[str] = frozenset()

MAX_LINES = 520  # "modules stay under about 500 lines", with a margin for a docstring
# Modules allowed to be longer, and why (path relative to src/cathsense). Empty: every
# module is within the limit.
LONG_MODULES: dict[str, str] = {}


def _module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = ("cathsense", *path.relative_to(root).with_suffix("").parts)
    return ".".join(parts).removesuffix(".__init__")


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _imports(
    path: Path, top_level_only: bool, root: Path = PACKAGE
) -> Iterator[tuple[str, list[str], int]]:
    """(imported module, names, line) for every cathsense import in ``path``."""
    tree = _tree(path)
    module = _module_name(path, root)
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


def _module_aliases(path: Path, mods: dict[str, Path], root: Path) -> dict[str, str]:
    """Local name → cathsense module, for every module imported as a name in ``path``."""
    out = {}
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in mods and a.asname:
                    out[a.asname] = a.name
    for target, names, _ in _imports(path, top_level_only=False, root=root):
        for n in names:
            if f"{target}.{n}" in mods:
                out[n] = f"{target}.{n}"
    return out


def _private_name_uses(
    path: Path, mods: dict[str, Path], root: Path = PACKAGE
) -> Iterator[tuple[int, str]]:
    """(line, "target._name") for every private name ``path`` takes from another module:
    ``from target import _name`` and ``module._name`` on an imported module."""
    name = _module_name(path, root)
    for target, names, line in _imports(path, top_level_only=False, root=root):
        for n in names:
            if n.startswith("_") and f"{target}.{n}" not in mods and target != name:
                yield line, f"{target}.{n}"
    aliases = _module_aliases(path, mods, root)
    for node in ast.walk(_tree(path)):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            yield node.lineno, f"{aliases[node.value.id]}.{node.attr}"


def test_no_private_name_is_imported_from_another_module() -> None:
    mods = _modules()
    bad = []
    for name, path in mods.items():
        for line, used in _private_name_uses(path, mods):
            if f"{name}: {used}" not in PRIVATE_NAME_IMPORTS:
                bad.append(f"{path.relative_to(PACKAGE)}:{line}: {name} uses {used}")
    assert not bad, "\n".join(bad)


def test_the_private_name_check_sees_the_ways_in(tmp_path: Path) -> None:
    """The check above finds ``from m import _x`` and ``m._x``; not ``from pkg import _mod``."""
    pkg = tmp_path / "cathsense"
    (pkg / "reproduce").mkdir(parents=True)
    for f in ("__init__.py", "reproduce/__init__.py", "reproduce/_common.py"):
        (pkg / f).write_text("")
    (pkg / "reproduce/checks.py").write_text("def _noop() -> None: ...\n")
    (pkg / "reproduce/a.py").write_text(
        "from cathsense.reproduce.checks import _noop\n"
        "from cathsense.reproduce import checks\n"
        "from cathsense.reproduce import _common\n"
        "checks._noop()\n"
    )
    mods = {_module_name(p, pkg): p for p in sorted(pkg.rglob("*.py"))}
    uses = sorted(_private_name_uses(pkg / "reproduce/a.py", mods, pkg))
    assert uses == [
        (1, "cathsense.reproduce.checks._noop"),
        (4, "cathsense.reproduce.checks._noop"),
    ]


def test_no_module_is_over_the_line_limit() -> None:
    long = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_LINES:
            long[path.relative_to(PACKAGE).as_posix()] = n
    unlisted = {p: n for p, n in long.items() if p not in LONG_MODULES}
    assert not unlisted, f"over {MAX_LINES} lines (split it, or list it with a reason): {unlisted}"
    missing = [p for p in LONG_MODULES if not (PACKAGE / p).is_file()]
    assert not missing, f"LONG_MODULES lists modules that do not exist: {missing}"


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
