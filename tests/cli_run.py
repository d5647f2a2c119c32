"""The CLI run in the test's own process, as a process would give it back."""

from __future__ import annotations

import contextlib
import io
import subprocess


def run_in_process(*args: str) -> subprocess.CompletedProcess[str]:
    """``cathsense ARGS`` through its entry point (cathsense.cli.main.main) in this
    process: exit code, stdout and stderr as a process gives them, without an interpreter
    start and the imports per call (the suite's time; each test file keeps one real
    process run)."""
    from cathsense.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())
