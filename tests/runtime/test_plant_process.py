"""The worker-process plant's shared-memory hand-over: no request is ever lost."""

from __future__ import annotations

import time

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
