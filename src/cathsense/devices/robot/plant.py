"""Plants for the ``sim`` robot backend: cable tensions given the held motor angles.

A plant is the mechanical robot behind the motors. Position-controlled motors hold
motor angles θ (N, 3); the plant answers what the cables then pull with and what shape
the robot takes::

    class Plant(Protocol):
        robot: Robot
        def tensions(self, motor_rad) -> tuple[tensions_N (N, 3), q (N, 2)]

The sim backend calls ``tensions`` at the plant's own rate (``SimRobot(plant_period_s=)``)
and holds the result in between, so a slow plant (the Cosserat solver) can sit behind a
1 kHz motor loop. Plants are named in a registry like the backends: ``make_plant("kinematic",
robot)``; ``register_plant("quasistatic", "module:Class")`` adds one. A plant class takes the
robot as its first argument and keyword options after it; it may keep state between calls
(e.g. a warm start) and may expose more (contacts, the backbone) for the view.

:class:`KinematicPlant` is a **testing plant**: constant-curvature kinematics, the
free-space stiffness balance and the cables' stretch under it (as the loop reads it) —
no contact, no friction, no gravity. It is fast (one 2N × 2N solve a call, in the
caller's thread) and agrees with the loop's own model at rest, so what it shows in
motion is the drives' and the reading's doing; it is not a reference for anything.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from cathsense.kinematics import cable_stretch, pulls_from_motor_angles, q_from_uv, uv_from_pulls
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


@runtime_checkable
class Plant(Protocol):
    """Cable tensions and joint variables for held motor angles (see the module docstring)."""

    robot: Robot

    def tensions(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """motor_rad (N, 3) → (tensions_N (N, 3), q (N, 2) as (α_i, β_i) in rad)."""
        ...


def tensions_from_moments(robot: Robot, M_Nm: ArrayLike) -> FloatArray:
    """Cable tensions (N, 3) producing driving moments M (N, 2), PHYSICS.md §3.

    T_ij = T_pre,i + (2 / (3 r_i))·(−M_x sin φ_ij + M_y cos φ_ij), with the pretension
    T_pre,i chosen so the slackest cable of unit i carries ``robot.cables.min_tension``.
    """
    M = np.asarray(M_Nm, dtype=float)
    phi = robot.hole_angles
    r = robot.hole_radii[:, None]
    T = (2.0 / (3.0 * r)) * (-M[:, 0:1] * np.sin(phi) + M[:, 1:2] * np.cos(phi))
    return np.asarray(T + (robot.cables.min_tension - T.min(axis=1, keepdims=True)))


def moments_from_tensions(robot: Robot, tensions_N: ArrayLike) -> FloatArray:
    """Driving moments M_i = r_i Σ_j T_ij (−sin φ_ij, cos φ_ij), (N, 3) → (N, 2)."""
    T = np.asarray(tensions_N, dtype=float)
    phi = robot.hole_angles
    r = robot.hole_radii[:, None]
    return np.stack([(-r * T * np.sin(phi)).sum(axis=1), (r * T * np.cos(phi)).sum(axis=1)], -1)


def fd_stiffness(plant: Plant, motor_rad: FloatArray, step_rad: float = 1e-4) -> FloatArray:
    """∂T/∂θ (3N, 3N) of ``plant`` by central differences at ``motor_rad`` (N, 3).

    Row 3i + j is cable j of unit i's tension, column the same for the motor angle. A
    stateful plant (a warm start) is left at θ − step on its last column: call
    ``tensions(motor_rad)`` after it where that matters.
    """
    theta = np.asarray(motor_rad, dtype=float)
    n3 = theta.size
    K = np.zeros((n3, n3))
    for j in range(n3):
        e = np.zeros(n3)
        e[j] = step_rad
        tp = np.asarray(plant.tensions((theta.ravel() + e).reshape(theta.shape))[0], float)
        tm = np.asarray(plant.tensions((theta.ravel() - e).reshape(theta.shape))[0], float)
        K[:, j] = (tp - tm).ravel() / (2 * step_rad)
    return K


class KinematicPlant:
    """Testing plant: kinematics + free-space stiffness, nothing else (module docstring).

    The joint variables come from the motor angles through the driving-space map, less
    the stretch of the cables under their tensions (``kinematics.driving``, the map the
    loop's reading inverts). The bending moment a unit needs, K_i·(β_i/L_i)·(−sin α_i,
    cos α_i) = K_i/L_i·(−v_i, u_i), is carried by the cables of units i…N (PHYSICS.md §4,
    free space), so unit i's own cables carry M_i = m_i − m_(i+1); the slackest cable of
    each unit carries the minimum tension. For a given slackest cable per unit all of it
    is affine in (u, v), so each call is one linear solve, repeated if the slackest cable
    changed. ``delta_M_Nm`` (N, 2), settable at any time, is added to every M_i of the
    answer to imitate what a contact does to the readings (a test injection, not a contact
    model: the shape does not yield to it). The maps are built by probing
    :mod:`cathsense.kinematics`, so they cannot drift from it.
    """

    def __init__(self, robot: Robot, delta_M_Nm: ArrayLike | None = None) -> None:
        self.robot = robot
        n = robot.n_units
        self.delta_M_Nm = np.zeros((n, 2))
        if delta_M_Nm is not None:
            self.set_delta_M(delta_M_Nm)
        basis = np.eye(3 * n).reshape(3 * n, n, 3)
        uv_cols = uv_from_pulls(robot, pulls_from_motor_angles(robot, basis))  # (3N, N, 2)
        self._uv_of_theta = uv_cols.reshape(3 * n, 2 * n).T  # (2N, 3N)
        self._T_of_M = np.zeros((3 * n, 2 * n))
        for k in range(2 * n):
            e = np.zeros(2 * n)
            e[k] = 1.0
            self._T_of_M[:, k] = self._tensions_linear(e.reshape(n, 2)).ravel()
        self._T_of_uv = self._T_of_M @ self._M_of_uv()  # (3N, 2N), before the pretension
        # stretch: uv = A_θ·θ∘(1 + T/EA) − A_T·T (kinematics.driving, as the loop reads it)
        self._uv_of_T = uv_from_pulls(robot, cable_stretch(robot, basis)).reshape(3 * n, 2 * n).T
        self._inv_EA = 1.0 / robot.cables.axial_stiffness
        self._t_min = robot.cables.min_tension
        self._slackest = np.zeros(n, dtype=np.int64)  # per unit, from the last call

    def _tensions_linear(self, M: FloatArray) -> FloatArray:
        """The pretension-free part of tensions_from_moments, (N, 2) → (N, 3)."""
        phi = self.robot.hole_angles
        r = self.robot.hole_radii[:, None]
        return np.asarray((2.0 / (3.0 * r)) * (-M[:, 0:1] * np.sin(phi) + M[:, 1:2] * np.cos(phi)))

    def _M_of_uv(self) -> FloatArray:
        """Own-cable moments M_i = m_i − m_(i+1), m_i = K_i/L_i·(−v_i, u_i), as (2N, 2N)."""
        n = self.robot.n_units
        k = self.robot.bending_stiffness / self.robot.lengths
        m = np.zeros((2 * n, 2 * n))
        for i in range(n):
            m[2 * i, 2 * i + 1] = -k[i]
            m[2 * i + 1, 2 * i] = k[i]
        D = np.eye(2 * n)
        for i in range(n - 1):
            D[2 * i, 2 * i + 2] = D[2 * i + 1, 2 * i + 3] = -1.0
        return D @ m

    def set_delta_M(self, delta_M_Nm: ArrayLike) -> None:
        d = np.array(delta_M_Nm, dtype=float)
        if d.shape != (self.robot.n_units, 2) or not np.isfinite(d).all():
            raise ValueError(
                f"delta_M_Nm: expected finite values of shape ({self.robot.n_units}, 2), "
                f"got {d.shape}"
            )
        self.delta_M_Nm = d

    def tensions(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        n = self.robot.n_units
        th = np.asarray(motor_rad, dtype=float).reshape(3 * n)
        a = self._uv_of_theta @ th
        B = self._uv_of_theta * (th * self._inv_EA)[None, :] - self._uv_of_T  # uv = a + B·T
        C = self._T_of_uv
        for _ in range(3 * n + 1):  # the slackest cable per unit settles in a step or two
            # T = P·C·uv + t_min, P subtracting each unit's slackest cable from its three
            P = np.eye(3 * n)
            for i, j in enumerate(self._slackest):
                P[3 * i : 3 * i + 3, 3 * i + j] -= 1.0
            D = P @ C
            uv = np.linalg.solve(np.eye(2 * n) - B @ D, a + B @ np.full(3 * n, self._t_min))
            slackest = np.argmin((C @ uv).reshape(n, 3), axis=1)
            if np.array_equal(slackest, self._slackest):
                break
            self._slackest = slackest
        T_lin = C @ uv
        if self.delta_M_Nm.any():
            T_lin = T_lin + self._T_of_M @ self.delta_M_Nm.reshape(2 * n)
        T = T_lin.reshape(n, 3)
        T = T + (self._t_min - T.min(axis=1, keepdims=True))
        return T, q_from_uv(uv.reshape(n, 2))


PLANTS: dict[str, str] = {
    "kinematic": "cathsense.devices.robot.plant:KinematicPlant",
}


def register_plant(name: str, target: str) -> None:
    """Add a plant as "module:ClassName"; the class takes (robot, **options)."""
    if ":" not in target:
        raise ValueError(f"target: expected 'module:ClassName' (got {target!r})")
    PLANTS[name] = target


def make_plant(name: str, robot: Robot, **options: Any) -> Plant:
    """Construct the plant registered as ``name`` for ``robot``."""
    target = PLANTS.get(name)
    if target is None:
        raise ValueError(f"plant: unknown plant {name!r} (known: {', '.join(PLANTS)})")
    module, attr = target.split(":")
    plant: Plant = getattr(importlib.import_module(module), attr)(robot, **options)
    return plant


__all__ = [
    "PLANTS",
    "KinematicPlant",
    "Plant",
    "fd_stiffness",
    "make_plant",
    "moments_from_tensions",
    "register_plant",
    "tensions_from_moments",
]
