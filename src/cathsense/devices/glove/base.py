"""The glove device interface every backend implements."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

from cathsense.devices.glove.protocol import Telemetry
from cathsense.errors import CathsenseError
from cathsense.render.vibrotactile import ALL_OFF, GloveCommand
from cathsense.util.closing import Closeable


class GloveError(CathsenseError, RuntimeError):
    """A glove device could not be opened, or failed in a way the caller must know about."""


class GloveDevice(Closeable):
    """Six vibrotactile channels in MOTOR_NAMES order.

    ``send`` returns True when the command went out and False when the link is down
    (a backend that reconnects keeps trying in the background; the caller keeps
    sending). ``close`` switches every motor off first. Use as a context manager.
    """

    interface: str = "?"

    @abstractmethod
    def send(self, command: GloveCommand) -> bool:
        """Command all six motors at once."""

    def all_off(self) -> bool:
        return self.send(ALL_OFF)

    @abstractmethod
    def close(self) -> None:
        """All motors off, then release the device. Idempotent."""

    def telemetry(self) -> Telemetry | None:
        """The device's latest acknowledgement/state, if it reports one."""
        return None

    def wait_ack(self, timeout_s: float = 0.5, seq: int | None = None) -> Telemetry | None:
        """Block until the device answers frame ``seq`` (default the last sent) or a later one.

        None on timeout; a reply with ``.rejected`` set means the frame was refused.
        """
        return self.telemetry()

    def replies_since(self, seq: int | None = None) -> list[Telemetry]:
        """The replies kept (oldest first) that answer frame ``seq`` or a later one."""
        t = self.telemetry()
        return [] if t is None else [t]

    @property
    def connected(self) -> bool:
        return True

    def info(self) -> dict[str, Any]:
        return {"interface": self.interface}
