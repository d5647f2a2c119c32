"""Plants for the ``sim`` robot backend over the project's models, with scene obstacles.

Both implement :class:`cathsense.devices.robot.plant.Plant` (``tensions(motor_rad) ->
(tensions_N (N, 3), q (N, 2))``) and are registered there on import of this module as
``quasistatic`` and ``cosserat``. Both also answer :meth:`view` (backbone samples and the
contact forces, ground truth for the live view and tests).

- :class:`QuasiStaticPlant` (fast, in the caller's thread): the backbone is a chain of
  circular arcs (PHYSICS.md §2). Each obstacle pushes on each unit at that unit's deepest
  point with a penalty force k·depth along the obstacle's normal; the cables balance the
  loads with the mean-form tensions of :class:`cathsense.statics.QuasiStaticModel`
  (eq. 17). The motors hold motor angles, not joint variables: the cables stretch under
  their tension (T·ℓ/EA), so a contact pushes the robot back. The joint variables solve
  q = joints_from_motor_angles(θ, T(q)) by Broyden's method from the previous call's
  answer: at least ``iterations`` per call, more (up to ``max_iterations``) until the step
  is below ``tolerance_rad``, and the finite-difference Jacobian again when the residual
  grows (a contact made or lost between calls). Every answer is then the balance at its
  motor angles, also when they jump (a starved worker), never a transient of the solver.
- :class:`CosseratPlant` (the reference simulator, Cosserat rod with compliant obstacles,
  ``Simulator.solve_motors``): 2–5 ms per warm solve, so it runs in a worker **process**
  (its compiled kernels hold the GIL, which would stall a 1 kHz loop in a thread). Every
  ``tensions`` call posts the latest motor angles and returns the newest finished solve;
  the first call blocks until the first solve is done. A solve that fails (no convergence,
  a slack cable) keeps the previous answer and is counted in ``failures``.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cathsense.devices.robot.plant import fd_stiffness, register_plant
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
from cathsense.util.worker import start_method, start_worker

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


# --- plants in a worker process ---------------------------------------------------------------


class CosseratCore:
    """The reference simulator as a plant in the caller's thread (slow: 2–5 ms a solve).

    A failed solve (no convergence, a slack cable) keeps the previous answer and is
    counted in ``failures``; the first solve must succeed.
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
        self.failures = 0
        self.last_error: str | None = None

    def tensions(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        from cathsense.sim import SimulationError

        theta = np.asarray(motor_rad, float)
        try:
            if self._last is None and self._shapes:
                # continuation for the first answer: the free shape first, then the
                # obstacles from that warm start (a cold solve deep in contact diverges)
                self._sim.solve_motors(theta)
            res = self._sim.solve_motors(
                theta, obstacles=self._shapes, previous_contact=self._contact
            )
        except (SimulationError, FloatingPointError, np.linalg.LinAlgError) as exc:
            self.failures += 1
            self.last_error = str(exc)
            self._sim.forget()
            if self._last is None:
                raise
            return self._last[0].copy(), self._last[1].copy()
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


_CORES = {"quasistatic": QuasiStaticPlant, "cosserat": CosseratCore}


# slots of the shared control array (int64)
_REQ, _ANS, _ANS_REQ, _FAIL, _VIEW = range(5)


def _worker(
    conn: Any,
    kind: str,
    robot: Robot,
    options: dict[str, Any],
    shared: tuple[Any, Any, Any] | None = None,
) -> None:
    """Answer the newest motor angles until told to stop (runs in the worker process).

    Through the pipe (blocking mode, and always the first answer): one answer with the
    view per request. With ``shared`` (non-blocking mode) after the first answer: the
    request and the answer go through shared memory under sequence counters (no system
    call and no pickling on the loop's side), the view through the pipe when asked for.
    """
    try:
        plant = _CORES[kind](robot, **options)
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    while True:
        msg = conn.recv()
        if isinstance(msg, tuple):  # ("stiffness", θ): asked once, before any answer
            try:
                K = fd_stiffness(plant, msg[1])
                conn.send(("stiffness", K))
            except Exception as exc:
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
            continue
        while conn.poll():  # only the newest set of motor angles matters
            msg = conn.recv()
        if msg is None:
            return
        try:
            T, q = plant.tensions(msg)
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            continue
        conn.send(("ok", T, q, plant.view()))
        if shared is not None:
            break
    assert shared is not None
    ctl, req, ans = (np.frombuffer(a, dtype=d) for a, d in zip(shared, "qdd", strict=True))
    n3 = req.size
    last = int(ctl[_REQ])
    while True:
        # the poll doubles as the idle wait (a request waits ≤ 1 ms; the plant's
        # period is 5–10 ms)
        if conn.poll(1e-3) and conn.recv() is None:
            return
        if ctl[_VIEW]:
            ctl[_VIEW] = 0
            conn.send(("view", plant.view()))
        s1 = int(ctl[_REQ])
        if s1 == last or s1 % 2:
            continue
        theta = req.reshape(-1, 3).copy()
        if int(ctl[_REQ]) != s1:  # overwritten while copying: take the next one
            continue
        last = s1
        try:
            T, q = plant.tensions(theta)
        except Exception as exc:
            ctl[_FAIL] += 1
            with contextlib.suppress(Exception):
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
            ctl[_ANS_REQ] = s1
            continue
        ctl[_ANS] += 1  # odd: writing
        ans[:n3] = np.ravel(T)
        ans[n3:] = np.ravel(q)
        ctl[_ANS_REQ] = s1
        ctl[_ANS] += 1  # even: complete


class ProcessPlant:
    """A plant (``kind``: "quasistatic" or "cosserat") in a worker process.

    Every ``tensions`` call posts the latest motor angles (if the worker is idle) and
    returns the newest finished answer at once; with ``blocking`` it waits for the answer
    to these angles (deterministic, for runs on a virtual clock). The first call always
    waits (up to ``first_timeout_s``: the first solve may compile kernels).
    Non-blocking, requests and answers go through shared memory (the 1 kHz loop makes no
    system call and pickles nothing for them); :meth:`view` asks the worker for a fresh
    view and returns the newest one received. Call :meth:`close` when done.
    """

    def __init__(
        self,
        robot: Robot,
        kind: str = "quasistatic",
        *,
        blocking: bool = False,
        first_timeout_s: float = 120.0,
        **options: Any,
    ) -> None:
        if kind not in _CORES:
            raise ValueError(f"kind: expected one of {', '.join(_CORES)}, got {kind!r}")
        self.robot = robot
        self.kind = kind
        self.blocking = blocking
        self.first_timeout_s = first_timeout_s
        scene = options.get("scene")
        self.obstacles: tuple[SceneObstacle, ...] = (
            scene.obstacles if scene is not None else tuple(options.get("obstacles") or ())
        )
        # fork: no re-import of the caller's __main__ (spawn needs an import guard there);
        # build the plant before starting threads of your own (the system builder does)
        ctx = mp.get_context(start_method("fork"))
        n3 = 3 * robot.n_units
        shared = None
        if not blocking:
            shared = (
                ctx.RawArray("q", 8),
                ctx.RawArray("d", n3),
                ctx.RawArray("d", n3 + 2 * n3 // 3),
            )
            self._ctl, self._req, self._ans = (
                np.frombuffer(a, dtype=d) for a, d in zip(shared, "qdd", strict=True)
            )
        self._shared = shared is not None
        self._worker = start_worker(
            _worker, (kind, robot, options, shared), name=f"cathsense-{kind}-plant"
        )
        self._conn = self._worker.conn
        self._T: FloatArray | None = None
        self._q: FloatArray | None = None
        # the motor angles the newest answer belongs to, and those of the request posted
        self.answer_motor_rad: FloatArray | None = None
        self._posted: FloatArray | None = None
        self._view: PlantView | None = None
        self._busy = False
        self._req_seq = 0
        self._ans_seen = 0
        self._pipe_lock = threading.Lock()
        self.answers = 0
        self._failures = 0
        self.last_error: str | None = None

    @property
    def failures(self) -> int:
        """Plant evaluations that failed (the previous answer was kept)."""
        return self._failures + (int(self._ctl[_FAIL]) if self._shared else 0)

    def _take(self, msg: tuple) -> None:
        if msg[0] == "view":
            self._view = msg[1]
            return
        self._busy = False
        if msg[0] == "ok":
            self._T, self._q, self._view = np.asarray(msg[1]), np.asarray(msg[2]), msg[3]
            self.answer_motor_rad = self._posted
            self.answers += 1
        else:
            self._failures += 1
            self.last_error = str(msg[1])

    def _wait(self, timeout_s: float) -> None:
        if not self._conn.poll(timeout_s):
            raise RuntimeError(f"{self.kind} plant: no answer within {timeout_s:g} s")
        self._take(self._conn.recv())

    def tensions(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._shared and self._T is not None:
            return self._tensions_shared(motor_rad)
        theta = np.array(motor_rad, dtype=float)
        with self._pipe_lock:
            while self._conn.poll():
                self._take(self._conn.recv())
            if self.blocking and self._busy:
                self._wait(self.first_timeout_s)
            if not self._busy:
                self._conn.send(theta)
                self._posted = theta
                self._busy = True
            if self._T is None or self.blocking:
                self._wait(self.first_timeout_s)
                if self._T is None:
                    raise RuntimeError(f"{self.kind} plant: first answer failed: {self.last_error}")
        assert self._T is not None and self._q is not None
        if self._shared:  # the worker now serves through shared memory
            self._req_seq = self._ans_seen = 0
        return self._T.copy(), self._q.copy()

    def _tensions_shared(self, motor_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        ctl, n = self._ctl, self.robot.n_units
        a = int(ctl[_ANS])
        if a != self._ans_seen and a % 2 == 0:
            vals = self._ans.copy()
            if int(ctl[_ANS]) == a:  # not overwritten while copying
                self._T = vals[: 3 * n].reshape(n, 3)
                self._q = vals[3 * n :].reshape(n, 2)
                self._ans_seen = a
                # one request in flight at a time: the answer is to the last one posted
                self.answer_motor_rad = self._posted
                self.answers += 1
        if int(ctl[_ANS_REQ]) == self._req_seq:  # the worker is idle: post these angles
            ctl[_REQ] = self._req_seq + 1  # odd: writing
            self._req[:] = np.ravel(motor_rad)
            self._posted = np.array(motor_rad, dtype=float)
            self._req_seq += 2
            ctl[_REQ] = self._req_seq
        assert self._T is not None and self._q is not None
        return self._T.copy(), self._q.copy()

    def stiffness(self, motor_rad: FloatArray) -> FloatArray:
        """∂T/∂θ (3N, 3N) at ``motor_rad`` by the worker's finite differences (2·3N
        solves); only before the first ``tensions`` call (the worker then serves answers)."""
        if self._T is not None:
            raise RuntimeError(f"{self.kind} plant: stiffness only before the first answer")
        with self._pipe_lock:
            self._conn.send(("stiffness", np.array(motor_rad, dtype=float)))
            if not self._conn.poll(self.first_timeout_s):
                raise RuntimeError(
                    f"{self.kind} plant: no stiffness within {self.first_timeout_s:g} s"
                )
            msg = self._conn.recv()
        if msg[0] != "stiffness":
            raise RuntimeError(f"{self.kind} plant: stiffness failed: {msg[1]}")
        return np.asarray(msg[1], dtype=float)

    def view(self) -> PlantView | None:
        if self._shared and self._T is not None:
            with self._pipe_lock:
                while self._conn.poll():
                    self._take(self._conn.recv())
            self._ctl[_VIEW] = 1  # a fresh one for the next call
        return self._view

    def close(self) -> None:
        self._worker.close()


class CosseratPlant(ProcessPlant):
    """The reference simulator with the scene's obstacles, in a worker process."""

    def __init__(self, robot: Robot, **options: Any) -> None:
        super().__init__(robot, "cosserat", **options)


register_plant("quasistatic", "cathsense.runtime.plants:QuasiStaticPlant")
register_plant("cosserat", "cathsense.runtime.plants:CosseratPlant")
register_plant("quasistatic-process", "cathsense.runtime.plants:ProcessPlant")

__all__ = ["CosseratCore", "CosseratPlant", "PlantView", "ProcessPlant", "QuasiStaticPlant"]
