"""In-process glove: keeps the commanded state and its history (virtual environment, tests)."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

from cathsense.devices.glove.base import GloveDevice, GloveError
from cathsense.devices.glove.protocol import (
    FLAG_READY,
    Telemetry,
    quantise_command,
    seq_at_or_after,
)
from cathsense.render.vibrotactile import ALL_OFF, GloveCommand


class SimGlove(GloveDevice):
    """history: list of (time_s, GloveCommand) for every command sent, close's all-off included."""

    interface = "sim"

    def __init__(self, clock: Callable[[], float] = time.monotonic, **_: Any) -> None:
        self._clock = clock
        self.state: GloveCommand = ALL_OFF
        self.history: list[tuple[float, GloveCommand]] = []
        self.closed = False
        self._seq = 0
        self._replies: deque[Telemetry] = deque(maxlen=256)

    @property
    def last_seq(self) -> int:
        """The ack_seq of the reply to the last command (an ideal device answers at once)."""
        return self._seq

    def send(self, command: GloveCommand) -> bool:
        if self.closed:
            raise GloveError("sim glove: send after close")
        if not isinstance(command, GloveCommand):
            raise TypeError(f"command: expected GloveCommand, got {type(command).__name__}")
        quantise_command(command.frequency_Hz, command.amplitude)  # same checks as the wire
        self.state = command
        self.history.append((self._clock(), command))
        self._seq = (self._seq + 1) & 0xFFFF
        self._replies.append(self.telemetry())
        return True

    def close(self) -> None:
        if not self.closed:
            self.send(ALL_OFF)
            self.closed = True

    def telemetry(self) -> Telemetry:
        _, amps = quantise_command(self.state.frequency_Hz, self.state.amplitude)
        return Telemetry(self._seq, 0, FLAG_READY, 0, amps)

    def wait_ack(self, timeout_s: float = 0.5, seq: int | None = None) -> Telemetry:
        return self.telemetry()

    def replies_since(self, seq: int | None = None) -> list[Telemetry]:
        return [t for t in self._replies if seq is None or seq_at_or_after(t.ack_seq, seq)]
