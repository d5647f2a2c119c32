"""The loop's outputs to the operator: the glove (with keep-alive) and the master's torque.

- The glove gets a command when it changes, and an unchanged one again every
  ``keepalive_s`` (the device's own watchdog switches it off without them). A send that
  fails counts as the link being down; the caller trips once it has been down for the
  watchdog time, or at once on an exception.
- The master's torque feedback is sent when it changes and zeroed once when it ends.
- :meth:`Outputs.safe` puts both, and the robot, in their safe state from any thread.
"""

from __future__ import annotations

import contextlib
import math
import threading

import numpy as np

from cathsense.devices.glove.base import GloveDevice
from cathsense.devices.master.base import MasterDevice
from cathsense.devices.robot.base import RobotBackend
from cathsense.render import ALL_OFF, GloveCommand
from cathsense.util.types import FloatArray


class Outputs:
    """Glove, master feedback and the robot's hold, behind one device lock.

    recorder: optional; glove commands and master feedback are recorded when sent.
    """

    def __init__(
        self,
        backend: RobotBackend,
        master: MasterDevice,
        glove: GloveDevice | None,
        keepalive_s: float,
        recorder: object | None = None,
    ) -> None:
        self.backend = backend
        self.master = master
        self.glove = glove
        self.keepalive_s = keepalive_s
        self.recorder = recorder
        self.lock = threading.Lock()  # every device call of the loop and the watchdog
        self.glove_cmd: GloveCommand = ALL_OFF
        self._glove_sent_t = -math.inf
        self.glove_down_since: float | None = None
        self.feedback_Nm: FloatArray = np.zeros(3)

    def send_glove(self, cmd: GloveCommand, t: float) -> tuple[bool, str | None]:
        """(sent, error): error is the exception text, or "link down" after a refusal."""
        if self.glove is None:
            return False, None
        if cmd == self.glove_cmd and t - self._glove_sent_t < self.keepalive_s:
            return False, None
        try:
            with self.lock:
                ok = self.glove.send(cmd)
        except Exception as exc:
            ok, err = False, f"{type(exc).__name__}: {exc}"
        else:
            err = "link down"
        if ok:
            self.glove_cmd, self._glove_sent_t = cmd, t
            self.glove_down_since = None
            if self.recorder is not None:
                self.recorder.glove_command(t, cmd)  # type: ignore[attr-defined]
            return True, None
        if self.glove_down_since is None:
            self.glove_down_since = t
        return False, err

    def feedback(self, torque_Nm: FloatArray, t: float) -> None:
        """Send the master's torque feedback (3,) N·m."""
        self.feedback_Nm = torque_Nm
        try:
            self.master.render_wrench(np.zeros(3), torque_Nm)
        except Exception:
            return
        if self.recorder is not None:
            self.recorder.master_feedback(t, np.zeros(3), torque_Nm)  # type: ignore[attr-defined]

    def safe(self, fault: str | None) -> None:
        """Glove all-off, robot held, master feedback zero (best effort, any thread)."""
        got = self.lock.acquire(timeout=0.002)
        try:
            if self.glove is not None:
                with contextlib.suppress(Exception):
                    self.glove.send(ALL_OFF)
                    self.glove_cmd = ALL_OFF
            with contextlib.suppress(Exception):
                self.backend.hold(fault)
        finally:
            if got:
                self.lock.release()
        with contextlib.suppress(Exception):
            self.master.render_wrench(np.zeros(3), np.zeros(3))
        self.feedback_Nm = np.zeros(3)


__all__ = ["Outputs"]
