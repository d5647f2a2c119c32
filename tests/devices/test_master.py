"""Master devices: the script format, the web state holder, gamepad mapping, extras."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

from cathsense.devices.master import MasterInput, MissingExtraError, open_master
from cathsense.devices.master.gamepad import GamepadMapping, PadState, integrate
from cathsense.devices.master.script import ScriptError, parse_script, sample_script
from cathsense.devices.master.web import WebMaster, WebMasterState

SCRIPT = """# demo
t_s,mode,unit,alpha_deg,beta_deg,x_mm,y_mm,z_mm,clutch,estop
0.0,joint,3,0,0,,,,1,0
2.0,joint,3,90,30,,,,1,0
3.0,joint,2,0,10,,,,0,0
4.0,task,2,,,10,0,100,1,0
6.0,task,2,,,30,20,100,1,1
"""


def test_script_interpolates_within_a_segment_and_steps_across() -> None:
    rows = parse_script(SCRIPT, n_units=3)
    m = sample_script(rows, 1.0)
    assert m.mode == "joint" and m.selected_unit == 2
    assert m.joint_target == pytest.approx((math.radians(45), math.radians(15)))
    # unit changes at t = 3: hold row 2 until then, no interpolation into unit 2
    assert sample_script(rows, 2.999).joint_target == pytest.approx(
        (math.radians(90), math.radians(30))
    )
    held = sample_script(rows, 3.5)
    assert held.selected_unit == 1 and not held.clutch
    task = sample_script(rows, 5.0)
    assert task.mode == "task" and task.joint_target is None
    np.testing.assert_allclose(task.tip_target_m, [0.020, 0.010, 0.100], atol=1e-15)
    assert not task.estop and sample_script(rows, 6.0).estop
    assert sample_script(rows, -1.0).joint_target == (0.0, 0.0)
    assert sample_script(rows, 99.0).estop


def test_script_master_replays_on_its_clock(tmp_path: Path) -> None:
    p = tmp_path / "s.csv"
    p.write_text(SCRIPT)
    now = [100.0]
    with open_master("script", path=p, n_units=3, clock=lambda: now[0]) as m:
        now[0] = 101.0
        inp = m.read()
        assert inp.t_s == 101.0
        assert inp.joint_target == pytest.approx((math.radians(45), math.radians(15)))
        assert not m.finished  # type: ignore[attr-defined]
        now[0] = 106.5
        assert m.finished  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty script"),
        ("t_s,mode\n", "missing required column 'unit'"),
        ("t_s,mode,unit,alpha_deg\n", "missing column 'beta_deg'"),
        ("t_s,mode,unit,alpha_deg,beta_deg,alpha_rad,beta_rad\n", "deg or rad"),
        ("t_s,mode,unit,speed\n", "unknown column"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n", "no data rows"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,0,x\n", r":2: column 'beta_deg'.*number"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,0,nan\n", "not finite"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,0,-5\n", "beta must be"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,0,5\n0,joint,1,0,6\n", ":3: .*increase"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,4,0,5\n", "unit.*1…3"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,fly,1,0,5\n", "column 'mode'"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,task,1,0,5\n", "no x/y/z"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,0\n", ":2: 4 cells, header has 5"),
        ("t_s,mode,unit,alpha_deg,beta_deg,clutch\n0,joint,1,0,1,maybe\n", "column 'clutch'"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,,1\n", "'alpha_deg' is empty"),
        ("t_s,mode,unit,alpha_deg,beta_deg\n-1,joint,1,0,1\n", "≥ 0"),
    ],
)
def test_bad_script_names_line_and_column(text: str, match: str) -> None:
    with pytest.raises(ScriptError, match=match):
        parse_script(text, source="s.csv", n_units=3)


def test_script_file_errors_name_the_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("t_s,mode,unit,alpha_deg,beta_deg\n0,joint,1,0,q\n")
    with pytest.raises(ScriptError, match=r"bad\.csv:2"):
        open_master("script", path=p)
    with pytest.raises(ScriptError, match="cannot read"):
        open_master("script", path=tmp_path / "missing.csv")


def test_web_state_is_thread_safe_and_validated() -> None:
    state = WebMasterState(n_units=3, beta_max_rad=math.radians(90))
    master = WebMaster(state, clock=lambda: 5.0)
    first = master.read()
    assert first.mode == "joint" and first.selected_unit == 2 and first.joint_target == (0, 0)

    def writer(u: int) -> None:
        for k in range(200):
            state.set_joint_target(u, 0.01 * k, 0.005 * k)

    threads = [threading.Thread(target=writer, args=(u,)) for u in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for u in range(3):
        state.select_unit(u)
        assert master.read().joint_target == pytest.approx((1.99, 0.995))
    with pytest.raises(ValueError, match="unit"):
        state.set_joint_target(3, 0, 0)
    with pytest.raises(ValueError, match="beta_rad"):
        state.set_joint_target(0, 0, 2.0)
    with pytest.raises(ValueError, match="finite"):
        state.set_joint_target(0, math.nan, 0.1)
    with pytest.raises(ValueError, match="tip target"):
        state.set_mode("task")
    state.set_tip_target([0.0, 0.01, 0.1])
    state.set_mode("task")
    state.set_clutch(False)
    state.press_estop()
    inp = master.read()
    assert inp.mode == "task" and not inp.clutch and inp.estop
    np.testing.assert_array_equal(inp.tip_target_m, [0.0, 0.01, 0.1])
    assert master.render_wrench([0, 0, 0], [0.01, 0, 0]) is False
    np.testing.assert_array_equal(state.feedback()[1], [0.01, 0, 0])
    with pytest.raises(ValueError, match="torque_Nm"):
        master.render_wrench([0, 0, 0], [math.nan, 0, 0])


def test_gamepad_rate_control_mapping() -> None:
    st = PadState(n_units=3)
    opts = {
        "mapping": GamepadMapping(),
        "alpha_rate_rad_s": 1.0,
        "beta_rate_rad_s": 0.5,
        "beta_max_rad": 1.0,
        "deadzone": 0.1,
    }
    released = [False] * 6
    clutch = [True] + [False] * 5
    # no clutch: no motion
    assert not integrate(st, [1.0, -1.0], released, 0.1, **opts)  # type: ignore[arg-type]
    assert st.targets[2] == (0.0, 0.0)
    assert integrate(st, [1.0, -1.0], clutch, 0.1, **opts)  # type: ignore[arg-type]
    assert st.targets[2] == pytest.approx((0.1, 0.05))
    assert integrate(st, [0.05, 0.05], clutch, 0.1, **opts)  # type: ignore[arg-type]
    assert st.targets[2] == pytest.approx((0.1, 0.05))  # inside the dead zone
    prev = [False, False, False, False, True, False]
    integrate(st, [0, 0], prev, 0.1, **opts)  # type: ignore[arg-type]
    integrate(st, [0, 0], prev, 0.1, **opts)  # type: ignore[arg-type]  # held: one step only
    assert st.unit == 1
    integrate(st, [0, 0], [False, True, False, False, False, False], 0.1, **opts)  # type: ignore[arg-type]
    assert st.estop
    for _ in range(100):  # β clamps at β_max
        integrate(st, [0, -1.0], clutch, 0.1, **opts)  # type: ignore[arg-type]
    assert st.targets[1][1] == 1.0


@pytest.mark.parametrize(
    ("name", "kwargs", "extra"),
    [
        ("gamepad", {"n_units": 3}, "gamepad"),
        ("spacemouse", {"start_tip_m": [0, 0, 0.1], "unit": 2}, "spacemouse"),
        ("touch", {"origin_m": [0, 0, 0.1], "unit": 2}, "touch"),
    ],
)
def test_optional_backends_name_their_extra(
    name: str, kwargs: dict[str, object], extra: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    for mod in ("pygame", "pyspacemouse", "pyOpenHaptics"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(MissingExtraError, match=rf"pip install cathsense\[{extra}\]"):
        open_master(name, **kwargs)


def test_master_input_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="joint_target"):
        MasterInput(0.0, "joint", 0, None)
    with pytest.raises(ValueError, match="beta"):
        MasterInput(0.0, "joint", 0, (0.0, -0.1))
    with pytest.raises(ValueError, match="tip_target_m"):
        MasterInput(0.0, "task", 0, None, np.array([0.0, math.inf, 0.0]))
    with pytest.raises(ValueError, match="mode"):
        MasterInput(0.0, "fly", 0, (0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(Exception, match="unknown master backend"):
        open_master("joystick9000")
