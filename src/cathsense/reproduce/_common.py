"""What the article's checks share: units, the estimators' names, a bench, load directions.

The checks (:mod:`.checks` A–E, :mod:`.check_h`, :mod:`.check_r`) score estimates against
the reference simulator the same way; these are their common pieces, public to the
``reproduce`` package. :class:`Bench` holds one configuration by its cables on the
reference and runs the estimators on it; the direction helpers build the loads.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cathsense.estimation import ContactEstimator, EstimatorConfig, dM_noise_std
from cathsense.estimation.rod_model import RodModel
from cathsense.kinematics import arc_points, forward
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimResult, Simulator
from cathsense.statics import driving_moments
from cathsense.util.types import FloatArray

Progress = Callable[[int], None]
NMM = 1e-3  # N·m per N·mm

MODELS = ("rod", "cc-mean")
HEADLINE = "rod"  # the scored model; cc-mean and eq. 19 are reported beside it

# The estimator's tension noise model in C and D (1 mN): the reference's data are
# noise-free, and this sets only the significance test and the solves' weights.
CD_TENSION_NOISE_N = 1e-3
ROD_ELEMENTS = 8


def pct(err: float, ref: float) -> float:
    """``err`` as a percentage of ``ref``."""
    return 100.0 * err / ref


def noop(_: int) -> None:
    """The default progress callback: ignores the count of cases done."""
    return None


def eq19(robot: Robot, q: FloatArray, dM: FloatArray, c: int) -> FloatArray:
    R = forward(robot, q)[c, :3, :3]
    return R[:, :2] @ (-dM[c])


def moment_dirs(robot: Robot, q: FloatArray, c: int) -> dict[str, FloatArray]:
    """Unit moment directions ⊥ z_(c−1): about the bending axis, in the bending plane, between."""
    R = forward(robot, q)[c, :3, :3]
    a = q[c, 0]
    axis = R @ np.array([-math.sin(a), math.cos(a), 0.0])
    plane = R @ np.array([math.cos(a), math.sin(a), 0.0])
    between = (axis + plane) / math.sqrt(2.0)
    return {"bending-axis": axis, "bending-plane": plane, "between": between}


def normal_force_dir(
    robot: Robot, q: FloatArray, c: int, sigma: float, angle: float
) -> tuple[FloatArray, FloatArray]:
    """Unit force direction ⟂ backbone at σ (angle in the cross-section), and the point (3,)."""
    pose = arc_points(robot, q, c, [sigma])[0]
    d = pose[:3, :2] @ np.array([math.cos(angle), math.sin(angle)])
    return d, pose[:3, 3].copy()


class Bench:
    """One configuration q held by its cables on the reference, and the estimators on it.

    ``estimates(load)`` solves the reference with the load, and returns the change of the
    driving moments and the estimates (tare baseline): ``cc-mean`` (the linear
    constant-curvature solve) and ``rod`` (the default estimator: the same hypotheses on
    the nonlinear rod model, converged, as ``cathsense estimate`` runs it).
    With ``hold="end-disk"`` the reference's own ``joints`` hold is used instead, and the
    rod model is told so.
    """

    def __init__(self, robot: Robot, sim: Simulator, q: FloatArray, hold: str = "cables") -> None:
        self.robot, self.sim, self.q, self.hold = robot, sim, q, hold
        self.free = self._solve(())
        self.rod = RodModel(robot, ROD_ELEMENTS, hold=hold)
        self.std = dM_noise_std(robot, CD_TENSION_NOISE_N)

    def _solve(self, loads: tuple[PointLoad, ...]) -> SimResult:
        if self.hold == "cables":
            return solve_cables_held(self.sim, self.q, loads)
        return self.sim.solve_joints(self.q, loads=loads)

    def estimates(self, load: PointLoad) -> tuple[SimResult, FloatArray, dict[str, Any]]:
        res = self._solve((load,))
        dM = driving_moments(self.robot, res.tensions_N) - driving_moments(
            self.robot, self.free.tensions_N
        )
        cfg = EstimatorConfig(debounce=1, tension_noise_N=CD_TENSION_NOISE_N)
        out: dict[str, Any] = {}
        for name in ("cc-mean", "rod"):
            est = ContactEstimator(
                self.robot,
                cfg,
                baseline="tare",
                model="linear" if name == "cc-mean" else "rod",
                converge=True,
                rod_model=self.rod,
            )
            est.tare(self.free.tensions_N)
            out[name] = est.update(self.q, res.tensions_N)
        return res, dM, out
