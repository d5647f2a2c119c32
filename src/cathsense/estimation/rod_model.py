"""The estimator's nonlinear rod model: what the cables read under a load, with torsion.

PHYSICS.md §4b's observation equation assumes the cross-section frames do not twist.
A NiTi backbone is soft in torsion (G·J ≈ 0.75·E·I), and a load with a component
along the backbone twists it: the load's moment is then seen in rotated material
frames, the arc leaves its plane, and the shape stops being a circle. At 10–60 N·mm
on a 40 mm unit these effects are of the order of the load itself, and nonlinear.

This model solves the rod instead of assuming its shape: a Kirchhoff rod with
piecewise-constant strain (``elements_per_unit`` elements per unit, exact exponential
poses, 2-point Gauss averaging), bending K = E·I, torsion G·J plus the stiffening
Σ T r² of the tensioned cables, the cables' moment constant in each unit's material
frame (PHYSICS.md §3–4), and each unit held by its cables. Without loads it is exactly
the constant-curvature model. It is written from PHYSICS.md and shares no code with
the Cosserat reference in :mod:`cathsense.sim` (a different formulation: strain
unknowns and Newton's method, no shooting, no shear or extension, cables lumped).

``hold``:
- ``"cables"`` (default): the cable lengths are held, as a position-controlled robot
  holds them; the joint variables fix each unit's integrated material curvature.
- ``"end-disk"``: each end disk's axis is held at (α_i, β_i) relative to its base
  disk — the reference simulator's ``joints`` hold. The two agree without torsion.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from cathsense.errors import CathsenseError
from cathsense.estimation import _rod_kernels as rk
from cathsense.robot import Robot
from cathsense.util.types import FloatArray

IntArray = NDArray[np.int64]
HOLDS = {"cables": 0, "end-disk": 1}


class PointLoadLike(Protocol):
    """A point load (``cathsense.statics.PointLoad`` or ``cathsense.sim.PointLoad``)."""

    @property
    def unit(self) -> int: ...
    @property
    def sigma(self) -> float: ...
    @property
    def force(self) -> FloatArray: ...
    @property
    def moment(self) -> FloatArray: ...


class RodSolveError(CathsenseError, RuntimeError):
    """The rod model found no equilibrium (a load far outside the model's range)."""


@dataclass(frozen=True)
class RodState:
    """One solve of the rod model.

    carried_Nm: (N, 2) λ_i = Σ_{k≥i} M_k, the cables' bending moment in unit i.
    moments_Nm: (N, 2) every unit's own driving moment M_i (PHYSICS.md §4).
    T_0_i: (N+1, 4, 4) base and end-disk poses of every unit, frame {0}.
    load_points_m: (n_loads, 3) where the loads act, frame {0}.
    twist_rad: (N,) each unit's twist, base to end disk.
    iterations: Newton passes.
    z, jacobian_inv: the solver's unknowns and inverse Jacobian, for a warm start.
    """

    carried_Nm: FloatArray
    moments_Nm: FloatArray
    T_0_i: FloatArray
    load_points_m: FloatArray
    twist_rad: FloatArray
    iterations: int
    z: FloatArray
    jacobian_inv: FloatArray


@dataclass(frozen=True)
class _Mesh:
    el_unit: IntArray
    el_h: FloatArray
    unit_first: IntArray
    ld_node: IntArray


class RodModel:
    """Solves the rod for held joint variables and given point loads (see module doc)."""

    def __init__(self, robot: Robot, elements_per_unit: int = 8, hold: str = "cables") -> None:
        if hold not in HOLDS:
            raise ValueError(f"hold: expected one of {sorted(HOLDS)}, got {hold!r}")
        if elements_per_unit < 2:
            raise ValueError(f"elements_per_unit: expected ≥ 2, got {elements_per_unit}")
        self.robot = robot
        self.n = int(elements_per_unit)
        self.hold = hold
        self._K = np.array(
            [[u.bending_stiffness, u.bending_stiffness, u.torsional_stiffness] for u in robot.units]
        )

    @property
    def name(self) -> str:
        return "rod" if self.hold == "cables" else "rod-end-disk"

    def _mesh(self, loads: Sequence[PointLoadLike]) -> _Mesh:
        """n elements per unit, or per piece where loads cut a unit (σ-independent count)."""
        el_unit: list[int] = []
        el_h: list[float] = []
        first = [0]
        node_of: dict[tuple[int, float], int] = {}
        for i, L in enumerate(self.robot.lengths):
            cuts = sorted({0.0, 1.0, *(ld.sigma for ld in loads if ld.unit == i)})
            for a, b in itertools.pairwise(cuts):
                for _ in range(self.n):
                    el_unit.append(i)
                    el_h.append((b - a) * float(L) / self.n)
                node_of[(i, b)] = len(el_h)
            node_of[(i, 0.0)] = first[-1]
            first.append(len(el_h))
        ld_node = np.array([node_of[(ld.unit, ld.sigma)] for ld in loads], dtype=np.int64)
        return _Mesh(
            np.array(el_unit, dtype=np.int64),
            np.array(el_h),
            np.array(first, dtype=np.int64),
            ld_node,
        )

    def _b(self, q: FloatArray) -> FloatArray:
        return np.stack([-q[:, 1] * np.sin(q[:, 0]), q[:, 1] * np.cos(q[:, 0])], axis=1)

    def free_carried(self, q: FloatArray) -> FloatArray:
        """λ (N, 2) without loads: exactly K_i b_i / L_i (constant curvature, no twist)."""
        return self._K[:, :1] * self._b(np.asarray(q, float)) / self.robot.lengths[:, None]

    def solve(
        self,
        q: FloatArray,
        tensions: FloatArray,
        loads: Sequence[PointLoadLike],
        z0: FloatArray | None = None,
        jacobian_inv: FloatArray | None = None,
    ) -> RodState:
        """Equilibrium at joint variables q (N, 2) rad under ``loads`` (frame {0}).

        tensions (N, 3) N enter only through the cables' torsional stiffening Σ T r².
        z0, jacobian_inv: a previous state's ``z`` and ``jacobian_inv`` with the same mesh
        (warm start; the Jacobian is reused for chord steps while they contract).
        """
        q = np.asarray(q, float)
        N = self.robot.n_units
        mesh = self._mesh(loads)
        ne = mesh.el_h.size
        b = self._b(q)
        T = np.asarray(tensions, float).sum(axis=1) * self.robot.hole_radii**2
        tau = np.flip(np.cumsum(np.flip(T)))  # unit i: every cable of units ≥ i crosses it
        L = self.robot.lengths
        scale = np.concatenate(
            [np.repeat(1.0 / L[mesh.el_unit], 3), np.repeat(self._K[:, 0] / L, 2)]
        )
        if z0 is not None and z0.size == 3 * ne + 2 * N:
            z = np.array(z0, dtype=float)
        else:
            u = np.zeros((ne, 3))
            u[:, :2] = (b / L[:, None])[mesh.el_unit]
            z = np.concatenate([u.ravel(), self.free_carried(q).ravel()])
        F = np.array([ld.force for ld in loads], dtype=float).reshape(-1, 3)
        M = np.array([ld.moment for ld in loads], dtype=float).reshape(-1, 3)
        n = z.size
        have = jacobian_inv is not None and jacobian_inv.shape == (n, n) and z0 is not None
        Jinv = np.array(jacobian_inv, dtype=float) if have else np.empty((n, n))
        it = rk.newton(
            z, scale, mesh.el_unit, mesh.el_h, mesh.unit_first, self._K, tau, b,
            mesh.ld_node, F, M, HOLDS[self.hold], 40, 1e-11, Jinv, have,
        )  # fmt: skip
        if it < 0 or not np.all(np.isfinite(z)):
            raise RodSolveError("rod model: no equilibrium found for these loads")
        pts, Rn, pn = rk.load_points(z, mesh.el_h, mesh.ld_node)
        T_0_i = np.zeros((N + 1, 4, 4))
        T_0_i[:, 3, 3] = 1.0
        T_0_i[:, :3, :3] = Rn[mesh.unit_first]
        T_0_i[:, :3, 3] = pn[mesh.unit_first]
        twist = np.array(
            [
                float(np.sum(mesh.el_h[e0:e1] * z[3 * e0 + 2 : 3 * e1 : 3]))
                for e0, e1 in itertools.pairwise(mesh.unit_first)
            ]
        )
        # a unit twisted by more than half a turn, or curled beyond a full circle, is no
        # catheter: the load is outside the model's range (Newton can still converge there)
        curl = np.max(np.linalg.norm(z[: 3 * ne].reshape(ne, 3)[:, :2], axis=1) * L[mesh.el_unit])
        if np.max(np.abs(twist)) > np.pi or curl > 2.0 * np.pi:
            raise RodSolveError("rod model: the load is outside the model's range")
        lam = z[3 * ne :].reshape(N, 2).copy()
        own = lam.copy()
        own[:-1] -= lam[1:]
        return RodState(lam, own, T_0_i, pts, twist, int(it), z, Jinv)
