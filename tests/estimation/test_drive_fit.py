"""Drive identification from a free sweep of the sim plant: recovery, refusals, file, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cathsense.cli.main import main
from cathsense.devices.robot.sim import MotorModel
from cathsense.estimation.calibration import CalibrationError, fit_calibration, load_calibration
from cathsense.estimation.drive_fit import DriveFitError, fit_drive
from cathsense.estimation.logcsv import input_columns
from cathsense.kinematics import joints_from_motor_angles
from tests.estimation.test_drive import R1, _fast_sweep

J, B, C = 3e-6, 2e-4, 8e-4
TRUE = MotorModel(inertia_kg_m2=J, damping_Nm_s=B, coulomb_Nm=C)


def _q(log: dict[str, np.ndarray]) -> np.ndarray:
    """The plant's joint variables: the motor angles less the cables' stretch under their
    tensions (the kinematic plant stretches its cables). The loop logs them so, read
    through the drive model; read with the raw torques instead, the stretch would carry
    J·θ̈ + b·θ̇ into q and bias the fit."""
    return np.asarray(joints_from_motor_angles(R1, log["th"], log["T_at"]))


@pytest.fixture(scope="module")
def sweep() -> dict[str, np.ndarray]:
    return _fast_sweep(R1, TRUE, 3.0, seed=2)


@pytest.mark.parametrize("pool", ["all", "unit"])
def test_recovers_the_drive_of_the_sim_plant(sweep, pool):
    fit = fit_drive(R1, sweep["t"], sweep["th"], sweep["tau"], _q(sweep), pool=pool)
    # The reading's ‰ quantum (1e-3 N·m, 0.2 N of tension) is not dithered by its noise
    # (2e-4 N·m): its error is a function of the signal and biases the fit, by 10–30 % on
    # J and b for this sweep (exact without it: the next test).
    assert np.all(np.abs(fit.inertia_kg_m2 / J - 1) < 0.3)
    assert np.all(np.abs(fit.viscous_Nm_s_per_rad / B - 1) < 0.35)
    assert np.all(np.abs(fit.coulomb_Nm / C - 1) < 0.1)
    assert np.all(fit.cond < 100) and np.all(fit.windows > 100)


def test_recovers_the_drive_exactly_from_clean_readings():
    clean = MotorModel(inertia_kg_m2=J, damping_Nm_s=B, coulomb_Nm=C, torque_noise_Nm=0.0,
                       torque_quantum_Nm=0.0)  # fmt: skip
    log = _fast_sweep(R1, clean, 1.5, seed=2)
    fit = fit_drive(R1, log["t"], log["th"], log["tau"], _q(log), pool="motor")
    # per motor from 1.5 s; what is left: the velocity at a window's ends from differences
    np.testing.assert_allclose(fit.inertia_kg_m2, J, rtol=0.1)
    np.testing.assert_allclose(fit.viscous_Nm_s_per_rad, B, rtol=0.1)
    np.testing.assert_allclose(fit.coulomb_Nm, C, rtol=0.03)
    np.testing.assert_allclose(fit.offset_Nm, 0.0, atol=1e-5)  # 2 mN of tension


def test_refuses_a_sweep_that_cannot_excite_the_drive(sweep):
    t, th, tau, q = sweep["t"], sweep["th"], sweep["tau"], _q(sweep)
    # at rest: no window in motion
    n = t.size
    rest = np.broadcast_to(th[:1], th.shape)
    with pytest.raises(DriveFitError, match=r"windows .* in motion"):
        fit_drive(R1, t, rest, tau, np.broadcast_to(q[:1], q.shape))
    # one speed, one direction: acceleration, direction and offset are not separable
    ramp = th[:1] + 0.5 * (t - t[0])[:, None, None]
    with pytest.raises(DriveFitError, match="nearly dependent"):
        fit_drive(R1, t, ramp, tau, q)
    # slow and short: J cannot be told from noise
    k = n // 6
    slow = th[:1] + 0.05 * (th[:k] - th[:1])
    with pytest.raises(DriveFitError, match=r"enough|in motion"):
        fit_drive(R1, t[:k], slow, tau[:k], q[:k])
    with pytest.raises(DriveFitError, match="increase"):
        fit_drive(R1, t[::-1], th, tau, q)


def test_calibration_file_carries_the_drive(sweep, tmp_path):
    T = R1.actuation.tension_from_torque(sweep["tau"])
    cal = fit_calibration(
        R1, _q(sweep), T, drive_log=(sweep["t"], sweep["th"], sweep["tau"]), drive_pool="all"
    )
    assert cal.drive is not None
    path = tmp_path / "cal.json"
    cal.save(path)
    back = load_calibration(path)
    assert back.drive is not None
    p, q = cal.drive_params(), back.drive_params()
    assert p is not None and q is not None
    np.testing.assert_array_equal(p.inertia_kg_m2, q.inertia_kg_m2)
    np.testing.assert_array_equal(p.coulomb_std, q.coulomb_std)
    data = json.loads(path.read_text())
    data["drive"]["coulomb_Nm"] = [[1.0, "x", 2.0]]
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="drive: coulomb_Nm"):
        load_calibration(path)


def _write_log(path: Path, log: dict[str, np.ndarray]) -> None:
    """The log contract with the joint variables (as a lab reads them, :func:`_q`) and the
    motor angles and torques."""
    cols = input_columns(1, joints=True, tensions=False)
    cols += [f"motor_angle_u1_c{j}_rad" for j in (1, 2, 3)]
    rows = [",".join(cols)]
    q = _q(log)
    for k in range(log["t"].size):
        vals = [log["t"][k], *q[k].ravel(), *log["tau"][k].ravel(), *log["th"][k].ravel()]
        rows.append(",".join(repr(float(v)) for v in vals))
    path.write_text("\n".join(rows) + "\n")


def test_calibrate_cli_identifies_the_drive_or_refuses(sweep, tmp_path, capsys):
    log = tmp_path / "free.csv"
    _write_log(log, sweep)
    out = tmp_path / "cal.json"
    main(["calibrate", "--robot", "article-1unit", "--in", str(log), "--out", str(out),
          "--no-stiffness", "--drive"])  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    assert abs(report["drive"]["coulomb_Nm"][0][0] / C - 1) < 0.1
    assert load_calibration(out).drive is not None
    # a sweep held at rest cannot show the drive: exit 2, one line naming the file
    still = {k: v.copy() for k, v in sweep.items()}
    still["th"][:] = still["th"][0]
    _write_log(log, still)
    with pytest.raises(SystemExit) as info:
        main(["calibrate", "--robot", "article-1unit", "--in", str(log), "--out", str(out),
              "--no-stiffness", "--drive"])  # fmt: skip
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert str(log) in err and "drive" in err
