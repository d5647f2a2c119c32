"""The command's rate limit over the time a tick really took (a loop late on a busy
machine moves the robot at the commanded speed; a stall is never caught up in a jump)."""

from __future__ import annotations

import numpy as np

from cathsense.kinematics import uv_from_q
from cathsense.robot import load_robot
from cathsense.runtime.loop import LoopConfig, SafetyConfig
from cathsense.runtime.targets import MAX_CATCHUP_PERIODS, Targets, setpoint_model
from tests.tolerances import EXACT


def _targets() -> tuple[Targets, float, float]:
    robot = load_robot("article-3unit")
    safety = SafetyConfig()
    period = 1e-3
    t = Targets(
        robot,
        safety,
        setpoint_model(robot, LoopConfig().pretension_N),
        period_s=period,
        ik_period_s=0.02,
    )
    q0 = np.array([[0.0, 0.2], [0.0, 0.2], [1.0, 0.3]])
    t.start(q0)
    far = q0.copy()
    far[2] = [-2.0, 0.8]
    t.q_target = far
    return t, safety.max_joint_speed_rad_s, period


def _moved(t: Targets, before: np.ndarray) -> float:
    d = uv_from_q(t.q_cmd) - uv_from_q(before)
    return float(np.max(np.hypot(d[:, 0], d[:, 1])))


def test_a_late_tick_moves_at_the_speed_limit_and_a_stall_is_capped() -> None:
    t, speed, period = _targets()
    for elapsed, expect in [
        (None, speed * period),  # one period
        (period, speed * period),
        (3 * period, 3 * speed * period),  # late: the commanded speed held
        (1.0, MAX_CATCHUP_PERIODS * speed * period),  # a stall: capped, no jump
        (-1.0, 0.0),  # a clock that went back: no move
    ]:
        before = t.q_cmd.copy()
        t.step(elapsed)
        np.testing.assert_allclose(_moved(t, before), expect, rtol=1e-9, atol=EXACT)
