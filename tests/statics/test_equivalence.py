"""The driving-force simplification (PHYSICS.md §3) against a numerical integration.

A cable at (r, φ) in a constant-curvature unit presses on its channel with
w = T·κ_c towards the channel's centre of curvature and pulls the end disk
with T along the channel's tangent. Integrated, that must equal one force T at
the base guide hole along −z_(i−1).
"""

import numpy as np
import pytest

from cathsense.kinematics import arc_points
from cathsense.robot import load_robot
from cathsense.statics import driving_wrench
from tests.tolerances import SOLVER


def _cable_path(robot, q, phi, r, n):
    """Cable positions (n, 3) along unit 0 at hole (r, φ) in the cross-section frames."""
    sig = np.linspace(0.0, 1.0, n)
    poses = arc_points(robot, q, 0, sig)
    local = np.array([r * np.cos(phi), r * np.sin(phi), 0.0, 1.0])
    return (poses @ local)[:, :3]


@pytest.mark.parametrize("alpha,beta", [(0.0, 0.5), (0.7, 1.2), (-2.0, 0.05), (2.5, 1.5)])
def test_distributed_load_equals_base_hole_force(alpha, beta):
    robot = load_robot("article-1unit")
    q = np.array([[alpha, beta]])
    T = np.array([3.0, 1.0, 2.0])
    F_num = np.zeros(3)
    N_num = np.zeros(3)
    n = 2001
    for j, phi in enumerate(robot.hole_angles[0]):
        path = _cable_path(robot, q, phi, robot.hole_radii[0], n)
        seg = np.diff(path, axis=0)
        ds = np.linalg.norm(seg, axis=1)
        t = seg / ds[:, None]
        # at each vertex the cable turns by dt and presses the unit with T·dt (w·ds = T·κ_c·ds)
        dt = np.diff(t, axis=0)
        mid = path[1:-1]
        F_num += T[j] * dt.sum(axis=0)
        N_num += T[j] * np.cross(mid, dt).sum(axis=0)
        # end disk pulled by T back along the tangent there
        F_num += -T[j] * t[-1]
        N_num += np.cross(path[-1], -T[j] * t[-1])
        # entry: the cable turns from the straight shaft (−z) into the channel at the base hole
        F_num += T[j] * (t[0] - np.array([0.0, 0.0, 1.0]))
        N_num += np.cross(path[0], T[j] * (t[0] - np.array([0.0, 0.0, 1.0])))
    F, N = driving_wrench(robot, T[None])
    np.testing.assert_allclose(F_num, F[0], atol=SOLVER * 1e3 * T.sum())
    np.testing.assert_allclose(N_num, N[0], atol=SOLVER * 1e3 * T.sum() * robot.hole_radii[0])
