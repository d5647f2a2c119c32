"""The plants that run in the caller's thread, and what a plant looks like (ground truth).

- :class:`PlantView`: the backbone samples and the contact forces of one state.
- :class:`QuasiStaticPlant`: constant-curvature robot with point-penalty contacts solved
  by Broyden's method (the policy is in :mod:`cathsense.runtime.plants`).
- :class:`CosseratCore`: the reference simulator (``Simulator.solve_motors``) as a plant,
  2–5 ms a solve; :class:`cathsense.runtime.plant_process.CosseratPlant` runs it in a
  worker process.
- ``CORES``: the plants a worker process can build, by kind.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import (
    arc_points,
    backbone_points,
    cable_stretch,
    forward,
    pulls_from_motor_angles,
    q_from_uv,
    uv_from_pulls,
)
from cathsense.robot import Robot
from cathsense.runtime.scene import Scene, SceneObstacle, contact_loads
from cathsense.statics import PointLoad, QuasiStaticModel
from cathsense.util.types import FloatArray

if TYPE_CHECKING:
    from cathsense.sim import SimResult


@dataclass(frozen=True)
class PlantView:
    """What the plant looks like now (ground truth).

    q: (N, 2); backbone_m: (K, 3) samples from the base to the tip in {0};
    contact_points_m, contact_forces_N: (C, 3) per contact, in {0}; contact_units: (C,)
    1-based unit of each contact.
    """

    q: FloatArray
    backbone_m: FloatArray
    contact_points_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    contact_forces_N: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    contact_units: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))


def _obstacles(scene: Scene | None, obstacles: tuple[SceneObstacle, ...] | None) -> tuple:
    if scene is not None and obstacles is not None:
        raise ValueError("scene, obstacles: give one or neither")
    if scene is not None:
        return scene.obstacles
    return tuple(obstacles or ())


class QuasiStaticPlant:
    """Constant-curvature robot with point-penalty contacts (see the module docstring).

    robot; scene or obstacles: the tissue; samples_per_unit: grid on which each unit's
    deepest point is searched (refined by a parabola); iterations, relaxation: of the
    fixed point per call; form: the statics' load form ("mean" or "base").
    """

    def __init__(
        self,
        robot: Robot,
        scene: Scene | None = None,
        obstacles: tuple[SceneObstacle, ...] | None = None,
        *,
        samples_per_unit: int = 17,
        iterations: int = 2,
        relaxation: float = 0.5,
        form: str = "mean",
    ) -> None:
        self.robot = robot
        self.obstacles: tuple[SceneObstacle, ...] = _obstacles(scene, obstacles)
        if samples_per_unit < 3:
            raise ValueError(f"samples_per_unit: must be >= 3, got {samples_per_unit}")
        if iterations < 1:
            raise ValueError(f"iterations: must be >= 1, got {iterations}")
        if not 0.0 < relaxation <= 1.0:
            raise ValueError(f"relaxation: must lie in (0, 1], got {relaxation}")
        self.iterations = iterations
        self.relaxation = relaxation
        self._model = QuasiStaticModel(robot, form=form)  # type: ignore[arg-type]
        self._sig = np.linspace(0.0, 1.0, samples_per_unit)
        self._r_rod = 0.5 * max(u.backbone_diameter for u in robot.units)
        self._uv: FloatArray | None = None
        self._loads: list[PointLoad] = []
        self._lock = threading.Lock()
        self._view: PlantView | None = None
        self.evaluations = 0
        self.h_evaluations = 0  # of the balance (the cost of the solve)
        self.max_step_rad = 0.05
        self.max_iterations = 30  # per call, while the step is above tolerance_rad
        self.tolerance_rad = 1e-5
        self._last: tuple[FloatArray, FloatArray] | None = None
        self._J = np.eye(2 * robot.n_units)
        self._ppr = robot.actuation.pull_per_rad
        self._EA = robot.cables.axial_stiffness
        self._T_last = np.zeros((robot.n_units, 3))
        n = robot.n_units
        basis = np.eye(3 * n).reshape(3 * n, n, 3)
        cols = uv_from_pulls(robot, pulls_from_motor_angles(robot, basis))  # (3N, N, 2)
        self._L = cols.reshape(3 * n, 2 * n).T  # (2N, 3N): θ → uv without stretch

    def contacts(self, q: FloatArray) -> list[PointLoad]:
        """The obstacles' point loads (0-based units, frame {0}) at joint variables q."""
        return contact_loads(self.robot, q, self.obstacles, self._sig, self._r_rod)

    def _h(self, uv: FloatArray) -> tuple[FloatArray, FloatArray, list[PointLoad]]:
        """The stretch part of the fixed point: (uv shift (N, 2), tensions (N, 3), loads)."""
        self.h_evaluations += 1
        q = q_from_uv(uv)
        loads = self.contacts(q)
        T = self._model.tensions(q, loads)
        return uv_from_pulls(self.robot, cable_stretch(self.robot, T)), T, loads

    def _jacobian(self, uv: FloatArray) -> FloatArray:
        """The residual's Jacobian (2N, 2N) at uv by forward differences (θ-independent)."""
        n = self.robot.n_units
        h0, _, _ = self._h(uv)
        J = np.empty((2 * n, 2 * n))
        eps = 1e-5
        for k in range(2 * n):
            d = np.zeros(2 * n)
            d[k] = eps
            hk, _, _ = self._h(uv + d.reshape(n, 2))
            J[:, k] = -(hk - h0).ravel() / eps - d / eps
        return J

    def tensions(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        theta = np.asarray(motor_rad, dtype=float)
        n = self.robot.n_units
        # The fixed point uv = L·θ − h(uv): L·θ is the stretch-free driving-space map
        # (linear), h the cables' stretch under the tensions the balance needs at uv.
        # Solved by Broyden's method with the residual r(uv) = L·θ − h(uv) − uv, its
        # Jacobian (independent of θ) carried across calls.
        base = (self._L @ theta.ravel()).reshape(n, 2)
        # the unwound cable is ℓ_free − w long, so it stretches w·T/EA less than the
        # straight-robot length would (kinematics.driving): with the last call's tensions
        # (exact at rest, a step behind in a transient; it is ~1 % of the stretch)
        base = base + uv_from_pulls(self.robot, theta * self._ppr * self._T_last / self._EA)
        first = self._uv is None
        if self._uv is None:
            self._uv = base.copy()
            self._J = self._jacobian(self._uv)
        uv = self._uv
        T = np.zeros((n, 3))
        loads: list[PointLoad] = []
        q_eval = q_from_uv(uv)
        refreshed = first
        r_prev = np.inf
        for k in range(100 if first else self.max_iterations):
            h, T, loads = self._h(uv)
            q_eval = q_from_uv(uv)
            rest = (-h - uv).ravel()  # the θ-independent part of the residual
            r = base.ravel() + rest
            r_norm = float(np.max(np.abs(r)))
            if r_norm > r_prev and not refreshed:
                # the residual grew: Broyden's Jacobian no longer describes the balance
                # (a contact made or lost between calls); the finite-difference one,
                # once per call, before it can drive a limit cycle through the tissue
                self._J = self._jacobian(uv)
                self._last = None
                refreshed = True
            elif self._last is not None:
                s_prev, rest_prev = self._last
                y = rest - rest_prev
                ss = float(s_prev @ s_prev)
                if ss > 1e-24:
                    self._J += np.outer(y - self._J @ s_prev, s_prev) / ss
            r_prev = r_norm
            try:
                step = -np.linalg.solve(self._J, r)
            except np.linalg.LinAlgError:
                step = self.relaxation * r
            big = float(np.max(np.abs(step)))
            if big > self.max_step_rad:
                step *= self.max_step_rad / big
            uv = uv + step.reshape(n, 2)
            self._last = (step, rest)
            # ``iterations`` per call while it tracks; more until it has settled
            if k + 1 >= self.iterations and big < (1e-10 if first else self.tolerance_rad):
                break
        if not (np.all(np.isfinite(uv)) and np.all(np.isfinite(T))):
            raise FloatingPointError("quasi-static plant: non-finite state")
        self._uv = uv
        self._T_last = T
        self._loads = loads
        self.evaluations += 1
        with self._lock:
            self._view = None  # built lazily by view()
            self._q_last = q_eval
            self._loads_last = list(loads)
        return T, q_eval

    def view(self) -> PlantView | None:
        """The latest state (computed on demand, so the loop does not pay for it)."""
        with self._lock:
            if self._view is not None:
                return self._view
            if self._uv is None:
                return None
            q, loads = self._q_last, self._loads_last
        frames = forward(self.robot, q)
        pts = np.array(
            [arc_points(self.robot, q, ld.unit, [ld.sigma], frames)[0, :3, 3] for ld in loads]
        ).reshape(-1, 3)
        view = PlantView(
            q,
            backbone_points(self.robot, q, 12),
            pts,
            np.array([ld.force for ld in loads]).reshape(-1, 3),
            np.array([ld.unit + 1 for ld in loads], dtype=np.int64),
        )
        with self._lock:
            self._view = view
        return view


class CosseratCore:
    """The reference simulator as a plant in the caller's thread (slow: 2–5 ms a solve).

    A slack cable carries no tension (its motor angle is free until it is taut again). A
    failed solve (no convergence) keeps the previous answer and is counted in
    ``failures``; the next one starts cold, by continuation. The first solve must succeed.
    """

    def __init__(
        self,
        robot: Robot,
        scene: Scene | None = None,
        obstacles: tuple[SceneObstacle, ...] | None = None,
        *,
        steps_per_unit: int = 16,
    ) -> None:
        from cathsense.sim import SimOptions, Simulator

        self.robot = robot
        self.obstacles: tuple[SceneObstacle, ...] = _obstacles(scene, obstacles)
        self._shapes = tuple(o.shape for o in self.obstacles)
        self._sim = Simulator(robot, SimOptions(steps_per_unit=steps_per_unit))
        self._last: tuple[FloatArray, FloatArray] | None = None
        self._contact: SimResult | None = None  # obstacle friction's history
        self._view: PlantView | None = None
        self._cold = True  # the next solve starts from no warm state
        self.failures = 0
        self.last_error: str | None = None

    def tensions(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        from cathsense.sim import SimulationError

        theta = np.asarray(motor_rad, float)
        try:
            if self._cold and self._shapes:
                # continuation for a cold answer (the first, or after a failure): the free
                # shape first, then the obstacles from that warm start (a cold solve deep
                # in contact diverges, and every later one with it)
                self._sim.solve_motors(theta, allow_slack=True)
            res = self._sim.solve_motors(
                theta, obstacles=self._shapes, previous_contact=self._contact, allow_slack=True
            )
        except (SimulationError, FloatingPointError, np.linalg.LinAlgError) as exc:
            self.failures += 1
            self.last_error = str(exc)
            self._sim.forget()
            self._cold = True
            if self._last is None:
                raise
            return self._last[0].copy(), self._last[1].copy()
        self._cold = False
        pts, forces = [], []
        for c in res.contacts:
            if c.in_contact and np.all(np.isfinite(c.centroid_m)):
                pts.append(c.centroid_m)
                forces.append(c.total_force_N)
        cp = np.array(pts).reshape(-1, 3)
        pos = res.positions_m
        units = np.zeros(0, np.int64)
        if len(cp):
            k = np.argmin(np.linalg.norm(pos[None] - cp[:, None], axis=2), axis=1)
            per = (len(pos) - 1) / self.robot.n_units
            units = np.clip(np.ceil(k / per), 1, self.robot.n_units).astype(np.int64)
        self._view = PlantView(res.q, pos, cp, np.array(forces).reshape(-1, 3), units)
        self._last = (res.tensions_N, res.q)
        self._contact = res
        return res.tensions_N.copy(), res.q.copy()

    def view(self) -> PlantView | None:
        return self._view


# the plants a worker process builds, by kind (ProcessPlant, the worker function)
CORES = {"quasistatic": QuasiStaticPlant, "cosserat": CosseratCore}

__all__ = ["CORES", "CosseratCore", "PlantView", "QuasiStaticPlant"]
