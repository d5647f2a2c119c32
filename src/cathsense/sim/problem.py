"""One shooting problem of the reference simulator, and the robot's packed kernel parameters.

:class:`KernelParams` is the robot description packed for :mod:`cathsense.sim.shoot`;
:class:`Problem` everything one residual of one hold needs (its mode, the loads and
obstacles on their grid, the targets). Both are plain data: the solver
(:mod:`cathsense.sim.solve`), the friction policy, the post-processing and the
linearisation take them rather than a Simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import cable_free_lengths
from cathsense.robot import Robot
from cathsense.sim.loads import Grid, Obstacle, PointLoad
from cathsense.sim.model import SimOptions
from cathsense.util.types import FloatArray

MODES = {"tensions": 0, "joints": 1, "motors": 2}


@dataclass(frozen=True)
class KernelParams:
    """Packed arrays for :mod:`cathsense.sim.shoot` (see its docstring)."""

    up: FloatArray  # (N, 10)
    phi: FloatArray  # (N, 3)
    rm: FloatArray  # (N, 3, 3)
    sc: FloatArray  # (6,)
    fd: FloatArray  # (3,)
    free_length: FloatArray  # (N, 3) cable length drum→termination, straight and unloaded


def kernel_params(robot: Robot, opt: SimOptions) -> KernelParams:
    N = robot.n_units
    up = np.zeros((N, 10))
    rm = np.zeros((N, 3, 3))
    for i, u in enumerate(robot.units):
        nu = u.poisson_ratio
        kappa = 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)  # Timoshenko shear coefficient, solid circle
        if u.backbone_inner_diameter > 0:
            kappa = 0.5  # thin-walled tube
        ga = kappa * u.shear_modulus * u.area * opt.shear_extension_scale
        ea = u.youngs_modulus * u.area * opt.shear_extension_scale
        up[i, 0:3] = (u.bending_stiffness, u.bending_stiffness, u.torsional_stiffness)
        up[i, 3:6] = (ga, ga, ea)
        up[i, 6] = u.hole_radius
        up[i, 7] = math.nan
        up[i, 8] = u.length
        rm[i, :, 0] = u.hole_radius * np.cos(u.hole_angles)
        rm[i, :, 1] = u.hole_radius * np.sin(u.hole_angles)
    Lt = robot.total_length
    fs = float(robot.bending_stiffness.min()) / Lt**2
    cab = robot.cables
    sc = np.array(
        [fs, Lt, cab.min_tension, cab.axial_stiffness, cab.routed_length, opt.friction_mu_kinetic]
    )
    fd = np.zeros(3)
    if opt.gravity and robot.gravity is not None:
        fd = robot.gravity.linear_density_kg_m * np.asarray(robot.gravity.vector_m_s2, float)
    free = np.repeat(cable_free_lengths(robot)[:, None], 3, axis=1)
    return KernelParams(up, robot.hole_angles, rm, sc, fd, free)


@dataclass(frozen=True)
class Problem:
    """Everything one shooting residual needs (kernel arrays)."""

    mode: int
    up: FloatArray
    Tg: FloatArray
    target: FloatArray
    mot: FloatArray
    grid: Grid
    obs: FloatArray
    lloc: NDArray[np.int64]
    lflt: FloatArray
    loads: tuple[PointLoad, ...]
    obstacles: tuple[Obstacle, ...]
    # (K+1, 4) obstacle-friction anchors and node weights (cathsense.sim.rod); (0, 4): none
    fric: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
