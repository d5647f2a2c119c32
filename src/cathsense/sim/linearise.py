"""Linearisation of the joints-held equilibrium: the torsion-aware observation model (§4b).

At a solved ``joints`` configuration x* (residual r(x*, w=0) = 0), a point load w = (F, N) in
frame {0} at arc position s_c changes the unknowns by dx = −J_x⁻¹ ∂r/∂w, and so the cable
moments M_k. ∂r/∂w comes from a discrete adjoint of the shooting map: λ(s) = ∂r/∂y(s) is
swept once from tip to base through the RK4 step Jacobians, after which the sensitivity to a
load at *any* s costs one partial step (≈ 40 µs). A load drops the composite wrench, so
∂r/∂w = −λ(s_c)[:, n|m].

``CosseratObservationModel`` serves this through the estimator's ``ObservationModel``
interface (cathsense.estimation.observation); it re-linearises when q changes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cathsense.estimation.observation import LoadSensitivity
from cathsense.robot import Robot
from cathsense.sim.loads import PointLoad
from cathsense.sim.model import SimOptions
from cathsense.sim.problem import Problem
from cathsense.sim.results import SimResult, SimulationError
from cathsense.sim.rod import NB, rk4_step
from cathsense.sim.shoot import joint_uv, tensions_from_x
from cathsense.sim.solve import Simulator
from cathsense.util.types import FloatArray, IntArray


@njit(cache=True)
def step_jacobian(
    y: FloatArray, h: float, unit: int, kbt: FloatArray, kse: FloatArray, rm: FloatArray,
    T: FloatArray, fd: FloatArray, obs: FloatArray, uv: FloatArray, dscale: FloatArray,
) -> FloatArray:  # fmt: skip
    """Central-difference Jacobian (NB, NB) of one RK4 step in the mechanical state."""
    ns = y.shape[0]
    work = np.empty((6, ns))
    yp = y.copy()
    o1 = np.empty(ns)
    o2 = np.empty(ns)
    J = np.empty((NB, NB))
    for c in range(NB):
        d = dscale[c]
        yp[c] = y[c] + d
        g = uv.copy()
        rk4_step(yp, h, unit, kbt, kse, rm, T, fd, obs, g, o1, work)
        yp[c] = y[c] - d
        g = uv.copy()
        rk4_step(yp, h, unit, kbt, kse, rm, T, fd, obs, g, o2, work)
        yp[c] = y[c]
        for a in range(NB):
            J[a, c] = (o1[a] - o2[a]) / (2.0 * d)
    return J


@njit(cache=True)
def adjoint(
    Y: FloatArray, s: FloatArray, step_unit: IntArray, bnode: IntArray, kbt: FloatArray,
    kse: FloatArray, rm: FloatArray, T: FloatArray, fd: FloatArray, obs: FloatArray,
    lnode: IntArray, lloc: IntArray, lflt: FloatArray, fs: float, Lt: float, dscale: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:  # fmt: skip
    """λ after (K+1, nr, NB) and before (K+1, nr, NB) each node's loads; uv guesses (K+1, 6)."""
    K = step_unit.shape[0]
    N = bnode.shape[0] - 1
    nr = 6 + 2 * N
    lam = np.zeros((K + 1, nr, NB))
    lam_pre = np.zeros((K + 1, nr, NB))
    # uv warm guesses along the baseline (forward pass)
    uvs = np.zeros((K + 1, 6))
    uv = np.zeros(6)
    uv[5] = 1.0
    ns = Y.shape[1]
    work = np.empty((6, ns))
    out = np.empty(ns)
    for k in range(K):
        uvs[k] = uv
        rk4_step(Y[k], s[k + 1] - s[k], step_unit[k], kbt[step_unit[k]], kse[step_unit[k]], rm,
                 T, fd, obs, uv, out, work)  # fmt: skip
    uvs[K] = uv
    # direct terms: joint residuals on R at unit boundaries, tip wrench
    direct = np.zeros((K + 1, nr, NB))
    tmp_p = np.empty(2)
    tmp_m = np.empty(2)
    for i in range(N):
        a, b = bnode[i], bnode[i + 1]
        for which in range(2):
            node = a if which == 0 else b
            for c in range(9):
                Ra = Y[a, 3:12].copy()
                Rb = Y[b, 3:12].copy()
                d = 1e-6
                if which == 0:
                    Ra[c] += d
                else:
                    Rb[c] += d
                joint_uv(Ra, Rb, tmp_p, 0)
                if which == 0:
                    Ra[c] -= 2 * d
                else:
                    Rb[c] -= 2 * d
                joint_uv(Ra, Rb, tmp_m, 0)
                direct[node, 6 + 2 * i, 3 + c] += (tmp_p[0] - tmp_m[0]) / (2 * d)
                direct[node, 7 + 2 * i, 3 + c] += (tmp_p[1] - tmp_m[1]) / (2 * d)
    for a in range(3):
        direct[K, a, 12 + a] += 1.0 / fs
        direct[K, 3 + a, 15 + a] += 1.0 / (fs * Lt)
    lam[K] = direct[K]
    for k in range(K, 0, -1):
        # through the loads at node k: post = pre − jump(R_pre); only local loads depend on R
        lam_pre[k] = lam[k]
        for q in range(lnode.shape[0]):
            if lnode[q] != k or lloc[q] != 1:
                continue
            for r in range(nr):
                for a in range(3):
                    for bb in range(3):
                        lam_pre[k, r, 3 + 3 * a + bb] -= (
                            lam[k, r, 12 + a] * lflt[q, bb] + lam[k, r, 15 + a] * lflt[q, 3 + bb]
                        )
        un = step_unit[k - 1]
        Phi = step_jacobian(Y[k - 1], s[k] - s[k - 1], un, kbt[un], kse[un], rm, T, fd, obs,
                            uvs[k - 1], dscale)  # fmt: skip
        lam[k - 1] = lam_pre[k] @ Phi + direct[k - 1]
    return lam, lam_pre, uvs


class Linearisation:
    """Sensitivities at one solved joints-held configuration (see module docstring)."""

    def __init__(self, sim: Simulator, result: SimResult, prob: Problem, x: FloatArray) -> None:
        if prob.mode != 1:
            raise SimulationError("linearisation needs a joints-held solution")
        if prob.grid.dnode.size:
            raise SimulationError("linearisation supports tendon_path='continuous' only")
        self.sim, self.result, self.prob, self.x = sim, result, prob, x
        kp, g = sim.kp, prob.grid
        fs, Lt = float(kp.sc[0]), float(kp.sc[1])
        self.T = tensions_from_x(x, 1, prob.up, kp.phi, prob.Tg, kp.sc)
        Y = sim.states(prob)
        f, jac = sim.kernel_funcs(prob, Y)
        self.Jx = jac(x, True, 1e-5)
        f(x)  # after the Jacobian, which shoots through the same buffer
        self.Y = Y
        self.dscale = 1e-5 * np.concatenate(
            [np.full(3, Lt), np.ones(9), np.full(3, fs), np.full(3, fs * Lt)]
        )
        self.lam, self.lam_pre, self.uvs = adjoint(
            Y, g.s, g.step_unit, g.bnode, prob.up[:, 0:3], prob.up[:, 3:6], kp.rm, self.T, kp.fd,
            prob.obs, g.load_node, prob.lloc, prob.lflt, fs, Lt, self.dscale,
        )  # fmt: skip
        self._Jinv = np.linalg.inv(self.Jx)

    def _lambda_at(self, unit: int, sigma: float) -> FloatArray:
        g, robot = self.prob.grid, self.sim.robot
        if not 0 <= unit < robot.n_units or not 0.0 <= sigma <= 1.0:
            raise ValueError(f"unit {unit} / sigma {sigma}: outside the robot")
        s_c = robot.arc_start(unit) + sigma * float(robot.lengths[unit])
        k = int(np.clip(np.searchsorted(g.s, s_c) - 1, 0, g.s.size - 2))
        tol = 1e-12 * robot.total_length
        if abs(g.s[k] - s_c) <= tol:
            return self.lam[k]
        if abs(g.s[k + 1] - s_c) <= tol:
            return self.lam[k + 1]
        kp, prob = self.sim.kp, self.prob
        un = int(g.step_unit[k])
        args = (prob.up[un, 0:3], prob.up[un, 3:6], kp.rm, self.T, kp.fd, prob.obs)
        yc = np.empty(self.Y.shape[1])
        uv = self.uvs[k].copy()
        rk4_step(self.Y[k], s_c - g.s[k], un, *args, uv, yc, np.empty((6, yc.size)))
        Phi = step_jacobian(yc, g.s[k + 1] - s_c, un, *args, uv, self.dscale)
        return self.lam_pre[k + 1] @ Phi

    def dx_dw(self, unit: int, sigma: float) -> FloatArray:
        """Change of the scaled unknowns per unit load (n_x, 6): columns F (3) then N (3)."""
        lam = self._lambda_at(unit, sigma)
        dr_dw = -np.concatenate([lam[:, 12:15], lam[:, 15:18]], axis=1)
        return -self._Jinv @ dr_dw

    def sensitivity(self, unit: int, sigma: float) -> LoadSensitivity:
        """dM_k per unit force / moment in {0} at arc fraction sigma of unit (0-based)."""
        N = self.sim.robot.n_units
        scale = float(self.sim.kp.sc[0] * self.sim.kp.sc[1])
        dM = (self.dx_dw(unit, sigma)[6:] * scale).reshape(N, 2, 6)
        return LoadSensitivity(dM_dF=dM[:, :, :3].copy(), dM_dN=dM[:, :, 3:].copy())

    def tension_sensitivity(self, unit: int, sigma: float) -> FloatArray:
        """dT_ij per unit load (N, 3, 6), the pretension policy's active cable held fixed."""
        sens = self.sensitivity(unit, sigma)
        dM = np.concatenate([sens.dM_dF, sens.dM_dN], axis=2)  # (N, 2, 6)
        phi, r = self.sim.robot.hole_angles, self.sim.robot.hole_radii
        B = 2.0 / (3.0 * r[:, None, None]) * np.stack([-np.sin(phi), np.cos(phi)], axis=2)
        dT = np.einsum("ijc,icw->ijw", B, dM)  # (N, 3, 6)
        for i in range(self.sim.robot.n_units):
            if np.isnan(self.prob.up[i, 7]):
                dT[i] -= dT[i, int(np.argmin(self.T[i]))]
        return dT


def linearise(sim: Simulator, q: FloatArray, loads: tuple[PointLoad, ...] = ()) -> Linearisation:
    """Solve the joints hold at q (with baseline ``loads``) and linearise about it."""
    res = sim.solve_joints(q, loads)
    prob = sim.last_problem
    assert prob is not None
    x = sim.warm_solution("joints")
    assert x is not None
    return Linearisation(sim, res, prob, x)


class CosseratObservationModel:
    """The estimator's observation model from the linearised Cosserat rod (torsion-aware)."""

    name = "cosserat"

    def __init__(self, robot: Robot, options: SimOptions | None = None) -> None:
        self.sim = Simulator(robot, options)
        self._q: FloatArray | None = None
        self._lin: Linearisation | None = None

    def refresh(self, q: FloatArray) -> Linearisation:
        q = np.asarray(q, float)
        if self._lin is None or self._q is None or not np.array_equal(q, self._q):
            self._lin = linearise(self.sim, q)
            self._q = q.copy()
        return self._lin

    def sensitivity(self, q: FloatArray, unit: int, sigma: float) -> LoadSensitivity:
        return self.refresh(q).sensitivity(unit, sigma)
