"""The worker-process plant's shared-memory hand-over: no request is ever lost."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cathsense.kinematics import motor_angles
from cathsense.robot import DEFAULT_ROBOT, load_robot
from cathsense.runtime.plants import ProcessPlant
from cathsense.runtime.system import setpoint_model


def test_a_request_posted_at_once_after_the_first_answer_is_served() -> None:
    # The parent posts its first shared-memory request as soon as the pipe's answer is in;
    # the worker used to read the request counter only after that and could miss it, and
    # both sides then waited for each other forever (on a loaded machine: the plant
    # answered once, and the robot was driven on that one answer). A race: this catches
    # it only sometimes.
    robot = load_robot(DEFAULT_ROBOT)
    q = np.radians([[0.0, 20.0], [0.0, 20.0], [90.0, 30.0]])
    theta = motor_angles(robot, q, setpoint_model(robot, 0.0).tensions(q))
    for _ in range(5):
        plant = ProcessPlant(robot, "quasistatic", blocking=False)
        try:
            plant.tensions(theta)
            deadline = time.monotonic() + 20.0
            while plant.answers < 3 and time.monotonic() < deadline:
                plant.tensions(theta + 1e-4 * plant.answers)  # posted the moment it is idle
            assert plant.answers >= 3, f"the worker answered {plant.answers} time(s)"
        finally:
            plant.close()


def test_the_cosserat_plant_keeps_answering_in_the_pressed_scene(tmp_path: Path) -> None:
    # The disengage scene starts with a cable of unit 2 nearly slack. The reference solve
    # used to raise on the first slack request, and every later (cold) solve deep in the
    # contact diverged: the plant answered once, and the estimator read tensions frozen at
    # t = 0 against motor angles that moved on (a bimodal, 50× flickering contact torque).
    from cathsense.runtime.system import build_sim_system

    script = tmp_path / "press.csv"
    script.write_text(
        "t_s,mode,unit,alpha_deg,beta_deg,clutch,estop\n"
        "0,joint,3,90,30,1,0\n0.05,joint,3,90,14,1,0\n"
    )
    s = build_sim_system(
        scene="disengage", plant="cosserat", master="script", script=script, realtime=False
    )
    try:
        s.runtime.run_for(0.4)
        plant = s.backend.plant
        assert plant.failures == 0, plant.last_error
        assert plant.answers >= 10, f"the plant answered {plant.answers} time(s)"
        T = s.backend.load_tension_N
        assert np.all(np.isfinite(T)) and np.all(T >= 0.0)
    finally:
        s.close()
