"""Shooting solves of the three holds (tensions, joints, motors), warm-startable.

Usage::

    sim = Simulator(load_robot("article-3unit"))
    res = sim.solve_joints(q, loads=(PointLoad(2, 0.5, force=(0, 0.2, 0)),))
    res.tensions_N, res.q, res.loads[0].torque_about_unit_base_Nm

A Simulator remembers, per hold, the last solution and its Newton Jacobian: the next solve
of a slowly moving robot starts from both (Broyden-updated), which is what makes it fast.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Protocol

import numpy as np

from cathsense.kinematics import arc_points, cable_pulls, forward, joints_from_pulls
from cathsense.robot import Robot
from cathsense.sim import model as mdl
from cathsense.sim.friction import CableParams, solve_with_friction
from cathsense.sim.loads import Obstacle, PointLoad, build_grid, obstacle_rows, pack_loads
from cathsense.sim.newton import NewtonOutcome, newton_broyden
from cathsense.sim.post import build_result, node_weights
from cathsense.sim.problem import MODES, Problem, kernel_params
from cathsense.sim.results import (
    ContactState,
    ConvergenceError,
    FrictionState,
    ImpossibleRequestError,
    SimResult,
)
from cathsense.sim.rod import NB
from cathsense.sim.shoot import jacobian, residual
from cathsense.statics import QuasiStaticModel, driving_moments, joints_from_tensions
from cathsense.util.types import FloatArray

PreviousContact = SimResult | ContactState | None
_SLACK_ITER = 12  # secant steps on the slack cables' take-up
_SLACK_TOL_N = 1e-6  # a slack cable's |T| at the solution


class ShootingJacobian(Protocol):
    """The finite-difference Jacobian (n, n) of a shooting residual at x (n,)."""

    def __call__(self, x: FloatArray, central: bool = False, h: float = 1e-7) -> FloatArray: ...


class Simulator:
    """Cosserat-rod reference model of one robot (see :mod:`cathsense.sim.rod`)."""

    def __init__(self, robot: Robot, options: mdl.SimOptions | None = None) -> None:
        self.robot = robot
        self.options = options or mdl.SimOptions()
        self.kp = kernel_params(robot, self.options)
        self._warm: dict[int, tuple[FloatArray, FloatArray]] = {}
        self.last_problem: Problem | None = None

    # --- public holds ---------------------------------------------------------------------

    def solve_tensions(
        self,
        tensions_N: FloatArray,
        loads: tuple[PointLoad, ...] = (),
        obstacles: tuple[Obstacle, ...] = (),
        warm: bool = True,
        previous_contact: PreviousContact = None,
    ) -> SimResult:
        """Shape under given cable tensions (N, 3) in N.

        previous_contact (every hold): the last result (or its ``contact_state``), the history
        obstacle friction acts on; None: the contacts were just made, no friction yet.
        """
        T = self._check_tensions(tensions_N)
        prob = self._problem(0, loads, obstacles, Tg=T, previous_contact=previous_contact)
        q_guess = joints_from_tensions(self.robot, T)
        return self._run(prob, lambda: self._guess(prob, q_guess, None), warm)

    def solve_joints(
        self,
        q: FloatArray,
        loads: tuple[PointLoad, ...] = (),
        obstacles: tuple[Obstacle, ...] = (),
        warm: bool = True,
        common_mode_N: FloatArray | None = None,
        previous_contact: PreviousContact = None,
    ) -> SimResult:
        """Tensions holding each unit's end disk at q (N, 2) = (α_i, β_i) rad.

        The common mode follows the pretension policy (each unit's slackest cable at
        robot.cables.min_tension) unless ``common_mode_N`` (N,) gives Σ_j T_ij per unit.
        """
        q = self._check_q(q)
        up = self.kp.up.copy()
        if common_mode_N is not None:
            cm = np.asarray(common_mode_N, float).reshape(-1)
            if cm.shape != (self.robot.n_units,) or not np.all(np.isfinite(cm)):
                raise ValueError(f"common_mode_N: expected {self.robot.n_units} finite values")
            up[:, 7] = cm
        uv = q[:, 1:2] * np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], axis=1)
        prob = self._problem(
            1, loads, obstacles, target=uv, up=up, previous_contact=previous_contact
        )
        res = self._run(
            prob, lambda: self._guess(prob, q, QuasiStaticModel(self.robot).free_moments(q)), warm
        )
        neg = np.argwhere(res.tensions_N < 0.0)
        if neg.size:
            i, j = neg[0]
            raise ImpossibleRequestError(
                f"joints hold: cable {j + 1} of unit {i + 1} would need a negative tension "
                f"({res.tensions_N[i, j]:.4g} N); raise common_mode_N"
            )
        return res

    def solve_motors(
        self,
        motor_rad: FloatArray,
        loads: tuple[PointLoad, ...] = (),
        obstacles: tuple[Obstacle, ...] = (),
        warm: bool = True,
        previous: FrictionState | None = None,
        previous_contact: PreviousContact = None,
        allow_slack: bool = False,
    ) -> SimResult:
        """Elastic cables, motor angles (N, 3) rad held (0 = straight robot, slack cables).

        With cable friction (SimOptions.friction_mu_*) the plant is stateful: pass the last
        result's ``friction`` as ``previous`` (see :mod:`cathsense.sim.friction`); None means
        the cables were just reeled in (all sliding towards the motors).

        allow_slack: a cable the angles leave slack carries no tension (a plant), instead of
        ImpossibleRequestError (a reference case that must be feasible). It is solved as
        the cable just taut: its motor angle is raised until its tension is zero (a slack
        cable's extra length does nothing), so the result holds T ≥ 0.
        """
        th = np.asarray(motor_rad, float)
        N = self.robot.n_units
        if th.shape != (N, 3) or not np.all(np.isfinite(th)):
            raise ValueError(f"motor_rad: expected ({N}, 3) finite values, got {th.shape}")

        def solve(angles: FloatArray) -> SimResult:
            return self._motors(angles, loads, obstacles, warm, previous, previous_contact)

        if allow_slack:
            return self._solve_slack(th, solve)
        res = solve(th)
        neg = np.argwhere(res.tensions_N < 0.0)
        if neg.size:
            i, j = neg[0]
            raise ImpossibleRequestError(
                f"motors hold: cable {j + 1} of unit {i + 1} is slack (would need "
                f"{res.tensions_N[i, j]:.4g} N, a push); increase its motor angle"
            )
        return res

    def _motors(
        self,
        th: FloatArray,
        loads: tuple[PointLoad, ...],
        obstacles: tuple[Obstacle, ...],
        warm: bool,
        previous: FrictionState | None,
        previous_contact: PreviousContact,
    ) -> SimResult:
        """The motors hold at angles th (N, 3), tensions of either sign."""
        N = self.robot.n_units
        pulls = th * self.robot.actuation.pull_per_rad
        mot = np.zeros((N, 3, 4))
        mot[:, :, 0] = self.kp.free_length - pulls
        mot[:, :, 1] = 1.0  # sliding towards the motor: frictionless when μ = 0
        mot[:, :, 3] = self.options.shaft_wrap_rad
        if np.any(mot[:, :, 0] <= 0):
            raise ImpossibleRequestError("motor_rad: a motor reels in more than the cable's length")
        prob = self._problem(2, loads, obstacles, mot=mot, previous_contact=previous_contact)

        def guess() -> FloatArray:
            q_guess = joints_from_pulls(self.robot, pulls)
            stretch = pulls - cable_pulls(self.robot, q_guess)
            T0 = np.maximum(self.kp.sc[3] * stretch / mot[:, :, 0], 0.0)
            x0 = self._guess(prob, q_guess, None)
            x0[6:] = T0.reshape(-1) / self.kp.sc[0]
            return x0

        if self.options.friction:
            cable = CableParams(float(self.kp.sc[3]), float(self.kp.sc[4]), self.options)
            res = solve_with_friction(
                self._run, cable, self.robot.n_units, prob, guess, warm, previous
            )
        else:
            res = self._run(prob, guess, warm)
        return res

    def _solve_slack(self, th: FloatArray, solve: Callable[[FloatArray], SimResult]) -> SimResult:
        """solve_motors with slack cables taken up (see there): the complementarity
        Δθ ≥ 0, T ≥ 0, Δθ·T = 0 per cable, by secant steps on the slack ones' Δθ.
        solve(angles): the motors hold at angles (N, 3), tensions of either sign."""
        ppr = self.robot.actuation.pull_per_rad
        # a cable alone: T = EA/ℓ · Δθ·ρ; the rod in series makes it softer, so the secant
        # starts from this slope and only ever grows the take-up where T is still < 0
        k_cable = self.kp.sc[3] / self.kp.free_length * ppr  # N per rad, (N, 3)
        extra = np.zeros_like(th)
        last: tuple[FloatArray, FloatArray] | None = None  # (extra, T) of the last solve
        for _ in range(_SLACK_ITER):
            res = solve(th + extra)
            T = res.tensions_N
            slack = (T < 0.0) | (extra > 0.0)
            if not np.any(slack) or np.all(np.abs(T[slack]) <= _SLACK_TOL_N):
                break
            k = k_cable
            if last is not None:
                dx, dT = extra - last[0], T - last[1]
                ok = (np.abs(dx) > 1e-12) & (dT / np.where(np.abs(dx) > 1e-12, dx, 1.0) > 0)
                k = np.where(ok, dT / np.where(ok, dx, 1.0), k_cable)
            last = (extra.copy(), T.copy())
            extra = np.where(slack, np.maximum(extra - T / k, 0.0), 0.0)
        else:
            raise ConvergenceError("motors, slack cables", float(np.max(np.abs(T))), _SLACK_ITER)
        T = np.where(extra > 0.0, 0.0, np.maximum(res.tensions_N, 0.0))
        return replace(res, tensions_N=T, M_Nm=driving_moments(self.robot, T))

    def forget(self) -> None:
        """Drop the warm-start memory (the next solve is cold)."""
        self._warm.clear()

    # --- internals ------------------------------------------------------------------------

    def _check_tensions(self, tensions_N: FloatArray) -> FloatArray:
        T = np.asarray(tensions_N, float)
        N = self.robot.n_units
        if T.shape != (N, 3):
            raise ValueError(f"tensions_N: expected shape ({N}, 3), got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("tensions_N: contains a non-finite value")
        if np.any(T < 0):
            i, j = np.argwhere(T < 0)[0]
            raise ImpossibleRequestError(
                f"tensions_N[{i}][{j}] = {T[i, j]:.4g} N: cables can only pull (T >= 0)"
            )
        return T

    def _check_q(self, q: FloatArray) -> FloatArray:
        q = np.asarray(q, float)
        N = self.robot.n_units
        if q.shape != (N, 2) or not np.all(np.isfinite(q)):
            raise ValueError(f"q: expected ({N}, 2) finite joint variables, got {q.shape}")
        for i, (beta, bmax) in enumerate(zip(q[:, 1], self.robot.beta_max, strict=True)):
            if beta < 0 or beta > bmax + 1e-12:
                raise ImpossibleRequestError(
                    f"q: unit {i + 1} beta = {math.degrees(beta):.3f} deg outside the joint "
                    f"limit [0, {math.degrees(bmax):.3f}] deg"
                )
        return q

    def _problem(
        self,
        mode: int,
        loads: tuple[PointLoad, ...],
        obstacles: tuple[Obstacle, ...],
        Tg: FloatArray | None = None,
        target: FloatArray | None = None,
        mot: FloatArray | None = None,
        up: FloatArray | None = None,
        previous_contact: PreviousContact = None,
    ) -> Problem:
        N = self.robot.n_units
        loads = tuple(loads)
        for n, ld in enumerate(loads):
            if not 0 <= ld.unit < N:
                raise ValueError(f"loads[{n}].unit: {ld.unit} outside 0..{N - 1}")
        disks = None
        if self.options.tendon_path == "disks":
            disks = tuple(u.disks for u in self.robot.units)
        grid = build_grid(self.robot.lengths, self.options.steps_per_unit, loads, disks)
        lloc, lflt = pack_loads(loads)
        rod_radius = 0.5 * max(u.backbone_diameter for u in self.robot.units)
        obs = obstacle_rows(tuple(obstacles), rod_radius)
        fric = np.zeros((0, 4))
        if np.any(obs[:, 3] > 0):
            if disks is not None:
                raise ValueError("obstacle friction: supported with tendon_path='continuous' only")
            if previous_contact is not None:
                fric = np.empty((grid.s.size, 4))
                fric[:, :3] = self._anchors(previous_contact, grid.s)
                fric[:, 3] = node_weights(grid.s)
        return Problem(
            mode,
            self.kp.up if up is None else up,
            np.zeros((N, 3)) if Tg is None else Tg,
            np.zeros((N, 2)) if target is None else target,
            np.ones((N, 3, 4)) if mot is None else mot,
            grid,
            obs,
            lloc,
            lflt,
            loads,
            tuple(obstacles),
            fric,
        )

    def _anchors(self, previous: SimResult | ContactState, s: FloatArray) -> FloatArray:
        """The previous solve's friction anchors (K+1, 3) on the nodes s (interpolated in s)."""
        if isinstance(previous, SimResult):
            previous = previous.contact_state or ContactState(previous.s_m, previous.positions_m)
        if not isinstance(previous, ContactState):
            raise ValueError(
                "previous_contact: expected a SimResult or ContactState, "
                f"got {type(previous).__name__}"
            )
        s0 = np.asarray(previous.s_m, float)
        a0 = np.asarray(previous.anchors_m, float)
        if s0.ndim != 1 or a0.shape != (s0.size, 3) or s0.size < 2:
            raise ValueError(f"previous_contact: anchors {a0.shape} do not match s {s0.shape}")
        if not (np.all(np.isfinite(s0)) and np.all(np.isfinite(a0))):
            raise ValueError("previous_contact: contains a non-finite value")
        if abs(s0[-1] - s[-1]) > 1e-9 * s[-1]:
            raise ValueError(
                f"previous_contact: a rod of length {s0[-1]:.6g} m, this one is {s[-1]:.6g} m"
            )
        if s0.shape == s.shape and np.array_equal(s0, s):
            return a0.copy()
        return np.stack([np.interp(s, s0, a0[:, c]) for c in range(3)], axis=1)

    def n_unknowns(self, mode: int) -> int:
        return 6 + {0: 0, 1: 2, 2: 3}[mode] * self.robot.n_units

    def _guess(self, prob: Problem, q: FloatArray, M: FloatArray | None) -> FloatArray:
        """Base wrench balancing the loads on the CC shape q (and M_i for the joints hold)."""
        fs, Lt = self.kp.sc[0], self.kp.sc[1]
        n0 = np.zeros(3)
        m0 = np.zeros(3)
        frames = forward(self.robot, q)
        for ld in prob.loads:
            T = arc_points(self.robot, q, ld.unit, ld.sigma, frames)[0]
            F = T[:3, :3] @ ld.force if ld.frame == "local" else ld.force
            Mo = T[:3, :3] @ ld.moment if ld.frame == "local" else ld.moment
            n0 += F
            m0 += np.cross(T[:3, 3], F) + Mo
        if np.any(self.kp.fd):
            tip = frames[-1, :3, 3]
            W = self.kp.fd * Lt
            n0 += W
            m0 += np.cross(0.5 * tip, W)
        x = np.zeros(self.n_unknowns(prob.mode))
        x[:3] = n0 / fs
        x[3:6] = m0 / (fs * Lt)
        if prob.mode == 1 and M is not None:
            x[6:] = M.reshape(-1) / (fs * Lt)
        return x

    def kernel_funcs(
        self, prob: Problem, Y: FloatArray
    ) -> tuple[Callable[[FloatArray], FloatArray], ShootingJacobian]:
        """(residual f(x), Jacobian jac(x)) of ``prob``, shooting through the states Y."""
        kp, g = self.kp, prob.grid
        # fmt: off
        args = (prob.mode, prob.up, kp.phi, kp.rm, prob.Tg, prob.target, prob.mot, kp.sc, g.s,
                g.step_unit, g.bnode, g.dnode, kp.fd, prob.obs, g.load_node, prob.lloc,
                prob.lflt, prob.fric, Y)
        # fmt: on

        def f(x: FloatArray) -> FloatArray:
            r = np.empty(x.size)
            residual(x, *args, r)
            return r

        def jac(x: FloatArray, central: bool = False, h: float = 1e-7) -> FloatArray:
            return jacobian(x, *args, central, h)

        return f, jac

    def warm_solution(self, mode: str) -> FloatArray | None:
        """The last converged unknowns x of the hold ``mode`` ("tensions", "joints",
        "motors"), or None."""
        w = self._warm.get(MODES[mode])
        return None if w is None else w[0].copy()

    def states(self, prob: Problem) -> FloatArray:
        extra = 6 if prob.grid.dnode.size else 0  # a span's cable resultant (disks.py)
        return np.empty((prob.grid.s.size, NB + 3 * self.robot.n_units + extra))

    def _run(self, prob: Problem, guess: Callable[[], FloatArray], warm: bool) -> SimResult:
        Y = self.states(prob)
        f, jac = self.kernel_funcs(prob, Y)
        opt = self.options
        cold = not (warm and prob.mode in self._warm)
        if not cold:
            x0, J0 = self._warm[prob.mode]
            out = newton_broyden(f, jac, x0, J0, opt.tol, opt.max_iter)
            if not out.converged:  # stale memory: retry cold
                cold = True
        if cold:
            out = newton_broyden(f, jac, guess(), None, opt.tol, opt.max_iter)
        if not out.converged and prob.mode != 2:
            out = self._continuation(prob, guess(), Y) or out
        if not out.converged:
            self._warm.pop(prob.mode, None)
            raise ConvergenceError(
                list(MODES)[prob.mode], float(np.max(np.abs(out.r))), out.iterations
            )
        if cold:
            # the Broyden-updated Jacobian of a cold solve is poor far from its start; one FD
            # Jacobian at the solution makes the next warm solves converge at rate ~|Δx|
            out.J = jac(out.x)
            f(out.x)  # the FD shots went through Y: leave it at the solution again
        self._warm[prob.mode] = (out.x.copy(), out.J.copy())
        self.last_problem = prob
        return build_result(self.robot, self.kp, prob, out.x, Y, out)

    def _continuation(self, prob: Problem, x0: FloatArray, Y: FloatArray) -> NewtonOutcome | None:
        """Ramp loads and actuation from a tenth to full, each step warm from the last."""
        x, J = x0.copy(), None
        out = None
        for t in np.linspace(0.1, 1.0, 10):
            step = replace(prob, lflt=prob.lflt * t, Tg=prob.Tg * t, target=prob.target * t)
            f, jac = self.kernel_funcs(step, Y)
            out = newton_broyden(f, jac, x, J, self.options.tol, self.options.max_iter)
            if not out.converged:
                return None
            x, J = out.x, out.J
        return out
