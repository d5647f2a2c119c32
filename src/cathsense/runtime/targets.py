"""From the master's input to the motor set-points: clutch, IK, limits, rate limit, θ(q).

- **Clutch.** Motion is relative to the master pose at engagement (the anchor) ×
  ``motion_scale``; re-engaging (clutch, unit or mode change) re-anchors.
- **Joint mode** moves the selected unit's (α, β); **task mode** a tip target through IK
  at ``ik_period_s``.
- **Limits.** β ≤ β_max − margin; the command q_cmd follows q_target at most at
  ``max_joint_speed_rad_s`` in (u, v).
- **Set-points.** θ = motor_angles(q_cmd, T_free(q_cmd)): cable-stretch compensated with
  the free-space tensions of the set-point model (:class:`SetpointMap`, a fast exact form).
- **Resume after a reset.** The robot holds its present motor angles; the command resumes
  from the q whose set-point they are (:meth:`Targets.resume_from`), and what θ(q) cannot
  reach fades out at ``RESET_OFFSET_RATE_RAD_S``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from cathsense.devices.master.base import MasterInput
from cathsense.kinematics import (
    cable_stretch,
    forward,
    inverse,
    motor_angles,
    pulls_from_uv,
    q_from_uv,
    uv_from_q,
)
from cathsense.robot import Robot
from cathsense.runtime.safety import SafetyConfig
from cathsense.statics import QuasiStaticModel
from cathsense.statics.quasistatic import cumulative_to_unit
from cathsense.util.types import FloatArray

# After a reset the held motor angles' remainder fades at this rate: 20 µrad per 1 ms tick
# is k_p·δ ≈ 2 mN·m of the sim drive's position loop (≈ 0.4 N of cable tension).
RESET_OFFSET_RATE_RAD_S = 0.02
#: the most periods one tick's command moves after a late tick (a stall is not caught up)
MAX_CATCHUP_PERIODS = 5


def setpoint_model(robot: Robot, pretension_N: float) -> QuasiStaticModel:
    """The model behind the motor set-points, with the loop's pretension policy."""
    return QuasiStaticModel(robot, min_tension=max(robot.cables.min_tension, pretension_N))


class SetpointMap:
    """θ(q) = motor_angles(q, T_free(q)) of ``model`` as two linear maps in (u, v).

    In free space without gravity both the cable pulls and the tension differences the
    balance needs are linear in (u, v) (PHYSICS.md §2–4); only the pretension policy
    (T = D − min_j D + T_min per unit) is not. So θ = P·uv + c ⊙ T with P, D (3N, 2N)
    and c (N, 3) the stretch per newton in motor radians: ~5 µs instead of ~100 µs
    through the general functions, equal to them to rounding. ``None`` from
    :meth:`build` when the model has loads (gravity): then the general path is used.
    """

    def __init__(self, robot: Robot, model: QuasiStaticModel) -> None:
        n = robot.n_units
        ppr = robot.actuation.pull_per_rad
        basis = np.eye(2 * n).reshape(2 * n, n, 2)  # unit vectors in uv
        self._P = np.ascontiguousarray((pulls_from_uv(robot, basis) / ppr).reshape(2 * n, 3 * n).T)
        k = (robot.bending_stiffness / robot.lengths)[:, None]
        M = cumulative_to_unit(k * np.stack([-basis[..., 1], basis[..., 0]], axis=-1))
        phi = robot.hole_angles
        dirs = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)  # (N, 3, 2)
        diff = (2.0 / (3.0 * robot.hole_radii))[:, None] * np.einsum("njc,...nc->...nj", dirs, M)
        self._D = np.ascontiguousarray(diff.reshape(2 * n, 3 * n).T)
        self._c = np.ascontiguousarray(cable_stretch(robot, np.ones((n, 3))) / ppr, float)
        self._e = float(1.0 / robot.cables.axial_stiffness)  # strain per N of tension
        t_min = robot.cables.min_tension if model.min_tension is None else model.min_tension
        self._t_min = float(t_min)
        self._n = n

    @classmethod
    def build(cls, robot: Robot, model: QuasiStaticModel) -> SetpointMap | None:
        return None if model.all_loads() else cls(robot, model)

    def __call__(self, q: FloatArray) -> FloatArray:
        """Motor angles (N, 3) for joint variables q (N, 2)."""
        theta = np.empty((self._n, 3))
        _setpoint_angles(
            np.ascontiguousarray(q, dtype=np.float64), self._P, self._D, self._c, self._e,
            self._t_min, theta,
        )  # fmt: skip
        return theta


@njit(cache=True)
def _limited_q(uv: FloatArray, beta_lim: FloatArray, q: FloatArray) -> None:
    """q (N, 2) = q_from_uv(Targets.limit_uv(uv)), compiled (the tick's few units)."""
    for i in range(uv.shape[0]):
        u, v = uv[i, 0], uv[i, 1]
        s = min(1.0, beta_lim[i] / max(math.hypot(u, v), 1e-300))
        u, v = u * s, v * s
        beta = math.hypot(u, v)
        q[i, 0] = math.atan2(v, u) if beta > 0.0 else 0.0
        q[i, 1] = beta


@njit(cache=True)
def _rate_limited(
    q_cmd: FloatArray, q_target: FloatArray, step: float, beta_lim: FloatArray, q: FloatArray
) -> float:
    """Targets.step's move, compiled: q (N, 2) = q_cmd moved towards q_target in (u, v)
    by at most ``step`` (the largest unit's distance scaled to it), joint-limited.
    Returns that largest distance (NaN if any is: then q is not to be used)."""
    n = q_cmd.shape[0]
    cur = np.empty((n, 2))
    d = np.empty((n, 2))
    norm, nan = 0.0, False
    for i in range(n):
        cur[i, 0] = q_cmd[i, 1] * math.cos(q_cmd[i, 0])
        cur[i, 1] = q_cmd[i, 1] * math.sin(q_cmd[i, 0])
        d[i, 0] = q_target[i, 1] * math.cos(q_target[i, 0]) - cur[i, 0]
        d[i, 1] = q_target[i, 1] * math.sin(q_target[i, 0]) - cur[i, 1]
        h = math.hypot(d[i, 0], d[i, 1])
        nan = nan or h != h
        norm = max(norm, h)
    if nan:
        return math.nan
    f = step / norm if norm > step else 1.0
    for i in range(n):
        cur[i, 0] += d[i, 0] * f
        cur[i, 1] += d[i, 1] * f
    _limited_q(cur, beta_lim, q)
    return norm


@njit(cache=True)
def _setpoint_angles(
    q: FloatArray,
    P: FloatArray,
    D: FloatArray,
    c: FloatArray,
    e: float,
    t_min: float,
    theta: FloatArray,
) -> None:
    """SetpointMap's θ = (P·uv + c ⊙ T) / (1 + e·T), T = D·uv − min_j(D·uv) + T_min per
    unit, compiled (a tick's set-point: ~20 µs of numpy calls for a few dot products)."""
    n = q.shape[0]
    x = np.empty(2 * n)
    for i in range(n):
        x[2 * i] = q[i, 1] * math.cos(q[i, 0])
        x[2 * i + 1] = q[i, 1] * math.sin(q[i, 0])
    d = np.empty(3)
    for i in range(n):
        for j in range(3):
            acc = 0.0
            for k in range(2 * n):
                acc += D[3 * i + j, k] * x[k]
            d[j] = acc
        d_min = min(d[0], min(d[1], d[2]))
        for j in range(3):
            T = d[j] - d_min + t_min
            acc = 0.0
            for k in range(2 * n):
                acc += P[3 * i + j, k] * x[k]
            # the wound length w solves s = w − (ℓ_free − w)·T/EA (kinematics.driving)
            theta[i, j] = (acc + c[i, j] * T) / (1.0 + e * T)


class Targets:
    """The command side of the loop (see the module docstring).

    q_target (N, 2): where the operator wants the robot; q_cmd (N, 2): the rate-limited
    command whose set-point is sent. Both are replaced, never changed in place (the same
    object means the same set-point).
    """

    def __init__(
        self,
        robot: Robot,
        safety: SafetyConfig,
        model: QuasiStaticModel,
        *,
        period_s: float,
        ik_period_s: float,
    ) -> None:
        self.robot = robot
        self.safety = safety
        self._model = model
        self._map = SetpointMap.build(robot, model)
        self._dt = period_s
        self._ik_period_s = ik_period_s
        self._n = robot.n_units
        self._beta_lim = np.maximum(robot.beta_max - safety.beta_margin_rad, 0.0)
        # load (or compile) the step's kernels now, not at the first tick that moves
        z = np.zeros((self._n, 2))
        _rate_limited(z, z, 0.0, self._beta_lim, z.copy())
        self.q_target = np.zeros((self._n, 2))
        self.q_cmd = self.q_target
        self._anchor: tuple[Any, ...] | None = None
        self._anchor_key: tuple[Any, ...] | None = None
        self.target_done = False  # the last input's target is in q_target
        self._cmd_reached: FloatArray | None = None  # the q_target that q_cmd has reached
        self._ik_t = -math.inf
        self._sp_q: FloatArray | None = None
        self._sp_theta: FloatArray | None = None
        self._sp_q_obj: FloatArray | None = None
        self._sp_finite = True
        self._offset: FloatArray | None = None  # set-point offset (N, 3) after a reset

    def start(self, q0: FloatArray) -> None:
        """Start holding q0 (N, 2)."""
        self.q_target = q0.copy()
        self.q_cmd = q0.copy()

    # -- master → q_target ---------------------------------------------------------------
    def update(self, inp: MasterInput, t: float) -> None:
        """Apply one master input to q_target (clutch, anchor, IK, limits)."""
        n, scale = self._n, self.safety.motion_scale
        key = (inp.mode, inp.selected_unit, inp.clutch)
        self.target_done = inp.mode == "joint"  # task mode: IK iterates on every call
        if inp.selected_unit >= n:
            return
        if not inp.clutch:
            self._anchor = None
            self._anchor_key = key
            return
        if self._anchor is None or key != self._anchor_key:
            self.target_done = False  # the next tick applies the motion from the anchor
            # (re-)engage: motion from here on is relative to this master pose
            self._anchor_key = key
            if inp.mode == "joint":
                assert inp.joint_target is not None
                self._anchor = (_uv(inp.joint_target), uv_from_q(self.q_target)[inp.selected_unit])
            else:
                assert inp.tip_target_m is not None
                tip = forward(self.robot, self.q_target)[-1, :3, 3]
                self._anchor = (np.array(inp.tip_target_m), tip)
            return
        if inp.mode == "joint":
            assert inp.joint_target is not None
            m0, r0 = self._anchor
            uv = r0 + scale * (_uv(inp.joint_target) - m0)
            uv_all = uv_from_q(self.q_target)
            uv_all[inp.selected_unit] = uv
            self.q_target = np.empty_like(uv_all)
            _limited_q(uv_all, self._beta_lim, self.q_target)  # q_from_uv(limit_uv(uv_all))
        else:
            assert inp.tip_target_m is not None
            if t - self._ik_t < self._ik_period_s:
                return
            self._ik_t = t
            m0, p0 = self._anchor
            goal = p0 + scale * (np.asarray(inp.tip_target_m) - m0)
            res = inverse(self.robot, goal, q0=self.q_target, max_iter=15, restarts=0)
            q = np.asarray(res.q)
            if np.all(np.isfinite(q)):
                self.q_target = q_from_uv(self.limit_uv(uv_from_q(q)))

    def limit_uv(self, uv: FloatArray) -> FloatArray:
        """uv (N, 2) scaled back into the joint limit β ≤ β_max − margin."""
        beta = np.hypot(uv[:, 0], uv[:, 1])
        s = np.minimum(1.0, self._beta_lim / np.maximum(beta, 1e-300))
        return uv * s[:, None]

    # -- q_target → q_cmd → θ ------------------------------------------------------------
    def step(self, elapsed_s: float | None = None) -> None:
        """Move q_cmd towards q_target at the speed limit over ``elapsed_s`` since the last
        tick (default one period), capped at MAX_CATCHUP_PERIODS periods: a loop made late
        by a busy machine moves the robot at the commanded speed, and a stall never turns
        into a jump."""
        if self.q_target is self._cmd_reached:
            return
        dt = (
            self._dt
            if elapsed_s is None
            else min(max(elapsed_s, 0.0), MAX_CATCHUP_PERIODS * self._dt)
        )
        step = self.safety.max_joint_speed_rad_s * dt
        q_new = np.empty_like(self.q_cmd)
        norm = _rate_limited(self.q_cmd, self.q_target, step, self._beta_lim, q_new)
        if not norm > step:  # reached: nothing to do until the target changes (a new array)
            self._cmd_reached = self.q_target
        if norm > 0:
            self.q_cmd = q_new

    def warm(self) -> None:
        """Meet the compiled moves once (Runtime.open: no kernel is first met inside the
        loop, where loading it stalls a tick), q_cmd unchanged."""
        q = np.empty_like(self.q_cmd)
        _limited_q(uv_from_q(self.q_cmd), self._beta_lim, q)
        _rate_limited(self.q_cmd, self.q_cmd, 0.0, self._beta_lim, q)
        self.theta_for(self.q_cmd)

    def theta_for(self, q: FloatArray) -> FloatArray:
        """The set-point θ (N, 3) of the command q (N, 2)."""
        sp = self._map
        return motor_angles(self.robot, q, self._model.tensions(q)) if sp is None else sp(q)

    def setpoint(self) -> tuple[FloatArray | None, bool]:
        """(θ (N, 3) to send, or None if non-finite; whether θ(q_cmd) is new)."""
        q = self.q_cmd
        new = False
        if q is self._sp_q_obj or (self._sp_q is not None and np.array_equal(q, self._sp_q)):
            assert self._sp_theta is not None
            theta, finite = self._sp_theta, self._sp_finite
        else:
            theta = self.theta_for(q)
            # a sum is non-finite if any element is (or on overflow: refused, safe side)
            finite = math.isfinite(float(theta.sum()))
            self._sp_q, self._sp_theta, self._sp_finite = q.copy(), theta, finite
            new = finite
        self._sp_q_obj = q
        if not finite:
            return None, False
        off = self._offset
        if off is not None:  # after a reset: fade the held angles' remainder out
            theta = theta + off
            step = RESET_OFFSET_RATE_RAD_S * self._dt
            off = off - np.clip(off, -step, step)
            self._offset = off if np.any(off) else None
        return theta, new

    # -- reset ---------------------------------------------------------------------------
    def resume_from(self, theta: FloatArray, q_meas: FloatArray) -> None:
        """Hold the present motor angles θ (N, 3) and resume commanding from there.

        Not from the measured q: in contact the robot is deflected, and θ(q_measured) lies
        tens of mrad away, a step the drive's position loop answers with a saturated
        torque (a ~90 N pull). The command becomes the q whose set-point is closest to θ;
        the remainder (each unit's common mode) is an offset that fades out.
        """
        q = self._command_for(theta, q_meas)
        self.q_target, self.q_cmd = q.copy(), q.copy()
        self._anchor = None
        self.target_done = False
        th_q = self.theta_for(q)
        self._sp_q, self._sp_theta = q.copy(), th_q
        self._sp_finite = bool(np.all(np.isfinite(th_q)))
        self._sp_q_obj = None
        self._offset = theta - th_q if self._sp_finite else None

    def _command_for(self, theta: FloatArray, q0: FloatArray) -> FloatArray:
        """The command q (N, 2) whose set-point is closest to θ (N, 3) in least squares
        (Gauss–Newton in (u, v) from q0; θ(q) is nearly linear there, so a few steps)."""
        uv = uv_from_q(q0).ravel()
        eps = 1e-6
        for _ in range(8):
            th = self.theta_for(q_from_uv(uv.reshape(-1, 2))).ravel()
            J = np.empty((th.size, uv.size))
            for k in range(uv.size):
                d = uv.copy()
                d[k] += eps
                J[:, k] = (self.theta_for(q_from_uv(d.reshape(-1, 2))).ravel() - th) / eps
            step, *_ = np.linalg.lstsq(J, theta.ravel() - th, rcond=None)
            if not np.all(np.isfinite(step)):
                break
            uv = uv + step
            if float(np.max(np.abs(step))) < 1e-12:
                break
        q = q_from_uv(self.limit_uv(uv.reshape(-1, 2)))
        return q if np.all(np.isfinite(q)) else q0.copy()


def _uv(joint: tuple[float, float]) -> FloatArray:
    a, b = joint
    return np.array([b * math.cos(a), b * math.sin(a)])


__all__ = [
    "RESET_OFFSET_RATE_RAD_S",
    "SetpointMap",
    "Targets",
    "setpoint_model",
]
