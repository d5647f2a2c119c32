"""The runtime loop: scripted disengagement, log round trip, safety paths."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.cli.main import main
from cathsense.devices.master.base import MasterDevice, MasterInput
from cathsense.io.recording import LogReader
from cathsense.kinematics import joints_from_motor_angles
from cathsense.render import ALL_OFF, MOTOR_NAMES
from cathsense.runtime.loop import LoopConfig, SafetyConfig
from cathsense.runtime.system import build_sim_system

SCRIPT = """# in contact, then back unit 3 off
t_s,mode,unit,alpha_deg,beta_deg,clutch,estop
0.0,joint,3,90,30,1,0
0.6,joint,3,90,30,1,0
2.6,joint,3,225,45,1,0
4.4,joint,3,225,45,1,0
"""


def _script(tmp_path: Path, text: str = SCRIPT) -> Path:
    p = tmp_path / "run.csv"
    p.write_text(text)
    return p


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    try:
        main(list(args))
    except SystemExit as exc:
        assert not exc.code, capsys.readouterr().err
    return capsys.readouterr().out


@pytest.fixture(scope="module")
def disengage_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One scripted run on a virtual clock, recorded; with ground truth sampled during it."""
    tmp = tmp_path_factory.mktemp("run")
    log = tmp / "run.mcap"
    s = build_sim_system(
        scene="disengage", master="script", script=_script(tmp), realtime=False, record=log
    )
    truth: list[tuple[float, Any]] = []
    units: list[int] = []
    glove: list[tuple[float, ...]] = []
    try:
        for _ in range(44):
            s.runtime.run_for(0.1)
            truth.append((s.runtime.clock(), s.backend.plant.view()))
            units.append(s.runtime.snapshot().estimate.contact_unit)
            glove.append(s.runtime.snapshot().glove.amplitude)
        summary = s.runtime.summary()
    finally:
        s.close()
    return {
        "log": log,
        "truth": truth,
        "units": units,
        "glove": glove,
        "summary": summary,
        "dir": tmp,
        "robot": s.robot,
    }


FADE_N = 0.05


def test_contact_detected_on_the_right_unit(disengage_run: dict[str, Any]) -> None:
    truth, units = disengage_run["truth"], disengage_run["units"]
    in_contact = [list(v.contact_units) for _, v in truth]
    # at the start the plant (ground truth) presses unit 3, and the estimator says unit 3
    assert in_contact[2] == [3] and units[2] == 3
    # never another unit while the contact is above the cables' noise floor: below
    # FADE_N (about 1 N·mm about o_2 here, under the glove's threshold) a contact near the
    # base of unit 3 reads σ/2 of its torque on unit 3, which the noise hides, while units
    # 1…2 still carry all of it (PHYSICS.md §4b): the most distal significant unit is then
    # unit 2 for a few ticks on the way out
    for u, (_, v) in zip(units, truth, strict=True):
        f = np.linalg.norm(v.contact_forces_N, axis=1).max() if len(v.contact_forces_N) else 0
        assert u in (0, 3) or f < FADE_N, (u, f)
    # after backing off the plant is free and the estimate released
    assert in_contact[-1] == [] and units[-1] == 0


def test_contact_rendered_on_the_right_motors(disengage_run: dict[str, Any]) -> None:
    _, view = disengage_run["truth"][2]
    robot = disengage_run["robot"]
    from cathsense.kinematics import forward

    frames = forward(robot, view.q)
    # true torque about o_2 of the contact force on unit 3, frame {0}
    torque = np.cross(view.contact_points_m[0] - frames[2, :3, 3], view.contact_forces_N[0])
    axis = int(np.argmax(np.abs(torque)))
    expected = MOTOR_NAMES[2 * axis + (0 if torque[axis] > 0 else 1)]
    amps = np.array(disengage_run["glove"][1:5])  # in contact, after the unit cue
    on = {MOTOR_NAMES[c] for c in range(6) if amps[:, c].max() > 0}
    assert expected in on
    opposite = MOTOR_NAMES[2 * axis + (1 if torque[axis] > 0 else 0)]
    assert opposite not in on
    assert np.all(np.array(disengage_run["glove"][-1]) == 0)  # released: glove off


def test_log_round_trips_through_export_and_estimate(
    disengage_run: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    log, d = disengage_run["log"], disengage_run["dir"]
    reader = LogReader(log)
    assert reader.truncated is None
    recorded = [m for _, _, m in reader.messages(["/estimate"])]
    _cli(capsys, "log", "export", str(log), "--csv", str(d / "csv"))
    out = d / "est.csv"
    _cli(
        capsys,
        "estimate",
        "--in",
        str(d / "csv" / "estimator_input.csv"),
        "--out",
        str(out),
        "--drive-model",
        "--tension-noise-n",
        str(LoopConfig().tension_noise_N),
    )
    rows = list(csv.DictReader(out.open()))
    # every tick is re-estimated; the log holds the estimate at <= 100 Hz and at every
    # change of the contacted unit (RUNTIME_RATES_Hz): compare at the recorded ticks
    assert len(rows) > 2000 and len(recorded) > 20
    rows = [rows[m["motor_sample"]] for m in recorded]
    # The loop tracks the rod model (a step per tick), `cathsense estimate` converges it
    # per sample, and the loop's χ² used the drive model's per-sample std, which the log
    # does not carry: the two agree within the tracking bound of issue 15 (1 % of |τ| or
    # 0.3 N·mm), and on the unit except where a fading contact sits at the noise floor.
    units_rec = np.array([m["contact_unit"] for m in recorded])
    units_est = np.array([int(r["contact_unit"]) for r in rows])
    assert np.mean(units_est == units_rec) >= 0.95, (units_est, units_rec)
    tq_rec = np.array([m["torque_base_Nm"] for m in recorded])
    tq_est = np.array([[float(r[f"torque_base_{a}_Nm"] or 0) for a in "xyz"] for r in rows])
    # after the first 20 ms of a contact (the tracker starts from the linear estimate)
    t_rec = np.array([m["t_s"] for m in recorded])
    onsets = t_rec[1:][(units_rec[1:] > 0) & (units_rec[:-1] != units_rec[1:])]
    settled = np.array([not np.any((t >= onsets) & (t < onsets + 0.02)) for t in t_rec])
    same = (units_est == units_rec) & (units_rec > 0) & settled
    assert same.sum() > 20
    err = np.linalg.norm(tq_est - tq_rec, axis=1)[same]
    bound = np.maximum(0.01 * np.linalg.norm(tq_rec, axis=1)[same], 0.3e-3)
    # (measured: all but one recorded tick within the bound; the one, 9× it, is a tick
    # while the robot backs off, where the tracker's single step lags the converged solve)
    assert np.mean(err <= bound) >= 0.97, float(np.mean(err <= bound))
    assert np.median(err / bound) <= 0.2


def test_headless_demo_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _cli(
        capsys,
        "demo",
        "--headless",
        "--virtual-time",
        "--script",
        str(_script(tmp_path)),
        "--log",
        str(tmp_path / "d.mcap"),
    )
    s = json.loads(out)
    ticks = {int(u): n for u, n in s["contact_ticks_per_unit"].items()}
    assert 3 in s["contacts_detected"]
    # the contact is on unit 3; at its release units 1…2 (which a force also loads) may
    # stay significant while the fading contact is below the noise floor on unit 3
    # (see test_contact_detected_on_the_right_unit): up to 5 % of the contact ticks
    assert ticks[3] >= 0.95 * sum(ticks.values())
    assert s["max_torque_Nmm_per_unit"]["3"] > 2.0
    assert s["loop"]["ticks"] == 4900
    assert Path(s["log"]).is_file()
    # the default plant (the Cosserat rod) solved every request: none kept a stale answer
    assert s["plant_solves"]["failures"] == 0, s["plant_solves"]
    assert s["plant_solves"]["answers"] > 100


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(-3, 3), min_size=9, max_size=9),
    st.lists(st.floats(0.5, 30), min_size=9, max_size=9),
)
def test_fast_joint_map_matches_kinematics(theta: list[float], tensions: list[float]) -> None:
    s = _RT
    from cathsense.devices.robot.base import MotorState

    T = np.array(tensions).reshape(3, 3)
    th = np.array(theta).reshape(3, 3)
    tau = s.robot.actuation.torque_from_tension(T)
    q, T2 = s.reader.read(MotorState(0.0, th, tau))
    np.testing.assert_allclose(T2, T, atol=1e-12)
    ref = joints_from_motor_angles(s.robot, th, T)
    uv = np.stack([q[:, 1] * np.cos(q[:, 0]), q[:, 1] * np.sin(q[:, 0])], -1)
    uv_ref = np.stack([ref[:, 1] * np.cos(ref[:, 0]), ref[:, 1] * np.sin(ref[:, 0])], -1)
    np.testing.assert_allclose(uv, uv_ref, atol=1e-12)


_SYS = build_sim_system(scene="free", plant="kinematic", master="web", realtime=False)
_RT = _SYS.runtime


# --- safety ---------------------------------------------------------------------------------


class StallingMaster(MasterDevice):
    """Holds still, then stalls (or raises) after ``after_s`` of loop time."""

    interface = "test"

    def __init__(
        self, inner: MasterDevice, after_s: float, mode: str, stall_s: float = 0.4
    ) -> None:
        self.inner, self.after_s, self.mode, self.stall_s = inner, after_s, mode, stall_s
        self.t0: float | None = None
        self.stalled_at: float | None = None

    def read(self) -> MasterInput:
        inp = self.inner.read()
        now = time.monotonic()
        self.t0 = now if self.t0 is None else self.t0
        if now - self.t0 > self.after_s and self.stalled_at is None:
            self.stalled_at = now
            if self.mode == "stall":
                time.sleep(self.stall_s)
            else:
                raise OSError("USB device disconnected")
        if self.mode == "raise" and self.stalled_at is not None:
            raise OSError("USB device disconnected")
        return inp


def _realtime_system(watchdog_s: float = 0.05) -> Any:
    cfg = LoopConfig(safety=SafetyConfig(watchdog_s=watchdog_s))
    return build_sim_system(scene="disengage", master="web", config=cfg, realtime=True)


def _assert_safe(s: Any, since: float, limit_s: float) -> None:
    rt = s.runtime
    assert rt.fault is not None
    assert rt.trip_wall_s - since <= limit_s
    assert s.glove.state == ALL_OFF
    assert s.glove.history[-1][1] == ALL_OFF
    assert s.backend.read().held


# Real-time tests keep margins that hold on a loaded 2-core machine (CI may be busy):
# a watchdog of 0.25 s against a 1 s stall, and trip times within a poll plus 0.15 s.
WATCHDOG_S = 0.25
SLACK_S = 0.15


def test_watchdog_trips_on_a_stalled_device() -> None:
    s = _realtime_system(WATCHDOG_S)
    try:
        m = StallingMaster(s.master, 0.3, "stall", stall_s=1.0)
        s.runtime.master = m
        s.runtime.run_for(1.6)
        assert m.stalled_at is not None
        assert s.runtime.fault is not None and s.runtime.fault.startswith("watchdog")
        assert "--watchdog-ms" in s.runtime.fault  # says what to do about it
        # glove off and robot held within the set time (+ poll period and scheduling slack)
        _assert_safe(s, m.stalled_at, WATCHDOG_S + SLACK_S)
        assert s.runtime.trip_wall_s - m.stalled_at >= WATCHDOG_S * 0.9
        theta = s.backend.read().position_rad
        s.runtime.run_for(0.2)
        np.testing.assert_allclose(s.backend.read().position_rad, theta, atol=1e-6)
    finally:
        s.close()


def test_master_loss_trips_at_once() -> None:
    # the watchdog is not under test: generous, so a loaded machine cannot pre-empt
    s = _realtime_system(2.0)
    try:
        m = StallingMaster(s.master, 0.2, "raise")
        s.runtime.master = m
        s.runtime.run_for(0.5)
        assert s.runtime.fault is not None and "master lost" in s.runtime.fault
        assert m.stalled_at is not None
        _assert_safe(s, m.stalled_at, SLACK_S)  # the same tick (plus scheduling slack)
    finally:
        s.close()


def test_glove_link_down_trips_after_the_watchdog_time() -> None:
    """On the virtual clock: the link-down timer runs on loop time."""
    cfg = LoopConfig(safety=SafetyConfig(watchdog_s=0.05))
    s = build_sim_system(scene="disengage", master="web", config=cfg, realtime=False)
    try:
        glove = s.glove
        real_send = glove.send
        down: dict[str, float] = {}

        def send(cmd: Any) -> bool:
            # the link is down for every command (all-off too, which would otherwise reset
            # the timer whenever the unit cue pulses off) until the loop has tripped; the
            # safe state's all-off then goes through so it can be checked
            t = s.runtime.clock()
            if t > 0.2 and s.runtime.fault is None:
                down.setdefault("t", t)
                return False
            return real_send(cmd)

        glove.send = send  # type: ignore[method-assign]
        s.runtime.run_for(0.6)
        assert s.runtime.fault is not None and "glove lost" in s.runtime.fault
        t_trip = s.runtime.trips[0][0]
        assert 0.05 <= t_trip - down["t"] <= 0.05 + 2e-3
        assert s.backend.read().held
        assert glove.state == ALL_OFF
    finally:
        s.close()


def test_estop_from_the_master_and_the_api(tmp_path: Path) -> None:
    text = SCRIPT.replace("0.6,joint,3,90,30,1,0", "0.6,joint,3,90,30,1,1")
    s = build_sim_system(
        scene="disengage", master="script", script=_script(tmp_path, text), realtime=False
    )
    try:
        s.runtime.run_for(1.0)
        assert s.runtime.fault == "e-stop (master)"
        t_trip = s.runtime.trips[0][0]
        assert 0.6 <= t_trip <= 0.6 + 2e-3  # the first tick that saw it
        assert s.glove.state == ALL_OFF and s.backend.read().held
        s.runtime.reset()
        s.runtime.run_for(0.01)
        assert s.runtime.fault == "e-stop (master)"  # still pressed on the master: trips again
    finally:
        s.close()
    s = build_sim_system(scene="disengage", master="web", realtime=False)
    try:
        s.runtime.run_for(0.3)
        s.runtime.estop("e-stop (test)")
        s.runtime.run_for(0.01)
        assert s.runtime.fault == "e-stop (test)"
        assert s.glove.state == ALL_OFF and s.backend.read().held
        s.runtime.reset()
        s.runtime.run_for(0.05)
        assert s.runtime.fault is None and not s.backend.read().held
    finally:
        s.close()


def test_joint_limit_and_motion_scaling() -> None:
    cfg = LoopConfig(safety=SafetyConfig(motion_scale=0.5, max_joint_speed_rad_s=10.0))
    s = build_sim_system(scene="free", plant="kinematic", master="web", config=cfg, realtime=False)
    try:
        ws = s.web_state
        assert ws is not None
        ws.set_joint_target(2, 0.0, 0.0)
        s.runtime.run_for(0.01)
        ws.set_joint_target(2, 0.0, 0.4)
        s.runtime.run_for(0.2)
        assert abs(s.runtime.q_target[2, 1] - 0.2) < 1e-9  # half the master's motion
        ws.set_joint_target(2, 0.0, 1.57)
        s.runtime.run_for(0.01)
        ws.set_joint_target(2, 0.0, 1.5707)
        s.runtime.run_for(0.01)
        assert s.runtime.q_target[2, 1] <= s.robot.beta_max[2] + 1e-12
    finally:
        s.close()


def test_bad_config_names_the_field() -> None:
    with pytest.raises(ValueError, match="rate_Hz"):
        LoopConfig(rate_Hz=float("nan"))
    with pytest.raises(ValueError, match="watchdog_s"):
        SafetyConfig(watchdog_s=0)
    with pytest.raises(ValueError, match="feedback"):
        LoopConfig(feedback="smell")  # type: ignore[arg-type]


def test_runtime_loads_a_calibration_file(tmp_path: Path) -> None:
    """`calibration_path` gives the loop's estimator the calibrated baseline (and friction)."""
    from cathsense.estimation.calibration import fit_calibration
    from cathsense.robot import load_robot
    from cathsense.statics import QuasiStaticModel

    robot = load_robot("article-3unit")
    rng = np.random.default_rng(4)
    q = np.stack([rng.uniform(-np.pi, np.pi, (60, 3)), rng.uniform(0.05, 1.2, (60, 3))], -1)
    T = np.stack([QuasiStaticModel(robot).tensions(qk) for qk in q])
    cal = fit_calibration(robot, q, T, q_from_motor_tension=False)
    path = tmp_path / "cal.json"
    cal.save(path)
    s = build_sim_system(
        scene="disengage",
        master="script",
        script=_script(tmp_path),
        realtime=False,
        config=LoopConfig(calibration_path=str(path)),
    )
    try:
        assert s.runtime.estimator.baseline == "calibrated"
        units = []
        for _ in range(10):
            s.runtime.run_for(0.1)
            units.append(s.runtime.snapshot().estimate.contact_unit)
        assert 3 in units
    finally:
        s.close()
