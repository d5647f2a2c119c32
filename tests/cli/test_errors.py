"""One error base: every exception class in the package derives from CathsenseError, and the
CLI reports a CathsenseError on one line with exit 2 and anything else as a bug."""

from __future__ import annotations

import ast
import builtins
import importlib
from pathlib import Path

import pytest

import cathsense
from cathsense.cli import kin_cmd
from cathsense.cli.main import main
from cathsense.errors import CathsenseError
from cathsense.robot.loader import RobotFileError

PACKAGE = Path(cathsense.__file__).parent
BUILTIN_EXCEPTIONS = {
    name
    for name in dir(builtins)
    if isinstance(getattr(builtins, name), type)
    and issubclass(getattr(builtins, name), BaseException)
}


def _base_name(node: ast.expr) -> str:
    if isinstance(node, ast.Subscript):  # Generic[...] and the like
        return _base_name(node.value)
    if isinstance(node, ast.Attribute):
        return node.attr
    return node.id if isinstance(node, ast.Name) else ""


def _exception_classes() -> list[tuple[str, str]]:
    """(module, class) of every class in the package that derives from an exception.

    Read from the source (no import of every module, some need extras): a class is an
    exception if a base is a builtin exception or a class found to be one, to a fixed point.
    """
    classes: list[tuple[str, str, set[str], bool]] = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = ".".join(("cathsense", *path.relative_to(PACKAGE).with_suffix("").parts))
        module = module.removesuffix(".__init__")
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                bases = {_base_name(b) for b in node.bases}
                classes.append((module, node.name, bases, id(node) in top))
    known = set(BUILTIN_EXCEPTIONS)
    while True:
        found = {name for _, name, bases, _ in classes if bases & known} - known
        if not found:
            break
        known |= found
    out = []
    for module, name, bases, at_top in classes:
        if bases & known:
            assert at_top, f"{module}.{name}: define exception classes at module level"
            out.append((module, name))
    return out


def test_every_exception_class_derives_from_cathsense_error() -> None:
    found = _exception_classes()
    assert len(found) >= 25, found  # the census of issue 19, so the scan cannot find nothing
    for module, name in found:
        cls = getattr(importlib.import_module(module), name)
        if not issubclass(cls, Exception):
            continue  # a signal as KeyboardInterrupt (cli.signals.Terminated) is no error
        assert issubclass(cls, CathsenseError), f"{module}.{name} does not derive from it"


def test_the_builtin_bases_callers_catch_are_kept() -> None:
    from cathsense.devices.registry import MissingExtraError
    from cathsense.estimation.logcsv import LogFormatError
    from cathsense.io.recording import RecordingError
    from cathsense.sim.results import ConvergenceError

    assert issubclass(LogFormatError, ValueError) and issubclass(ConvergenceError, ValueError)
    assert issubclass(RecordingError, RuntimeError)
    assert issubclass(MissingExtraError, ImportError)
    err = MissingExtraError("pip install cathsense[can]")
    assert str(err) == "pip install cathsense[can]"


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return int(exc.value.code or 0), capsys.readouterr().err


def test_cli_cathsense_error_is_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def bad_robot(name: str) -> None:
        raise RobotFileError("robot.toml:7: units[2].length_mm: must be > 0 (got -1.0)")

    monkeypatch.setattr(kin_cmd, "get_robot", bad_robot)
    code, err = _run(capsys, "fk", "--q", "0,0;0,0;0,0")
    assert code == 2
    assert err == "error: robot.toml:7: units[2].length_mm: must be > 0 (got -1.0)\n"


def test_cli_other_exceptions_are_reported_as_bugs(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(name: str) -> None:
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(kin_cmd, "get_robot", broken)
    monkeypatch.delenv("CATHSENSE_DEBUG", raising=False)
    code, err = _run(capsys, "fk", "--q", "0,0;0,0;0,0")
    assert code == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("error: ValueError: operands could not be broadcast together")
    assert "a bug in cathsense" in err and "CATHSENSE_DEBUG=1" in err
    monkeypatch.setenv("CATHSENSE_DEBUG", "1")
    with pytest.raises(ValueError, match="broadcast"):
        main(["fk", "--q", "0,0;0,0;0,0"])
