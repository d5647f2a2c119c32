"""`cathsense demo`: bad arguments are one-line errors, exit 2, before anything starts."""

from __future__ import annotations

from pathlib import Path

import pytest

import cathsense.runtime.system as system_module
from cathsense.cli.main import main


@pytest.fixture(autouse=True)
def _nothing_may_start(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the demo started before its arguments were checked")

    monkeypatch.setattr(system_module, "build_sim_system", refuse)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--log", "/nodir/x.mcap"],
            "error: --log: /nodir/x.mcap: no such directory '/nodir'",
        ),
        (["--watchdog-ms", "-5"], "error: --watchdog-ms: must be finite and > 0 (got -5)"),
        (["--watchdog-ms", "nan"], "error: --watchdog-ms: must be finite and > 0 (got nan)"),
        (["--rate", "0"], "error: --rate: must be finite and > 0 (got 0)"),
    ],
    ids=["log-dir", "watchdog-negative", "watchdog-nan", "rate-zero"],
)
def test_demo_bad_arguments(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    args: list[str],
    message: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--headless", "--duration", "1", *args])
    out, err = capsys.readouterr()
    assert exc.value.code == 2
    assert out == ""
    assert err == message + "\n"
    assert list(tmp_path.iterdir()) == []  # no recording, no file of any kind
