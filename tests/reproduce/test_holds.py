"""The cable-length hold on the reference simulator (cathsense.reproduce.holds)."""

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from cathsense._kernels.mean import point_pose
from cathsense.kinematics import forward, uv_from_q
from cathsense.reproduce.holds import HoldError, held_uv, solve_cables_held
from cathsense.robot import Robot, load_robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from tests.tolerances import SIM_REL

FloatArray = NDArray[np.float64]

# the cable lengths' (u, v) residual asked of the hold here (its default tol_rad is looser,
# 1e-7, for the reference's free-space floor; under this load it converges past 1e-11)
HELD_UV_RAD = 1e-9
Q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])  # curved out of one plane


@pytest.fixture(scope="module")
def robot3() -> Robot:
    return load_robot("article-3unit")


def _out_of_plane_force(robot: Robot, q: FloatArray) -> PointLoad:
    """0.5 N on unit 2 (index 1) at σ = 0.7, normal to the arc along its bending axis."""
    c, sigma = 1, 0.7
    pose = np.empty((4, 4))
    point_pose(forward(robot, q), np.ascontiguousarray(uv_from_q(q)), robot.lengths, c, sigma, pose)
    a = q[c, 0]
    return PointLoad(c, sigma, force=0.5 * pose[:3, :2] @ np.array([-math.sin(a), math.cos(a)]))


def test_cables_held_keep_their_lengths_while_end_disks_twist_away(robot3: Robot) -> None:
    """Out-of-plane force: the cable lengths still encode q, the end disks' q has moved."""
    sim = Simulator(robot3, SimOptions())
    res = solve_cables_held(sim, Q, (_out_of_plane_force(robot3, Q),), tol_rad=HELD_UV_RAD)
    np.testing.assert_allclose(held_uv(robot3, res), uv_from_q(Q), rtol=0.0, atol=HELD_UV_RAD)
    # torsion: the end-disk joint variables are not the held ones
    assert float(np.abs(uv_from_q(res.q) - uv_from_q(Q)).max()) > 1e-3


def test_free_space_cables_hold_is_the_joints_hold(robot3: Robot) -> None:
    """Without loads nothing twists: holding the cables is holding the end disks."""
    sim = Simulator(robot3, SimOptions())
    held = solve_cables_held(sim, Q)
    joints = sim.solve_joints(Q)
    scale = float(np.abs(joints.tensions_N).max())
    np.testing.assert_allclose(held.tensions_N, joints.tensions_N, rtol=0.0, atol=SIM_REL * scale)
    np.testing.assert_allclose(held.q, joints.q, rtol=0.0, atol=SIM_REL)


def test_hold_error_without_iterations(robot3: Robot) -> None:
    """max_iter = 0 under a twisting load: the first solve misses the cable lengths."""
    sim = Simulator(robot3, SimOptions())
    with pytest.raises(HoldError, match="cable-length hold"):
        solve_cables_held(sim, Q, (_out_of_plane_force(robot3, Q),), max_iter=0)


def test_met_residual_returns_even_without_iterations(robot3: Robot) -> None:
    """Free space, tol_rad = 1e-6 (the first solve is within ~2e-9 rad): nothing to iterate."""
    sim = Simulator(robot3, SimOptions())
    res = solve_cables_held(sim, Q, tol_rad=1e-6, max_iter=0)
    np.testing.assert_allclose(held_uv(robot3, res), uv_from_q(Q), rtol=0.0, atol=1e-6)
