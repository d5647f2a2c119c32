"""The ``cathsense simulate`` contract: JSON keys, shapes, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cathsense.cli.main import main


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_simulate_joints_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "simulate", "--hold", "joints", "--q", "0,30;45,20;90,40",
                       "--deg", "--load", "unit=3,s=0.5,force=0,0.2,0", "--json")  # fmt: skip
    assert code == 0
    d = json.loads(out)
    assert d["converged"] is True and d["residual"] < 1e-9 and d["iterations"] >= 1
    assert np.array(d["tensions_N"]).shape == (3, 3)
    assert np.allclose(np.degrees(d["q"]), [[0, 30], [45, 20], [90, 40]], atol=1e-7)
    assert np.array(d["tip"]["rotation"]).shape == (3, 3) and len(d["tip"]["position_m"]) == 3
    assert np.array(d["backbone_m"]).shape[1] == 3
    (ld,) = d["loads"]
    assert np.array(ld["torque_about_unit_base_Nm"]).shape == (3, 3)
    assert len(ld["torque_local_Nm"]) == 3


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--hold", "joints", "--q", "0,100;0,0;0,0", "--deg"], "--q"),
        (["--hold", "tensions", "--tensions", "1,1,1;1,1,1"], "--tensions"),
        (["--hold", "tensions", "--tensions", "1,1,1;1,1,1;1,1,1", "--load", "unit=1,s=2"], "s is"),
        (["--hold", "motors"], "--motors"),
    ],
)
def test_simulate_bad_input_one_line(
    capsys: pytest.CaptureFixture[str], args: list[str], field: str
) -> None:
    code, _, err = run(capsys, "simulate", *args)
    assert code != 0 and field in err and len(err.strip().splitlines()) == 1
