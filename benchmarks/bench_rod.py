"""Rod observation model benchmarks: RodModel.solve (warm and cold) and refine_estimate.

The rod model (:mod:`cathsense.estimation.rod_model`) and the rod-model refinement of
the linear estimate (:mod:`cathsense.estimation.rod_solve`) run beside the 1 kHz
linear estimator or offline (``cathsense estimate --refine rod``). Prints medians
from one run.

- solve, cold: from the constant-curvature start; warm: ``z0`` the previous solve's
  state, the load alternating by 1 % from call to call (as a Levenberg–Marquardt step
  or the next sample changes it).
- refine_estimate: the linear estimate (tare baseline) of a load on the reference
  simulator with the cable lengths held, re-solved on the rod model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import numpy as np
from numpy.typing import NDArray

from cathsense._kernels.mean import point_pose
from cathsense.estimation import ContactEstimate, ContactEstimator, EstimatorConfig, dM_noise_std
from cathsense.estimation.rod_model import RodModel, RodState
from cathsense.estimation.rod_solve import refine_estimate
from cathsense.kinematics import forward, uv_from_q
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot, load_robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.statics import PointLoad as RodLoad
from cathsense.statics import QuasiStaticModel
from timing import median_s

FloatArray = NDArray[np.float64]
NMM = 1e-3  # N·m per N·mm
W = 76  # label width
MOMENT_NMM = 35.0
TENSION_NOISE_N = 0.05
CONFIGS: dict[str, FloatArray] = {
    "article-1unit": np.radians([[45.0, 45.0]]),
    "article-3unit": np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]]),
}


def _median_ms(fn: Callable[[], object], n: int) -> float:
    return median_s(fn, n) * 1e3


def _plane_moment(robot: Robot, q: FloatArray, c: int, mag_Nmm: float) -> FloatArray:
    """A moment ⊥ z_(c−1) in unit c's bending plane (c 0-based), frame {0}."""
    R = forward(robot, q)[c, :3, :3]
    a = float(q[c, 0])
    return mag_Nmm * NMM * (R @ np.array([math.cos(a), math.sin(a), 0.0]))


def _bench_solve(name: str) -> None:
    robot = load_robot(name)
    q = CONFIGS[name]
    c = robot.n_units - 1
    T = QuasiStaticModel(robot).tensions(q)
    model = RodModel(robot)
    N = _plane_moment(robot, q, c, MOMENT_NMM)
    loads = [[RodLoad(c, 1.0, moment=s * N)] for s in (1.0, 1.01)]
    cold = _median_ms(lambda: model.solve(q, T, loads[0]), 300)
    state: list[RodState] = [model.solve(q, T, loads[0])]
    flip = [0]

    def warm() -> None:
        flip[0] ^= 1
        state[0] = model.solve(q, T, loads[flip[0]], state[0].z)

    warm_ms = _median_ms(warm, 300)
    it_cold = model.solve(q, T, loads[1]).iterations
    it_warm = model.solve(q, T, loads[1], model.solve(q, T, loads[0]).z).iterations
    label = f"solve {name}, end-disk moment"
    print(f"  {label + ', cold':{W}s} {cold:8.3f} ms median   ({it_cold} Newton passes)")
    print(f"  {label + ', warm':{W}s} {warm_ms:8.3f} ms median   ({it_warm} Newton passes)")


def _normal_force(
    robot: Robot, q: FloatArray, c: int, sigma: float, angle: float, torque_Nmm: float
) -> PointLoad:
    """A force ⟂ the backbone at σ of unit c (``angle`` in the cross-section) whose
    torque about o_(c−1) in the unloaded shape is ``torque_Nmm``."""
    frames = forward(robot, q)
    pose = np.empty((4, 4))
    point_pose(frames, np.ascontiguousarray(uv_from_q(q)), robot.lengths, c, sigma, pose)
    d = pose[:3, :2] @ np.array([math.cos(angle), math.sin(angle)])
    lever = float(np.linalg.norm(np.cross(pose[:3, 3] - frames[c, :3, 3], d)))
    return PointLoad(c, sigma, force=torque_Nmm * NMM / lever * d)


def _linear(
    robot: Robot, sim: Simulator, q: FloatArray, load: PointLoad, point: bool
) -> tuple[ContactEstimate, FloatArray]:
    """The linear estimate of ``load`` on the cable-held reference, and its tensions."""
    free = solve_cables_held(sim, q).tensions_N
    T = solve_cables_held(sim, q, (load,)).tensions_N
    cfg = EstimatorConfig(debounce=1, tension_noise_N=TENSION_NOISE_N, solve_point=point)
    est = ContactEstimator(robot, cfg, baseline="tare")
    est.tare(free)
    return est.update(q, T), T


def _bench_refine() -> None:
    name = "article-3unit"
    robot = load_robot(name)
    q = CONFIGS[name]
    c = 2
    sim = Simulator(robot, SimOptions())
    model = RodModel(robot)
    std = dM_noise_std(robot, TENSION_NOISE_N)
    force = _normal_force(robot, q, c, 0.6, 0.7, MOMENT_NMM)
    moment = PointLoad(c, 1.0, moment=_plane_moment(robot, q, c, MOMENT_NMM))
    for label, load, point in (
        ("pure moment, unit 3, moment hypothesis only", moment, False),
        ("pure moment, unit 3, both hypotheses", moment, True),
        ("point force, unit 3 (σ = 0.6), both hypotheses", force, True),
    ):
        lin, T = _linear(robot, sim, q, load, point)
        assert lin.contact_unit == c + 1, f"{label}: linear estimate on unit {lin.contact_unit}"
        ms = _median_ms(partial(refine_estimate, model, lin, q, T, std), 30)
        print(f"  {'refine_estimate ' + name + ', ' + label:{W}s} {ms:8.3f} ms median")


def main() -> None:
    print("rod observation model (8 elements per unit, cables held)")
    for name in CONFIGS:
        _bench_solve(name)
    _bench_refine()


if __name__ == "__main__":
    main()
