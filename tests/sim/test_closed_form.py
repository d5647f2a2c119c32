"""The rod against closed-form mechanics: circular arc, elastica, constant curvature."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.statics import joints_from_tensions
from tests.tolerances import SOLVER


def test_pure_end_moment_gives_exact_circular_arc(robot1: Robot) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=200))
    L, EI = robot1.lengths[0], robot1.bending_stiffness[0]
    M = 1.2 * EI / L
    res = sim.solve_tensions(np.zeros((1, 3)), (PointLoad(0, 1.0, moment=np.array([0.0, M, 0.0])),))
    k, s = M / EI, res.s_m
    exact = np.stack([(1 - np.cos(k * s)) / k, 0 * s, np.sin(k * s) / k], axis=1)
    assert np.max(np.abs(res.positions_m - exact)) < SOLVER * L
    assert res.q[0, 1] == pytest.approx(1.2, abs=SOLVER)


def elastica_tip(load: float) -> tuple[float, float]:
    """Cantilever, dead tip load ⊥ axis, PL²/EI = load: (deflection, axial) tip position / L."""
    alpha = math.sqrt(load)

    def f(theta0: float) -> float:
        m = (1.0 + math.sin(theta0)) / 2.0
        phi1 = math.asin(1.0 / math.sqrt(2.0 * m))
        return float(ellipk(m) - ellipkinc(phi1, m) - alpha)

    theta0 = brentq(f, 1e-9, math.pi / 2 - 1e-12, xtol=1e-15)
    m = (1.0 + math.sin(theta0)) / 2.0
    phi1 = math.asin(1.0 / math.sqrt(2.0 * m))
    deflection = 1.0 - 2.0 / alpha * (ellipe(m) - ellipeinc(phi1, m))
    axial = math.sqrt(2.0 * math.sin(theta0)) / alpha
    return deflection, axial


@pytest.mark.parametrize("load", [0.5, 1.0, 2.0, 5.0, 10.0])
def test_planar_cantilever_matches_elastica(robot1: Robot, load: float) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=80, shear_extension_scale=1e6))
    L, EI = robot1.lengths[0], robot1.bending_stiffness[0]
    P = load * EI / L**2
    res = sim.solve_tensions(np.zeros((1, 3)), (PointLoad(0, 1.0, force=np.array([P, 0.0, 0.0])),))
    deflection, axial = elastica_tip(load)
    assert res.tip_position_m[0] == pytest.approx(deflection * L, abs=1e-4 * L)
    assert res.tip_position_m[2] == pytest.approx(axial * L, abs=1e-4 * L)


def test_tension_pure_moment_recovers_constant_curvature(robot3: Robot) -> None:
    sim = Simulator(robot3, SimOptions(shear_extension_scale=1e6))
    T = np.array([[3.0, 0.5, 1.0], [0.5, 2.5, 0.5], [1.5, 0.5, 4.0]])
    res = sim.solve_tensions(T)
    q_cc = joints_from_tensions(robot3, T)
    uv = lambda q: q[:, 1:2] * np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], 1)  # noqa: E731
    assert np.max(np.abs(uv(res.q) - uv(q_cc))) < SOLVER
    # and the unit is a circular arc: constant curvature along it
    kappa = np.linalg.norm(np.diff(res.rotations[:, :, 2], axis=0), axis=1) / np.diff(res.s_m)
    per_unit = kappa[: sim.options.steps_per_unit]
    assert np.ptp(per_unit) < 1e-6 * per_unit.mean()
