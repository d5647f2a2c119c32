"""External loads of the reference simulator: point wrenches and compliant obstacles."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from cathsense.util.types import FloatArray

IntArray = NDArray[np.int64]


def _vec3(value: object, what: str) -> FloatArray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"{what}: expected 3 values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: contains a non-finite value")
    return arr


@dataclass(frozen=True)
class PointLoad:
    """A point wrench on the backbone of ``unit`` (0-based) at arc fraction ``sigma``.

    force (3,) in N, moment (3,) in N·m, in frame {0} (``frame="base"``) or in the material
    cross-section frame at the point (``frame="local"``, a follower load).
    """

    unit: int
    sigma: float
    force: FloatArray = field(default_factory=lambda: np.zeros(3))
    moment: FloatArray = field(default_factory=lambda: np.zeros(3))
    frame: Literal["base", "local"] = "base"

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", _vec3(self.force, "load.force"))
        object.__setattr__(self, "moment", _vec3(self.moment, "load.moment"))
        if not (math.isfinite(self.sigma) and 0.0 <= self.sigma <= 1.0):
            raise ValueError(f"load.sigma: must lie in [0, 1] (got {self.sigma})")
        if self.frame not in ("base", "local"):
            raise ValueError(f"load.frame: must be 'base' or 'local' (got {self.frame!r})")


# Common fields of the obstacles: stiffness_N_m2 the penalty (normal force per length per
# metre of penetration), smoothing_m the penetration below which it is softened (C¹);
# friction the Coulomb coefficient μ (0: frictionless) and slip_m the tangential lag δ_s at
# which a sticking contact starts to slide (cathsense.sim.rod.friction_force). Friction needs
# the contact's history: pass the previous result as ``previous_contact`` to the solve.


@dataclass(frozen=True)
class Plane:
    """Half-space wall: ``point`` (3,) on the surface, ``normal`` (3,) towards the free side."""

    point: FloatArray
    normal: FloatArray
    stiffness_N_m2: float = 1e5
    smoothing_m: float = 1e-5
    friction: float = 0.0
    slip_m: float = 1e-4


@dataclass(frozen=True)
class Sphere:
    """A compliant sphere the rod must stay outside of."""

    centre: FloatArray
    radius: float
    stiffness_N_m2: float = 1e5
    smoothing_m: float = 1e-5
    friction: float = 0.0
    slip_m: float = 1e-4


@dataclass(frozen=True)
class CylinderWall:
    """A vessel wall: the rod stays inside the cylinder of ``radius`` about the axis."""

    point: FloatArray
    axis: FloatArray
    radius: float
    stiffness_N_m2: float = 1e5
    smoothing_m: float = 1e-5
    friction: float = 0.0
    slip_m: float = 1e-4


Obstacle = Plane | Sphere | CylinderWall


def obstacle_rows(obstacles: tuple[Obstacle, ...], rod_radius: float) -> FloatArray:
    """Pack obstacles into the kernel's (n_obs, 13) array (see :mod:`cathsense.sim.rod`)."""
    rows = np.zeros((len(obstacles), 13))
    for o, ob in enumerate(obstacles):
        if ob.stiffness_N_m2 <= 0 or ob.smoothing_m <= 0:
            raise ValueError(f"obstacle[{o}]: stiffness and smoothing must be > 0")
        if not (math.isfinite(ob.friction) and ob.friction >= 0):
            raise ValueError(f"obstacle[{o}].friction: must be finite and >= 0 (got {ob.friction})")
        if not (math.isfinite(ob.slip_m) and ob.slip_m > 0):
            raise ValueError(f"obstacle[{o}].slip_m: must be finite and > 0 (got {ob.slip_m})")
        if isinstance(ob, Plane):
            nrm = _vec3(ob.normal, f"obstacle[{o}].normal")
            rows[o, 0] = 0
            rows[o, 4:7] = _vec3(ob.point, f"obstacle[{o}].point")
            rows[o, 7:10] = nrm / np.linalg.norm(nrm)
        elif isinstance(ob, Sphere):
            rows[o, 0] = 1
            rows[o, 4:7] = _vec3(ob.centre, f"obstacle[{o}].centre")
            rows[o, 10] = ob.radius
        elif isinstance(ob, CylinderWall):
            ax = _vec3(ob.axis, f"obstacle[{o}].axis")
            rows[o, 0] = 2
            rows[o, 4:7] = _vec3(ob.point, f"obstacle[{o}].point")
            rows[o, 7:10] = ax / np.linalg.norm(ax)
            rows[o, 10] = ob.radius
        else:
            raise ValueError(f"obstacle[{o}]: unknown obstacle type {type(ob).__name__}")
        rows[o, 1] = ob.stiffness_N_m2
        rows[o, 2] = ob.smoothing_m
        rows[o, 3] = ob.friction
        rows[o, 11] = rod_radius
        rows[o, 12] = ob.slip_m
    return rows


@dataclass(frozen=True)
class Grid:
    """Integration grid: nodes s (K+1,), step_unit (K,), bnode (N+1,) unit-boundary nodes,
    load_node (n_loads,) the node of every point load, dnode the guide-disk nodes (base and
    every disk, in order; empty for the continuous tendon path)."""

    s: FloatArray
    step_unit: IntArray
    bnode: IntArray
    load_node: IntArray
    dnode: IntArray


def build_grid(
    lengths: FloatArray,
    steps: int,
    loads: tuple[PointLoad, ...],
    disks: tuple[int, ...] | None = None,
) -> Grid:
    """Uniform RK4 steps per unit, split at interior load points so each load sits on a node.

    With ``disks`` (disks per unit) the nodes include every disk, with ⌈steps / disks⌉ steps
    between two disks.
    """
    s_list: list[float] = [0.0]
    unit_list: list[int] = []
    bnode = [0]
    disk_s: list[float] = [0.0]
    load_node = np.zeros(len(loads), dtype=np.int64)
    base = 0.0
    for i, L in enumerate(lengths):
        n = steps
        if disks is not None:
            sub = max(1, -(-steps // disks[i]))
            n = sub * disks[i]
            disk_s += list(base + L * np.arange(1, disks[i] + 1) / disks[i])
        nodes = list(base + L * np.arange(1, n + 1) / n)
        extra = [base + ld.sigma * L for ld in loads if ld.unit == i and 0.0 < ld.sigma < 1.0]
        for s_c in extra:
            if min(abs(s_c - n) for n in [*nodes, base]) > 1e-12 * L:
                nodes.append(s_c)
        nodes.sort()
        for n in nodes:
            s_list.append(float(n))
            unit_list.append(i)
        bnode.append(len(s_list) - 1)
        base += float(L)
    s = np.array(s_list)
    for q, ld in enumerate(loads):
        s_c = float(np.sum(lengths[: ld.unit])) + ld.sigma * float(lengths[ld.unit])
        load_node[q] = int(np.argmin(np.abs(s - s_c)))
    dnode = np.array(
        [int(np.argmin(np.abs(s - d))) for d in disk_s] if disks is not None else [],
        dtype=np.int64,
    )
    return Grid(
        s, np.array(unit_list, dtype=np.int64), np.array(bnode, dtype=np.int64), load_node, dnode
    )


def pack_loads(loads: tuple[PointLoad, ...]) -> tuple[IntArray, FloatArray]:
    """(lloc (nl,), lflt (nl, 6)) for the kernels."""
    lloc = np.array([1 if ld.frame == "local" else 0 for ld in loads], dtype=np.int64)
    lflt = np.zeros((len(loads), 6))
    for q, ld in enumerate(loads):
        lflt[q, :3] = ld.force
        lflt[q, 3:] = ld.moment
    return lloc, lflt
