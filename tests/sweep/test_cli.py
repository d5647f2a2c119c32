"""`cathsense sweep`: the three-line file runs; bad input exits 2 with one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from cathsense.cli.main import main
from tests.sweep.conftest import MINIMAL


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def test_minimal_file_runs_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "min.toml"
    f.write_text(MINIMAL.replace("cases = 12", "cases = 6"))
    code, out, err = _run(
        ["sweep", str(f), "--jobs", "1", "--out", str(tmp_path / "o"), "--no-progress"], capsys
    )
    assert code == 0, err
    assert "6 computed" in out and (tmp_path / "o" / "report.md").exists()
    md = (tmp_path / "o" / "report.md").read_text()
    assert "reference hold: **cables**" in md and "observation model: **rod**" in md
    code, out, _ = _run(
        ["sweep", str(f), "--jobs", "1", "--out", str(tmp_path / "o"), "--no-progress"], capsys
    )
    assert code == 0 and "nothing to compute" in out


@pytest.mark.parametrize(
    ("args", "text", "needle"),
    [
        (["--jobs", "0"], MINIMAL, "--jobs"),
        (["--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"], MINIMAL, "one, not both"),
        ([], MINIMAL + "[contact]\nunit = 9\n", "f.toml:5: contact.unit"),
        ([], None, "cannot read"),
    ],
    ids=["jobs-zero", "jobs-and-scheduler", "bad-file", "missing-file"],
)
def test_bad_input_is_one_line(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    text: str | None,
    needle: str,
) -> None:
    f = tmp_path / "f.toml"
    if text is not None:
        f.write_text(text)
    code, _, err = _run(["sweep", str(f), "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2
    assert err.count("\n") == 1 and needle in err, err
