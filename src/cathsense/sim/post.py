"""Turn shot states into a :class:`SimResult`: samples, wrenches, poses, load ground truth."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from cathsense.kinematics import joints_from_rotation
from cathsense.robot import Robot
from cathsense.sim.problem import KernelParams, Problem
from cathsense.sim.results import ContactReport, ContactState, LoadReport, SimResult
from cathsense.sim.rod import contact_force, contact_normal, friction_force, solve_uv
from cathsense.sim.shoot import tensions_from_x
from cathsense.statics import driving_moments
from cathsense.util.types import FloatArray, IntArray


@njit(cache=True)
def node_strains(
    Y: FloatArray, step_unit: IntArray, kbt: FloatArray, kse: FloatArray, rm: FloatArray,
    T: FloatArray,
) -> FloatArray:  # fmt: skip
    """(u, v) at every node (K+1, 6), with the unit of the step leaving the node."""
    K = step_unit.shape[0]
    out = np.zeros((K + 1, 6))
    uv = np.zeros(6)
    uv[5] = 1.0
    mh = np.empty(3)
    nh = np.empty(3)
    for k in range(K + 1):
        un = step_unit[min(k, K - 1)]
        R = Y[k, 3:12]
        for a in range(3):
            mh[a] = R[a] * Y[k, 15] + R[3 + a] * Y[k, 16] + R[6 + a] * Y[k, 17]
            nh[a] = R[a] * Y[k, 12] + R[3 + a] * Y[k, 13] + R[6 + a] * Y[k, 14]
        solve_uv(mh[0], mh[1], mh[2], nh[0], nh[1], nh[2], kbt[un], kse[un], rm, T, un, uv)
        out[k] = uv
    return out


@njit(cache=True)
def node_contacts(Y: FloatArray, obs: FloatArray) -> FloatArray:
    """Force per length (n_obs, K+1, 3) of each obstacle at the nodes."""
    out = np.zeros((obs.shape[0], Y.shape[0], 3))
    f = np.empty(3)
    for o in range(obs.shape[0]):
        for k in range(Y.shape[0]):
            contact_force(Y[k, 0], Y[k, 1], Y[k, 2], obs[o : o + 1], f)
            out[o, k] = f
    return out


@njit(cache=True)
def node_friction(
    Y: FloatArray, obs: FloatArray, fric: FloatArray,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Friction point forces (n_obs, K+1, 3) in N the rod felt at the nodes, and the updated
    anchors (K+1, 3): a node in frictional contact keeps its anchor while its tangential lag
    (to the obstacle pushing hardest) is below that obstacle's slip lag δ_s, else the anchor
    is dragged to trail it by δ_s (the force is then exactly μ·w·f_n, so re-solving the same
    input reproduces it); any other node's anchor is the node itself."""
    n_obs, K1 = obs.shape[0], Y.shape[0]
    forces = np.zeros((n_obs, K1, 3))
    anchors = Y[:, 0:3].copy()
    fc = np.empty(3)
    for k in range(K1):
        px, py, pz = Y[k, 0], Y[k, 1], Y[k, 2]
        best = -1
        fbest = 0.0
        nbx = nby = nbz = 0.0
        for o in range(n_obs):
            if obs[o, 3] == 0.0:
                continue
            f, nx, ny, nz = contact_normal(px, py, pz, obs, o)
            if f > fbest:
                best, fbest, nbx, nby, nbz = o, f, nx, ny, nz
            if fric.shape[0] > 0:
                friction_force(px, py, pz, fric[k, 0], fric[k, 1], fric[k, 2], fric[k, 3],
                               obs, o, fc)  # fmt: skip
                forces[o, k] = fc
        if best < 0 or fric.shape[0] == 0:
            continue  # no history (anchor = node) or no frictional contact here
        dx = px - fric[k, 0]
        dy = py - fric[k, 1]
        dz = pz - fric[k, 2]
        dn = dx * nbx + dy * nby + dz * nbz
        dx -= dn * nbx
        dy -= dn * nby
        dz -= dn * nbz
        lag = math.sqrt(dx * dx + dy * dy + dz * dz)
        c = min(1.0, obs[best, 12] / lag) if lag > 0.0 else 1.0
        anchors[k, 0] = px - c * dx
        anchors[k, 1] = py - c * dy
        anchors[k, 2] = pz - c * dz
    return forces, anchors


def node_weights(s: FloatArray) -> FloatArray:
    """Trapezoid weights (K+1,) in m of the nodes s (K+1,)."""
    w: FloatArray = np.diff(s, prepend=s[0]) * 0.5 + np.diff(s, append=s[-1]) * 0.5
    return w


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a × b for a (M, 3) and b (3,) (np.cross costs ~0.1 ms a call, this a few µs)."""
    return np.stack(
        [a[:, 1] * b[2] - a[:, 2] * b[1], a[:, 2] * b[0] - a[:, 0] * b[2],
         a[:, 0] * b[1] - a[:, 1] * b[0]], axis=1,
    )  # fmt: skip


def build_result(
    robot: Robot, kp: KernelParams, prob: Problem, x: FloatArray, Y: FloatArray, out: Any
) -> SimResult:
    g = prob.grid
    N = robot.n_units
    T = tensions_from_x(x, prob.mode, prob.up, kp.phi, prob.Tg, kp.sc)
    R = Y[:, 3:12].reshape(-1, 3, 3)
    if g.dnode.size:
        # composite minus the span's chords (cathsense.sim.disks): n_b = n − F, m_b = m − M0 + p×F
        C = Y[:, 18 + 3 * N : 24 + 3 * N]
        force = Y[:, 12:15] - C[:, 0:3]
        moment = Y[:, 15:18] - C[:, 3:6] + np.cross(Y[:, 0:3], C[:, 0:3])
    else:
        uv = node_strains(Y, g.step_unit, prob.up[:, 0:3], prob.up[:, 3:6], kp.rm, T)
        un = g.step_unit[np.minimum(np.arange(Y.shape[0]), g.step_unit.size - 1)]
        m_loc = prob.up[un, 0:3] * uv[:, 0:3]
        n_loc = prob.up[un, 3:6] * (uv[:, 3:6] - np.array([0.0, 0.0, 1.0]))
        force = np.einsum("kab,kb->ka", R, n_loc)
        moment = np.einsum("kab,kb->ka", R, m_loc)
    T_0_i = np.repeat(np.eye(4)[None], N + 1, axis=0)
    for i, b in enumerate(g.bnode):
        T_0_i[i, :3, :3] = R[b]
        T_0_i[i, :3, 3] = Y[b, 0:3]
    Rb = R[g.bnode]
    q = joints_from_rotation(np.einsum("iba,ibc->iac", Rb[:-1], Rb[1:]))
    reports = []
    for n, ld in enumerate(prob.loads):
        k = g.load_node[n]
        F = R[k] @ ld.force if ld.frame == "local" else ld.force.copy()
        Mo = R[k] @ ld.moment if ld.frame == "local" else ld.moment.copy()
        tau0 = _cross(Y[k, 0:3] - T_0_i[:N, :3, 3], F) + Mo
        tau_loc = np.einsum("iba,ib->ia", T_0_i[:N, :3, :3], tau0)
        reports.append(LoadReport(ld.unit, ld.sigma, Y[k, 0:3].copy(), F, Mo, tau0, tau_loc))
    contacts = []
    state = None
    if prob.obs.shape[0]:
        dens = node_contacts(Y, prob.obs)
        w = node_weights(g.s)
        tang = np.zeros_like(dens)
        if np.any(prob.obs[:, 3] > 0):
            tang_N, anchors = node_friction(Y, prob.obs, prob.fric)
            tang = tang_N / np.where(w > 0, w, 1.0)[None, :, None]
            state = ContactState(g.s.copy(), anchors)
        for o in range(prob.obs.shape[0]):
            fn, ft = dens[o], tang[o]
            normal = (fn * w[:, None]).sum(0)
            tangential = (ft * w[:, None]).sum(0)
            fo = fn + ft if state is not None else fn
            total = normal + tangential if state is not None else normal
            mag = np.linalg.norm(fo, axis=1) * w
            touching = bool(mag.sum() > 0)
            cen = (Y[:, 0:3] * mag[:, None]).sum(0) / mag.sum() if touching else np.full(3, np.nan)
            contacts.append(ContactReport(fo, total, cen, touching, fn, ft, normal, tangential))
    return SimResult(
        hold=("tensions", "joints", "motors")[prob.mode],
        s_m=g.s.copy(),
        positions_m=Y[:, 0:3].copy(),
        rotations=R.copy(),
        force_N=force,
        moment_Nm=moment,
        tensions_N=T,
        T_0_i=T_0_i,
        q=q,
        M_Nm=driving_moments(robot, T),
        cable_path_m=Y[-1, 18 : 18 + 3 * N].reshape(N, 3).copy(),
        loads=tuple(reports),
        contacts=tuple(contacts),
        residual=float(np.max(np.abs(out.r))),
        iterations=int(out.iterations),
        evaluations=int(out.evaluations),
        contact_state=state,
    )
