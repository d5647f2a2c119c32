"""Compliant obstacles: sphere and cylinder wall, force balance and penalty penetration."""

from __future__ import annotations

import numpy as np
import pytest

from cathsense.robot import Robot
from cathsense.sim import CylinderWall, PointLoad, SimOptions, Simulator, Sphere

K = 1e5  # N/m²
EPS = 1e-5  # m


def penetration(d: np.ndarray) -> np.ndarray:
    """The C¹ smoothed penetration the penalty law uses (rod.py _pen), d the signed gap."""
    x = np.maximum(-d, 0.0)
    return np.where(x < EPS, 0.5 * x * x / EPS, x - 0.5 * EPS)


def test_sphere_contact_balances_and_penetrates_as_its_stiffness(robot1: Robot) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=64))
    a = 0.5 * robot1.units[0].backbone_diameter
    L = robot1.lengths[0]
    radius = 5e-3
    ball = Sphere(centre=np.array([radius + a + 0.4e-3, 0.0, 0.8 * L]), radius=radius,
                  stiffness_N_m2=K, smoothing_m=EPS)  # fmt: skip
    push = (PointLoad(0, 1.0, force=np.array([0.3, 0.0, 0.0])),)
    res = sim.solve_tensions(np.zeros((1, 3)), push, obstacles=(ball,))
    c = res.contacts[0]
    assert c.in_contact and c.total_force_N[0] < 0
    # the base reaction balances the push and the sphere (trapezoid sum of the density)
    assert res.force_N[0, :2] == pytest.approx(np.array([0.3, 0.0]) + c.total_force_N[:2],
                                               abs=2e-3 * 0.3)  # fmt: skip
    # the density is stiffness × smoothed penetration of the centreline's offset surface
    gap = np.linalg.norm(res.positions_m - ball.centre, axis=1) - radius - a
    dens = np.linalg.norm(c.force_density_N_m, axis=1)
    assert np.allclose(dens, K * penetration(gap), rtol=0, atol=1e-9 * dens.max())
    # and it pushes away from the centre
    k = int(np.argmax(dens))
    away = (res.positions_m[k] - ball.centre) / np.linalg.norm(res.positions_m[k] - ball.centre)
    assert np.allclose(c.force_density_N_m[k] / dens[k], away, atol=1e-12)


def test_cylinder_wall_holds_a_bent_robot_inside(robot1: Robot) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=64))
    a = 0.5 * robot1.units[0].backbone_diameter
    T = np.array([[12.0, 0.5, 0.5]])  # bends towards +x
    free = sim.solve_tensions(T)
    radius = 0.6 * free.tip_position_m[0] + a
    wall = CylinderWall(point=np.zeros(3), axis=np.array([0.0, 0.0, 1.0]), radius=radius,
                        stiffness_N_m2=K, smoothing_m=EPS)  # fmt: skip
    res = sim.solve_tensions(T, obstacles=(wall,))
    c = res.contacts[0]
    assert c.in_contact and c.total_force_N[0] < 0
    rho = np.hypot(res.positions_m[:, 0], res.positions_m[:, 1])
    dens = np.linalg.norm(c.force_density_N_m, axis=1)
    assert np.allclose(dens, K * penetration(radius - a - rho), rtol=0, atol=1e-9 * dens.max())
    assert rho.max() < free.tip_position_m[0]  # held back, penetrating only a little
    assert (rho.max() - (radius - a)) == pytest.approx(dens.max() / K + 0.5 * EPS, rel=1e-6)
    # cables are internal: the base reaction's lateral part is the wall force alone (to the
    # trapezoid sum of a density that peaks at the tip node)
    total = np.linalg.norm(c.total_force_N)
    assert res.force_N[0, :2] == pytest.approx(c.total_force_N[:2], abs=5e-3 * float(total))
