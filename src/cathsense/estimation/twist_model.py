"""Constant curvature with torsion: a nonlinear fast model of what the cables read.

A NiTi backbone is soft in torsion (G·J ≈ 0.75·E·I): a load with a component
along the backbone twists it, the cable holes (fixed in the material frame)
turn with it, and the cables then read the large bending moment they already
carry in a rotated frame. The distal units, held at their joint variables
relative to twisted base disks, swing about the backbone too. Neither effect is
in eq. 19 or in the non-twisting mean form; both are first order in the load,
and the rotation is strongly nonlinear at 10–60 N·mm.

Model (per unit i, joint variables held, PHYSICS.md §4 in the material frame):

    centre line:   the constant-curvature arc of q_i from the (twisted) base disk
    twist:         ψ_i'(s) = t(s)·m_ext(s) / (G_i J_i + Σ_cables T r²)
                   (the tensioned cables, made helical by the twist, resist it)
    material frame R_m(s) = R_nt(s)·Rz(ψ_i(s)); end disk → next unit's base
    bending:       K_i·κ_m(s) = M_cab,i + Rz(−ψ)·[R_ntᵀ m_ext]_⊥
    held joints:   ∫ Rz(ψ)·κ_m ds = L_i·κ0_i  ⇒
                   S_i = (1/L_i ∫ Rz(ψ) ds)⁻¹·(K_i κ0_i − Q_i),  Q_i = 1/L_i ∫ [R_ntᵀ m_ext]_⊥ ds

with S_i = Σ_{k≥i} M_k. The twist is found by fixed-point iteration (the
geometry depends on it). Without loads it is exactly the free-space model.
This model is independent of the Cosserat reference: it shares no code with it.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import arc_points, uv_from_q
from cathsense.kinematics.forward import unit_transform
from cathsense.robot import Robot

FloatArray = NDArray[np.float64]
_PIECE_NODES = 33  # uniform nodes per smooth piece (Simpson's rule: odd count)


@dataclass(frozen=True)
class Load:
    """A point load in frame {0}: force (3,) N, moment (3,) N·m at ``sigma`` of unit (0-based)."""

    unit: int
    sigma: float
    force: FloatArray
    moment: FloatArray


def _rz(psi: FloatArray) -> FloatArray:
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros((*np.shape(psi), 4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = out[..., 3, 3] = 1.0
    return out


def _simpson_cumulative(y: FloatArray, h: float) -> FloatArray:
    """Cumulative integral (trapezoid) of samples y (M,) on a uniform grid of step h."""
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * h * (y[1:] + y[:-1]))
    return out


def _simpson(y: FloatArray, h: float) -> float:
    return float(h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum()))


def _pieces(loads: Sequence[Load], unit: int) -> list[tuple[float, float]]:
    cuts = sorted({0.0, 1.0, *(ld.sigma for ld in loads if ld.unit == unit)})
    return [(a, b) for a, b in itertools.pairwise(cuts) if b - a > 1e-12]


@dataclass(frozen=True)
class TwistState:
    """Solved twist: end-disk twist per unit (N,), frames T_0_i (N + 1, 4, 4) with twist."""

    twist_end_rad: FloatArray
    frames: FloatArray
    moments: FloatArray  # (N, 2) cable moments M_i
    iterations: int


def solve_twist(
    robot: Robot,
    q: FloatArray,
    tensions: FloatArray,
    loads: Sequence[Load],
    *,
    tol: float = 1e-13,
    max_iter: int = 60,
) -> TwistState:
    """Cable moments M (N, 2) that hold q (N, 2) against ``loads``, with backbone torsion.

    tensions: (N, 3) the cables' tensions, for their resistance to twist (T·r²).
    """
    n = robot.n_units
    uv = uv_from_q(q)
    L = robot.lengths
    r = robot.hole_radii
    K = robot.bending_stiffness
    GJ = np.array([u.torsional_stiffness for u in robot.units])
    # cables crossing unit i: those of units k ≥ i
    helix = np.array(
        [sum(float(tensions[k].sum()) * r[k] ** 2 for k in range(i, n)) for i in range(n)]
    )
    GJ_eff = GJ + helix
    # per unit, the nodes of each smooth piece (fractions), fixed through the iteration
    grids = []
    for i in range(n):
        pcs = _pieces(loads, i)
        grids.append([(a, b, np.linspace(a, b, _PIECE_NODES)) for a, b in pcs])
    psi_rate = [np.zeros((len(g), _PIECE_NODES)) for g in grids]
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - reported
        frames, nodes = _geometry(robot, q, grids, psi_rate)
        new_rate = []
        for i in range(n):
            rate = np.empty((len(grids[i]), _PIECE_NODES))
            for p, (_, _, sig) in enumerate(grids[i]):
                T_s = nodes[i][p]
                m = _ext_moment(robot, frames, grids, loads, i, sig, T_s, q)
                rate[p] = np.einsum("mk,mk->m", T_s[:, :3, 2], m) / GJ_eff[i]
            new_rate.append(rate)
        change = max(float(np.abs(a - b).max()) for a, b in zip(new_rate, psi_rate, strict=True))
        psi_rate = new_rate
        if change * float(L.max()) < tol:
            break
    frames, nodes = _geometry(robot, q, grids, psi_rate)
    S = np.empty((n, 2))
    twist_end = np.empty(n)
    for i in range(n):
        C = np.zeros((2, 2))
        Q = np.zeros(2)
        for p, (a, b, sig) in enumerate(grids[i]):
            h = (b - a) * L[i] / (_PIECE_NODES - 1)
            psi = _psi_nodes(grids[i], psi_rate[i], L[i])[p]
            T_s = nodes[i][p]
            m = _ext_moment(robot, frames, grids, loads, i, sig, T_s, q)
            m_loc = np.einsum("mji,mj->mi", T_s[:, :3, :3], m)[:, :2]
            C += np.array(
                [[_simpson(np.cos(psi), h), -_simpson(np.sin(psi), h)],
                 [_simpson(np.sin(psi), h), _simpson(np.cos(psi), h)]]
            )  # fmt: skip
            Q += np.array([_simpson(m_loc[:, 0], h), _simpson(m_loc[:, 1], h)])
        twist_end[i] = _psi_nodes(grids[i], psi_rate[i], L[i])[-1][-1]
        k0 = (K[i] / L[i]) * np.array([-uv[i, 1], uv[i, 0]]) * L[i]
        S[i] = np.linalg.solve(C, k0 - Q)
    M = S.copy()
    M[:-1] -= S[1:]
    return TwistState(twist_end, frames, M, it)


def _psi_nodes(
    grid: list[tuple[float, float, FloatArray]], rate: FloatArray, L: float
) -> list[FloatArray]:
    out = []
    start = 0.0
    for p, (a, b, _) in enumerate(grid):
        h = (b - a) * L / (_PIECE_NODES - 1)
        psi = start + _simpson_cumulative(rate[p], h)
        out.append(psi)
        start = float(psi[-1])
    return out


def _geometry(
    robot: Robot,
    q: FloatArray,
    grids: list[list[tuple[float, float, FloatArray]]],
    psi_rate: list[FloatArray],
) -> tuple[FloatArray, list[list[FloatArray]]]:
    """Twisted frames T_0_i (N + 1, 4, 4) and material poses at every node."""
    n = robot.n_units
    frames = np.empty((n + 1, 4, 4))
    frames[0] = np.eye(4)
    nodes: list[list[FloatArray]] = []
    for i in range(n):
        psis = _psi_nodes(grids[i], psi_rate[i], robot.lengths[i])
        per = []
        for p, (_, _, sig) in enumerate(grids[i]):
            T_nt = arc_points(robot, q, i, sig, frames)
            per.append(T_nt @ _rz(psis[p]))
        nodes.append(per)
        T_end = frames[i] @ unit_transform(q[i], robot.lengths[i]) @ _rz(np.array(psis[-1][-1]))
        frames[i + 1] = T_end
    return frames, nodes


def _ext_moment(
    robot: Robot,
    frames: FloatArray,
    grids: list[list[tuple[float, float, FloatArray]]],
    loads: Sequence[Load],
    unit: int,
    sig: FloatArray,
    T_s: FloatArray,
    q: FloatArray,
) -> FloatArray:
    """m_ext(s) in frame {0} at the nodes (M, 3): loads distal of each node, about p(s)."""
    p_s = T_s[:, :3, 3]
    m = np.zeros((sig.shape[0], 3))
    for ld in loads:
        if ld.unit < unit:
            continue
        p_l = arc_points(robot, q, ld.unit, np.array([ld.sigma]), frames)[0, :3, 3]
        distal = np.ones(sig.shape[0], dtype=bool) if ld.unit > unit else sig < ld.sigma + 1e-12
        mm = ld.moment[None, :] + np.cross(p_l[None, :] - p_s, ld.force[None, :])
        m[distal] += mm[distal]
    return m


def load_point(
    robot: Robot, q: FloatArray, frames: FloatArray, unit: int, sigma: float
) -> FloatArray:
    """Pose (4, 4) of the cross-section at σ of ``unit`` on the twisted centre line (nt frame)."""
    return arc_points(robot, q, unit, np.array([sigma]), frames)[0]


__all__ = ["Load", "TwistState", "load_point", "solve_twist"]
