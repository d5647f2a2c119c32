"""Synthetic free sweeps with capstan friction (the plant of cathsense.estimation.friction)."""

from dataclasses import replace

import numpy as np

from cathsense.estimation.friction import plant_motor_tensions, stretch_tension
from cathsense.kinematics import cable_pulls, joints_from_pulls
from cathsense.kinematics.driving import cable_stretch
from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel


def scaled(robot: Robot, factors) -> Robot:
    """``robot`` with K_i scaled by factors (the truth the calibration must find)."""
    units = tuple(
        replace(u, youngs_modulus=u.youngs_modulus * f)
        for u, f in zip(robot.units, factors, strict=True)
    )
    return replace(robot, units=units)


def planar_sweep(n_units: int, planes_deg=(0, 60, 120, 180, 240, 300), per_leg=30, hi=60.0):
    """Back and forth in β (5° → hi → 5°) in several bending planes: q (T, N, 2)."""
    qs = []
    legs = np.concatenate([np.linspace(5, hi, per_leg), np.linspace(hi, 5, per_leg)])
    for a in np.radians(planes_deg):
        for b in np.radians(legs):
            q = np.zeros((n_units, 2))
            q[:, 0] = a + np.arange(n_units)
            q[:, 1] = b * np.linspace(1, 0.6, n_units)
            qs.append(q)
    return np.array(qs)


def free_log(robot_desc: Robot, robot_true: Robot, q, mu, noise=0.005, seed=1, common_shift_N=0.0):
    """Motor-side tensions (T, N, 3) of the true robot along q, capstan plant, noisy.

    common_shift_N: the end tensions of every unit shift together by ∓ this much while its
    β rises / falls, as on a motor-driven plant (the shift has no moment).
    Returns (T_motor, T_end, λ).
    """
    model = QuasiStaticModel(robot_true, min_tension=5.0)
    T_end = np.stack([model.tensions(x) for x in q])
    if common_shift_N:
        rising = np.sign(np.gradient(np.asarray(q)[..., 1], axis=0))  # (T, N)
        T_end = T_end - common_shift_N * rising[..., None]
    T_m, lam = plant_motor_tensions(robot_desc, q, T_end, mu)
    rng = np.random.default_rng(seed)
    return T_m * (1 + rng.normal(0, noise, T_m.shape)), T_end, lam


def q_read(robot: Robot, q, T_motor, T_end):
    """q as the runtime reads it: from the motor angles that hold q with the two-segment
    stretch (T_motor outside, T_end inside), read with T_motor alone. (T, N, 2)."""
    s = cable_pulls(robot, q) + cable_stretch(robot, stretch_tension(robot, T_motor, T_end))
    return joints_from_pulls(robot, s - cable_stretch(robot, T_motor))
