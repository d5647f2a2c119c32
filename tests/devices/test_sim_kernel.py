"""The sim backend's compiled motor step against the numpy step it replaced.

:class:`NumpySimRobot` is the backend with the step as it was written in numpy (the load
carried on in the motor angles, θ_ref's profile, the exact step, the 16 pieces on a
regime change); the compiled one (``_sim_kernel.motor_step``) must follow it to rounding
through saturation, reversals, stops and sticking.
"""

from __future__ import annotations

import numpy as np
import pytest

from cathsense.devices.robot.sim import SimRobot
from cathsense.kinematics import motor_angles
from cathsense.robot import load_robot

ROBOT = load_robot("article-3unit")
CARRY_MAX_RAD = 1e-2  # sim.py's


class NumpySimRobot(SimRobot):
    """The backend with its step in numpy (the reference)."""

    def _step(self) -> None:
        m = self.motor
        if self._steps % self._plant_every == 0:
            self._take_answer()
        act = self.robot.actuation
        d_th = np.clip((self._theta - self._theta_a).ravel(), -CARRY_MAX_RAD, CARRY_MAX_RAD)
        carried = self._T_a + (self._K @ d_th).reshape(self._theta.shape)
        self._tau_load = np.asarray(act.torque_from_tension(carried))
        load_rate = np.asarray(
            act.torque_from_tension((self._K @ self._omega.ravel()).reshape(self._omega.shape))
        )
        ref0 = self._ref_p
        if self._profiling:
            step = np.maximum(self._rate * self.dt_s, 1e-15)
            d = self._ref - self._ref_p
            if np.all(np.abs(d) <= step * (1 + 1e-9)):
                self._ref_p = self._ref.copy()
                self._profiling = False
            else:
                self._ref_p = self._ref_p + np.clip(d, -step, step)
        ref = self._ref_p
        if not self._ramp:
            ref0 = ref
        v_ref = (ref - ref0) / self.dt_s
        th, om, tau_int = self._substeps(ref0, v_ref, load_rate)
        self._theta, self._omega = th, om
        if self._int_s >= m.torque_average_s * (1 - 1e-9):
            self._tau_int, self._int_s = np.zeros_like(th), 0.0
        self._tau_int = self._tau_int + tau_int
        self._int_s += self.dt_s
        self._steps += 1
        self._t += self.dt_s

    def _substeps(
        self, ref0: np.ndarray, v_ref: np.ndarray, load_rate: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.motor
        kp, kd, J = m.kp_Nm_per_rad, m.kd_Nm_s_per_rad, m.inertia_kg_m2
        c = self._sub_coef
        Pl, Gl, G1l, Il = c[0:4].reshape(2, 2), c[4:6], c[6:8], c[8:16].reshape(2, 4)
        Ps01, Ps11, Gs = c[16], c[17], c[18:20]
        # one piece is the whole step unless a regime changes (as the exact step's maps)
        n = self._sub if self._needs_split(ref0, v_ref, load_rate) else 1
        if n == 1:
            Pl, Gl, G1l, Il, Ps01, Ps11, Gs = self._whole_step_maps()
        h = self.dt_s / n
        th, om = self._theta, self._omega
        tau_int = np.zeros_like(th)
        load0 = self._tau_load
        u1 = (kp * v_ref - load_rate) / J
        for k in range(n):
            ref = ref0 + v_ref * (k * h)
            load = load0 + load_rate * (k * h)
            tau_pd = kp * (ref - th) - kd * om
            sat = np.abs(tau_pd) > m.torque_limit_Nm
            tau = np.clip(tau_pd, -m.torque_limit_Nm, m.torque_limit_Nm)
            net = tau - load
            rest = np.abs(om) <= 1e-9
            stuck = rest & (np.abs(net) <= m.coulomb_Nm * (1 + 1e-6)) & (m.coulomb_Nm > 0)
            s = np.where(rest, np.where(stuck, 0.0, np.sign(net)), np.sign(om))
            fr = m.coulomb_Nm * s
            u_l = (kp * ref - load - fr) / J
            u_s = (tau - load - load_rate * (0.5 * h) - fr) / J
            th_l = Pl[0, 0] * th + Pl[0, 1] * om + Gl[0] * u_l + G1l[0] * u1
            om_l = Pl[1, 0] * th + Pl[1, 1] * om + Gl[1] * u_l + G1l[1] * u1
            th_s = th + Ps01 * om + Gs[0] * u_s
            om_s = Ps11 * om + Gs[1] * u_s
            th_n, om_n = np.where(sat, th_s, th_l), np.where(sat, om_s, om_l)
            i_th = Il[0, 0] * th + Il[0, 1] * om + Il[0, 2] * u_l + Il[0, 3] * u1
            i_om = Il[1, 0] * th + Il[1, 1] * om + Il[1, 2] * u_l + Il[1, 3] * u1
            i_th = np.where(stuck, th * h, i_th)
            i_om = np.where(stuck, 0.0, i_om)
            i_ref = ref * h + 0.5 * v_ref * h * h
            i_lin = kp * (i_ref - i_th) - kd * i_om
            tau_int = tau_int + np.where(sat, tau * h, i_lin)
            crossed = (s != 0) & (np.sign(om_n) != s) & (m.coulomb_Nm > 0)
            om_n = np.where(crossed, 0.0, om_n)
            th, om = np.where(stuck, th, th_n), np.where(stuck, 0.0, om_n)
        self.split_steps += n > 1
        return th, om, tau_int

    def _whole_step_maps(self) -> tuple:
        f = self._fast  # Φ row 0, Γ₀[0], Γ₁[0], Φ row 1, Γ₀[1], Γ₁[1], ∫ rows
        Pl = np.array([[f[0], f[1]], [f[4], f[5]]])
        return Pl, f[[2, 6]], f[[3, 7]], f[8:16].reshape(2, 4), np.nan, np.nan, [np.nan] * 2

    def _needs_split(self, ref0: np.ndarray, v_ref: np.ndarray, load_rate: np.ndarray) -> bool:
        """Whether the exact step's conditions fail (a saturation, reversal, stop or a
        stuck motor pulled loose within it): the numpy step then took the pieces."""
        m = self.motor
        kp, kd, lim, tc = m.kp_Nm_per_rad, m.kd_Nm_s_per_rad, m.torque_limit_Nm, m.coulomb_Nm
        th0, om0, load = self._theta, self._omega, self._tau_load
        tau_pd = kp * (ref0 - th0) - kd * om0
        if np.any(np.abs(tau_pd) > lim):
            return True
        net = tau_pd - load
        rest = np.abs(om0) <= 1e-9
        stuck = (tc > 0) & rest & (np.abs(net) <= tc * (1 + 1e-6))
        s = np.where(rest, np.where(net == 0, 0.0, np.sign(net)), np.sign(om0))
        f = self._fast
        u0 = (kp * ref0 - load - tc * s) / m.inertia_kg_m2
        u1 = (kp * v_ref - load_rate) / m.inertia_kg_m2
        th = np.where(stuck, th0, f[0] * th0 + f[1] * om0 + f[2] * u0 + f[3] * u1)
        om = np.where(stuck, 0.0, f[4] * th0 + f[5] * om0 + f[6] * u0 + f[7] * u1)
        moving = ~stuck & (tc > 0) & (s != 0)
        if np.any(moving & ((om == 0) | (np.sign(om) != s))):
            return True
        tau_end = kp * (ref0 + v_ref * self.dt_s - th) - kd * om
        if np.any(np.abs(tau_end) > lim):
            return True
        loose = np.abs(tau_end - load - load_rate * self.dt_s) > tc * (1 + 1e-6)
        return bool(np.any(stuck & loose))


def _pair(**kw: object) -> tuple[SimRobot, SimRobot]:
    out = []
    for cls in (SimRobot, NumpySimRobot):
        b = cls(ROBOT, plant="kinematic", clock=None, seed=3, **kw)  # type: ignore[arg-type]
        b.open()
        b.enable()
        out.append(b)
    return out[0], out[1]


@pytest.mark.parametrize("coulomb", [0.0, 5e-4, 5e-3])
def test_compiled_step_follows_the_numpy_step(coulomb: float) -> None:
    from cathsense.devices.robot.sim import MotorModel

    motor = MotorModel.from_drive(ROBOT.drive, coulomb_Nm=coulomb, max_speed_rad_s=40.0)
    fast, ref = _pair(motor=motor, dt_s=5e-4, plant_period_s=2e-3)
    q0 = np.radians([[0.0, 20.0], [90.0, 30.0], [45.0, 40.0]])
    rng = np.random.default_rng(1)
    q = q0.copy()
    for k in range(300):
        if k % 50 == 0:  # a jump (saturates the torque), then a stream, then a rest
            q = q0 + np.radians(rng.uniform(-15, 15, q0.shape))
        elif k % 50 < 30:
            q = q + np.radians(rng.uniform(-0.3, 0.3, q0.shape))
        if k % 50 < 30:
            theta = motor_angles(ROBOT, q)
            fast.command(theta)
            ref.command(theta)
        fast.advance(1e-3)
        ref.advance(1e-3)
        a, b = fast.read(), ref.read()
        np.testing.assert_allclose(a.position_rad, b.position_rad, rtol=0, atol=1e-10)
        np.testing.assert_allclose(a.torque_Nm, b.torque_Nm, rtol=0, atol=1.5e-3)
    assert fast.split_steps == ref.split_steps > 0
    np.testing.assert_allclose(fast._omega, ref._omega, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(fast._tau_int, ref._tau_int, rtol=1e-9, atol=1e-12)
