"""Plants in a worker process: the worker function, ProcessPlant and CosseratPlant.

The worker (forked, :func:`cathsense.util.worker.start_worker`) builds one of the
thread-side plants of :mod:`cathsense.runtime.plant_cores` and answers the newest motor
angles. The first answer, every answer in blocking mode, the view and the stiffness go
through the pipe; non-blocking, after the first answer, requests and answers go through
shared memory under sequence counters (an int64 control array with the slots below, odd
while a side is writing), so the 1 kHz loop makes no system call and pickles nothing.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
from typing import Any

import numpy as np

from cathsense.devices.robot.plant import fd_stiffness
from cathsense.errors import CathsenseError
from cathsense.robot import Robot
from cathsense.runtime.plant_cores import CORES, PlantView
from cathsense.runtime.scene import SceneObstacle
from cathsense.util.types import FloatArray
from cathsense.util.worker import start_method, start_worker

# slots of the shared control array (int64)
_REQ, _ANS, _ANS_REQ, _FAIL, _VIEW = range(5)


class PlantSolveError(CathsenseError, RuntimeError):
    """A plant evaluation failed; the plant kept its previous answer."""


def _answer(plant: Any, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The plant's answer to theta; a failure a core absorbs (it returns its previous
    answer, counted in its ``failures``) raises here, so that the parent counts it and
    never takes the old tensions for these angles."""
    before = getattr(plant, "failures", 0)
    T, q = plant.tensions(theta)
    if getattr(plant, "failures", 0) != before:
        raise PlantSolveError(str(getattr(plant, "last_error", "the solve failed")))
    return T, q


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
        plant = CORES[kind](robot, **options)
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
            T, q = _answer(plant, msg)
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            continue
        conn.send(("ok", T, q, plant.view()))
        if shared is not None:
            break
    assert shared is not None
    ctl, req, ans = (np.frombuffer(a, dtype=d) for a, d in zip(shared, "qdd", strict=True))
    n3 = req.size
    # the parent's first shared request is sequence 2, posted as soon as it has the pipe's
    # answer: maybe before this line runs (a loaded machine), so start from 0, not from
    # what ctl[_REQ] says now (that missed it, and both sides then waited forever)
    last = 0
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
            T, q = _answer(plant, theta)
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
        if kind not in CORES:
            raise ValueError(f"kind: expected one of {', '.join(CORES)}, got {kind!r}")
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


__all__ = ["CosseratPlant", "PlantSolveError", "ProcessPlant"]
