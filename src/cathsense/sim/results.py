"""Result records and errors of the reference simulator."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.errors import CathsenseError
from cathsense.util.types import FloatArray

IntArray = NDArray[np.int64]


class SimulationError(CathsenseError, ValueError):
    """Base class of the simulator's errors (a ValueError, so CLIs print one line)."""


class ConvergenceError(SimulationError):
    """The shooting Newton method did not converge; carries its residual and iterations."""

    def __init__(self, hold: str, residual: float, iterations: int) -> None:
        super().__init__(
            f"{hold} solve did not converge: residual {residual:.3e} after {iterations} iterations"
        )
        self.hold = hold
        self.residual = residual
        self.iterations = iterations

    def __reduce__(self) -> tuple[type[ConvergenceError], tuple[str, float, int]]:
        # picklable with its arguments, so a worker process can report it
        return (type(self), (self.hold, self.residual, self.iterations))


class ImpossibleRequestError(SimulationError):
    """The request cannot be met physically (joint limit, a cable would have to push)."""


@dataclass(frozen=True)
class LoadReport:
    """Ground truth for one external load.

    point_m (3,) application point in {0}; force_N, moment_Nm (3,) the load in {0};
    torque_about_unit_base_Nm (N, 3): torque about o_(i−1) in {0} for every unit i;
    torque_about_unit_base_local_Nm (N, 3): the same in frame {i−1} of each unit.
    """

    unit: int
    sigma: float
    point_m: FloatArray
    force_N: FloatArray
    moment_Nm: FloatArray
    torque_about_unit_base_Nm: FloatArray
    torque_about_unit_base_local_Nm: FloatArray


@dataclass(frozen=True)
class ContactReport:
    """One obstacle's contact: force density (K+1, 3) N/m at the nodes, total force (3,) in N
    and the force-weighted centroid (3,) in m (NaN when not touching), all in {0}.

    The totals are normal + tangential (friction): normal_/tangential_force_density_N_m
    (K+1, 3) and normal_/tangential_force_N (3,) split them. The friction is lumped at the nodes
    (cathsense.sim.rod): its density is a node's point force over its trapezoid weight, and
    tangential_force_N is exactly the sum of the point forces the rod felt.
    """

    force_density_N_m: FloatArray
    total_force_N: FloatArray
    centroid_m: FloatArray
    in_contact: bool
    normal_force_density_N_m: FloatArray
    tangential_force_density_N_m: FloatArray
    normal_force_N: FloatArray
    tangential_force_N: FloatArray


@dataclass(frozen=True)
class ContactState:
    """Obstacle-friction memory after a solve, for the next one: s_m (K+1,) node arc lengths,
    anchors_m (K+1, 3) in {0} each node's stick point (the node itself where it slid past the
    slip lag or is not in frictional contact). A next solve on another grid interpolates in s."""

    s_m: FloatArray
    anchors_m: FloatArray


@dataclass(frozen=True)
class FrictionState:
    """The cables' friction state after a motors-hold solve, for the next one.

    tension_end_N, tension_motor_N (N, 3); wrap_rad (N, 3) the wrap angles Θ_ij; mode (N, 3):
    +1 sliding towards the motor, −1 sliding away, 0 stuck; unstretched_inside_m (N, 3) λ, the
    unstretched cable length inside the robot (the slip is its change); slip_m (N, 3) the
    change of λ over this solve (> 0: drawn into the robot).
    """

    tension_end_N: FloatArray
    tension_motor_N: FloatArray
    wrap_rad: FloatArray
    mode: IntArray
    unstretched_inside_m: FloatArray
    slip_m: FloatArray


@dataclass(frozen=True)
class SimResult:
    """A converged equilibrium.

    s_m (K+1,) arc length (reference) of the samples; positions_m (K+1, 3); rotations
    (K+1, 3, 3) material frames R_0_s; force_N, moment_Nm (K+1, 3) the backbone's internal
    wrench (distal on proximal, in {0}; at a unit boundary the value distal of it);
    tensions_N (N, 3); T_0_i (N+1, 4, 4) base and end-disk poses; q (N, 2) joint variables
    (α_i, β_i) extracted from the end-disk z-axes; M_Nm (N, 2) driving moments of PHYSICS.md §4;
    cable_path_m (N, 3) each cable's path length inside the robot; loads, contacts; residual
    (scaled, ∞-norm) and Newton iterations (residual evaluations in brackets: evaluations);
    friction: the cables' friction state (motors hold with cable friction, else None);
    contact_state: the obstacles' friction memory (any obstacle with friction > 0, else None),
    pass this result as ``previous_contact`` to the next solve.
    """

    hold: str
    s_m: FloatArray
    positions_m: FloatArray
    rotations: FloatArray
    force_N: FloatArray
    moment_Nm: FloatArray
    tensions_N: FloatArray
    T_0_i: FloatArray
    q: FloatArray
    M_Nm: FloatArray
    cable_path_m: FloatArray
    loads: tuple[LoadReport, ...]
    contacts: tuple[ContactReport, ...]
    residual: float
    iterations: int
    evaluations: int
    friction: FrictionState | None = None
    contact_state: ContactState | None = None

    @property
    def tip_position_m(self) -> FloatArray:
        return self.T_0_i[-1, :3, 3]

    @property
    def tip_rotation(self) -> FloatArray:
        return self.T_0_i[-1, :3, :3]
