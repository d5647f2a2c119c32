"""Human trials through the runtime, headless: a scripted master stands in for the subject
and "end" is given programmatically (no browser, except in the optional last test)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cathsense.cli.main import main
from cathsense.io.recording import LogReader
from cathsense.kinematics import arc_points
from cathsense.robot import load_robot
from cathsense.runtime.scene import penetration
from cathsense.study.definition import parse_study
from cathsense.study.human import (
    EndSignal,
    RuntimeTrials,
    TerminalEndKey,
    TrialAbortedError,
    TrialMonitor,
    runtime_scene,
)
from cathsense.study.runner import ChecklistRefusedError, TrialContext, stage_plan
from cathsense.study.store import check_trial_log, read_records
from tests.study.conftest import small_text
from tests.tolerances import SOLVER

ROBOT = load_robot("article-3unit")
# unit 3 starts at (α, β) = (90°, 30°) against the sphere; turning α to 40° frees it
DISENGAGE = (
    "t_s,mode,unit,alpha_deg,beta_deg\n0,joint,3,90,30\n0.5,joint,3,90,30\n3,joint,3,40,30\n"
)
HOLD = "t_s,mode,unit,alpha_deg,beta_deg\n0,joint,3,90,30\n5,joint,3,90,30\n"
# a deeper contact in a larger sphere: the glove is on for a good part of a held trial
DEEP = small_text().replace("depth_mm = 4.0", "depth_mm = 8.0\nobstacle_radius_mm = 15.0")


class Exp:
    name = "test"

    def __init__(self, confirm: bool = True) -> None:
        self.answer = confirm
        self.asked: list[str] = []

    def info(self, message: str) -> None:
        pass

    def confirm(self, message: str) -> bool:
        self.asked.append(message)
        return self.answer

    def tlx(self, subject: str, condition: str) -> dict[str, float] | None:
        return None


def _study(text: str, tmp_path: Path) -> Any:
    return parse_study(text, str(tmp_path / "s.toml"), lambda _: 3)


def _ctx(st: Any, cond: str, path: Path) -> TrialContext:
    return TrialContext("S01", 1, cond, stage_plan(st, "S01", cond)[0], 1, 11, path)


def _trials(script: Path, **kw: Any) -> RuntimeTrials:
    opts: dict[str, Any] = dict(
        master="script", script=script, realtime=False, view=False, terminal_end=False
    )
    opts.update(kw)
    return RuntimeTrials(rate_Hz=500.0, **opts)


def test_runtime_scene_places_the_sphere_at_the_study_depth(tmp_path: Path) -> None:
    st = _study(DEEP, tmp_path)
    sc = st.scenes[0]
    rs = runtime_scene(sc, ROBOT)
    np.testing.assert_allclose(rs.start_q, np.radians(sc.q_deg), atol=SOLVER)
    assert rs.selected_unit == sc.contact_unit - 1
    (ob,) = rs.obstacles
    assert math.isclose(ob.shape.radius, sc.obstacle_radius_mm * 1e-3, rel_tol=SOLVER)
    assert math.isclose(ob.point_stiffness_N_m, sc.stiffness_N_per_mm * 1e3, rel_tol=SOLVER)
    p = arc_points(ROBOT, rs.start_q, sc.contact_unit - 1, [sc.contact_sigma])[0, :3, 3]
    r_rod = 0.5 * max(u.backbone_diameter for u in ROBOT.units)
    depth, _ = penetration(ob, p[None], r_rod)
    assert math.isclose(depth[0], sc.depth_mm * 1e-3, abs_tol=SOLVER)


def test_each_condition_routes_its_feedback_and_the_end_is_recorded(tmp_path: Path) -> None:
    st = _study(DEEP, tmp_path)
    script = tmp_path / "hold.csv"
    script.write_text(HOLD)

    def press_at_1s(m: TrialMonitor) -> None:
        if m.t_s >= 1.0:
            m.end.press("test")

    runner = _trials(script, on_tick=press_at_1s)
    for cond in ("vibrotactile", "torque"):
        path = tmp_path / f"{cond}.mcap"
        rec = runner.run(st, ROBOT, _ctx(st, cond, path))
        assert rec["ended_by"] == "end" and rec["end_source"] == "test"
        assert math.isclose(rec["completion_time_s"], 1.0, abs_tol=2.5 / 500.0)
        assert rec["free_at_end"] is False  # ended while still pressed into the tissue
        assert rec["max_torque_truth_Nmm"] >= rec["initial_torque_truth_Nmm"] > 0
        assert rec["max_torque_est_Nmm"] > 0 and rec["feedback_on_fraction"] > 0.1
        log = LogReader(path)
        assert log.truncated is None
        counts = {t: c.message_count for t, c in log.channels.items()}
        for topic in ("/master/input", "/robot/setpoint", "/robot/motor_state", "/estimate"):
            assert counts[topic] > 0, topic
        assert counts["/robot/tensions"] == rec["steps"]
        assert counts["/truth"] == rec["plant_answers"] > 0
        glove = [max(m["amplitude"]) for _, _, m in log.messages(["/glove/command"])]
        torque = [np.linalg.norm(m["torque_Nm"]) for _, _, m in log.messages(["/master/feedback"])]
        if cond == "vibrotactile":
            assert max(glove) > 0 and not any(torque)
        else:
            assert max(glove) == 0 and max(torque) > 0
        truth = [m for _, _, m in log.messages(["/truth"])]
        assert max(m["max_torque_Nm"] for m in truth) * 1e3 == rec["max_torque_truth_Nmm"]
        assert all(m["in_contact"] for m in truth)
        events = [m["event"] for _, _, m in log.messages(["/trial/event"])]
        assert events == ["start", "end"]
        assert {"robot.json", "scene.json", "trial.json"} <= set(log.attachments)


def test_a_safety_trip_aborts_the_trial_and_keeps_the_log(tmp_path: Path) -> None:
    st = _study(small_text(), tmp_path)
    script = tmp_path / "hold.csv"
    script.write_text(HOLD)

    def estop(m: TrialMonitor) -> None:
        if m.t_s >= 0.2:
            m.system.runtime.estop("e-stop (test)")

    path = tmp_path / "t.mcap"
    with pytest.raises(TrialAbortedError, match=r"e-stop \(test\)"):
        _trials(script, on_tick=estop).run(st, ROBOT, _ctx(st, "torque", path))
    events = [m for _, _, m in LogReader(path).messages(["/trial/event"])]
    assert events[-1]["event"] == "fault" and events[-1]["fault"] == "e-stop (test)"


def test_torque_condition_without_a_torque_master_needs_confirmation(tmp_path: Path) -> None:
    st = _study(small_text(), tmp_path)
    script = tmp_path / "hold.csv"
    script.write_text(HOLD)
    runner = _trials(script)
    with pytest.raises(ChecklistRefusedError, match="does not render torque"):
        runner.stage_checks(st, "torque", Exp(confirm=False))
    assert runner.stage_checks(st, "torque", Exp()) == {"master": "script", "torque_on_hand": False}
    exp = Exp(confirm=False)
    assert runner.stage_checks(st, "vibrotactile", exp) == {"master": "script"}
    assert exp.asked == []


def test_enter_on_the_terminal_presses_end_and_end_of_input_does_not() -> None:
    for data, pressed in ((b"\n", True), (b"", False)):
        r, w = os.pipe()
        end = EndSignal()
        with os.fdopen(r, "rb", buffering=0) as stream:
            key = TerminalEndKey(end, stream)
            if data:
                os.write(w, data)
            os.close(w)
            key._thread.join(timeout=2.0)  # the watcher stops at a line or at end of input
            assert not key._thread.is_alive()
            key.close()
        assert end.is_set() is pressed
        assert end.source == ("terminal" if pressed else None)


def test_session_through_the_cli_with_a_scripted_subject(tmp_path: Path) -> None:
    study = tmp_path / "s.toml"
    study.write_text(small_text(), encoding="utf-8")
    script = tmp_path / "disengage.csv"
    script.write_text(DISENGAGE)
    out = tmp_path / "data"
    args = ["study", "run", str(study), "--subject", "S01", "--out", str(out), "--yes"]
    args += ["--override-rest", "--operator", "master", "--master-device", "script"]
    args += ["--script", str(script), "--no-view", "--virtual-time", "--rate", "500"]
    main(args)
    recs = read_records(out / "records.jsonl")
    trials = [r for r in recs if r["kind"] == "trial"]
    assert [r["condition"] for r in trials] == ["torque", "vibrotactile"]  # S01's order
    for r in trials:
        assert r["operator"] == "master" and r["end_source"] == "script"
        assert r["ended_by"] == "end" and r["free_at_end"] is True
        assert math.isclose(r["completion_time_s"], 3.0, abs_tol=2.5 / 500.0)
        assert r["max_torque_truth_Nmm"] >= r["initial_torque_truth_Nmm"] > 0
        assert r["path_length_mm"] > 1.0 and r["final_q_deg"][2][0] < 45.0
        assert r["log_format"] == "mcap" and check_trial_log(out, r) is None
    starts = {r["condition"]: r for r in recs if r["kind"] == "stage_start"}
    assert starts["torque"]["torque_on_hand"] is False
    assert starts["torque"]["operator"]["master"] == "script"


CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run"]
ARGS += ["--disable-background-networking", "--disable-component-update", "--disable-sync"]


def test_real_time_trial_with_the_view_times_from_the_loop_start(tmp_path: Path) -> None:
    """Real time, web master, browser view served (no browser): the trial's clock starts
    with the loop, not while the view comes up."""
    st = _study(small_text(), tmp_path)

    def press(m: TrialMonitor) -> None:
        if m.t_s >= 0.3:
            m.end.press("test")

    runner = RuntimeTrials(
        master="web", view=True, port=0, terminal_end=False, watchdog_s=2.0, on_tick=press
    )
    rec = runner.run(st, ROBOT, _ctx(st, "torque", tmp_path / "r.mcap"))
    assert runner.view_url is not None and runner.view_url.startswith("http://127.0.0.1:")
    assert rec["realtime"] and rec["ended_by"] == "end" and rec["end_source"] == "test"
    assert 0.3 <= rec["completion_time_s"] <= rec["wall_s"] + 0.01
    assert rec["steps"] > 0 and LogReader(tmp_path / "r.mcap").truncated is None


@pytest.mark.skipif(
    not (Path(CHROMIUM).exists() and os.environ.get("CATHSENSE_BROWSER_TESTS")),
    reason="opt-in (CATHSENSE_BROWSER_TESTS=1, needs chromium): 10-20 s of browser start-up",
)
def test_real_time_trial_ended_by_the_browser_end_button(tmp_path: Path) -> None:
    """The human path as a subject meets it: real time, web master, the browser view with
    the feedback hidden, "end" from the button."""
    import threading

    from playwright.sync_api import sync_playwright

    st = _study(small_text(), tmp_path)
    runner = RuntimeTrials(master="web", view=True, port=0, terminal_end=False, watchdog_s=2.0)
    out: dict[str, Any] = {}

    def trial() -> None:
        try:
            out["rec"] = runner.run(st, ROBOT, _ctx(st, "vibrotactile", tmp_path / "b.mcap"))
        except BaseException as exc:  # reported by the main thread
            out["error"] = exc

    th = threading.Thread(target=trial)
    th.start()
    try:
        deadline = time.monotonic() + 30.0
        while runner.view_url is None and th.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        seen = time.monotonic()  # the view is up, so the trial's clock has (nearly) started
        assert runner.view_url is not None, out.get("error")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                page = browser.new_page()
                page.goto(runner.view_url)
                page.get_by_text("Trial 1 of 1").wait_for(timeout=30000)
                assert page.locator("#glove-panel").count() == 0
                assert page.get_by_text("ΔM per unit").count() == 0
                # force: the panel keeps re-rendering, so "stable" would wait for seconds
                page.get_by_role("button", name="End (no feedback felt)").click(force=True)
                th.join(timeout=20.0)
            finally:
                browser.close()
    finally:
        th.join(timeout=30.0)
    ended = time.monotonic()
    assert "error" not in out, out.get("error")
    rec = out["rec"]
    assert rec["ended_by"] == "end" and rec["end_source"] == "browser" and rec["realtime"]
    assert 0.0 < rec["completion_time_s"] <= min(ended - seen, rec["wall_s"] + 0.01)
    assert rec["free_at_end"] is False and rec["max_torque_truth_Nmm"] > 0
    assert LogReader(tmp_path / "b.mcap").truncated is None
