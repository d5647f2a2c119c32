"""The quasi-static plant answers in balance, also when its motor angles jump.

Seen on a loaded machine: the plant in its worker process was starved, its motor angles
jumped between calls, and its carried Broyden Jacobian drove a limit cycle through the
tissue: answers of 45–100 N where the balance holds 28 N (a tension-limit trip). Each
answer is checked against the same plant solved to convergence from the same state.
"""

from __future__ import annotations

import copy
import math
import threading

import numpy as np

from cathsense.kinematics import motor_angles, q_from_uv, uv_from_q
from cathsense.robot import load_robot
from cathsense.runtime.loop import LoopConfig
from cathsense.runtime.plants import QuasiStaticPlant
from cathsense.runtime.scene import load_scene
from cathsense.runtime.targets import setpoint_model

TENSION_TOL_N = 0.05


def test_every_answer_is_the_converged_balance_through_jumps_into_the_tissue() -> None:
    robot = load_robot("article-3unit")
    scene = load_scene("disengage", robot)
    model = setpoint_model(robot, LoopConfig().pretension_N)

    def theta(q: np.ndarray) -> np.ndarray:
        return motor_angles(robot, q, model.tensions(q))

    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(2):
        # from away over the sphere and into it, with the jumps of a starved plant
        qa, qb = scene.start_q.copy(), scene.start_q.copy()
        qa[2] = [rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 0.8)]
        qb[2] = [math.radians(90.0) + rng.normal(0, 0.2), math.radians(30.0)]
        ua, ub = uv_from_q(qa), uv_from_q(qb)
        plant = QuasiStaticPlant(robot, scene=scene)
        plant.tensions(theta(qa))
        f = 0.0
        while f < 1.0:
            f = min(1.0, f + (rng.uniform(0.02, 0.15) if rng.random() < 0.2 else 0.01))
            th = theta(q_from_uv(ua + (ub - ua) * f)) + rng.normal(0.0, 2e-4, (3, 3))
            lock, plant._lock = plant._lock, None  # type: ignore[assignment]
            ref = copy.deepcopy(plant)  # the same state, solved to convergence
            plant._lock = ref._lock = lock
            ref._lock = threading.Lock()
            ref.iterations, ref.max_iterations, ref.tolerance_rad = 200, 200, 1e-12
            T_ref, _ = ref.tensions(th)
            T, _ = plant.tensions(th)
            assert np.all(np.isfinite(T))
            worst = max(worst, float(np.max(np.abs(T - T_ref))))
    assert worst < TENSION_TOL_N, f"an answer off the balance by {worst:.3f} N"
