"""A glove device emulated in Python on a pseudo-terminal (tests and ``glove test --emulator``).

It implements the device side of docs/glove-protocol.md exactly as the firmware
does: HELLO → HELLO_ACK (ready if the major version matches), COMMAND applied only
when ready, ALL_OFF, HEARTBEAT, a TELEMETRY reply to each valid host frame, and the
watchdog that switches all motors off when no valid frame came for 100 ms.

The host opens ``emulator.port`` with pyserial, so the real serial stack carries
the bytes. With ``link`` set, the port is a symlink to the pty (as udev's
/dev/serial/by-id links are): stopping the emulator removes it, a new emulator on
the same link makes the port "come back".
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

from cathsense.devices.glove.protocol import (
    AMP_MAX,
    FLAG_READY,
    FLAG_REJECTED,
    FLAG_WATCHDOG,
    FREQ_SCALE,
    N_CHANNELS,
    PROTOCOL_VERSION,
    Actuator,
    Frame,
    FrameDecoder,
    HelloAck,
    MsgType,
    Telemetry,
    encode_frame,
    pack_hello_ack,
    pack_telemetry,
    unpack_hello,
)

WATCHDOG_S = 0.1


@dataclass(frozen=True)
class Event:
    """Something the emulated device did: kind is hello, command, all_off or watchdog."""

    t_s: float
    kind: str
    amplitudes: tuple[int, ...]
    frequencies_dHz: tuple[int, ...]


class GloveEmulator:
    """The device side on a pty. ``start()`` then give ``port`` to the host; ``stop()``."""

    def __init__(
        self,
        link: str | Path | None = None,
        actuator: Actuator = Actuator.VOICE_COIL,
        version: tuple[int, int] = PROTOCOL_VERSION,
        watchdog_s: float = WATCHDOG_S,
    ) -> None:
        self.link = Path(link) if link is not None else None
        self.actuator = actuator
        self.version = version
        self.watchdog_s = watchdog_s
        self.decoder = FrameDecoder()
        self.amplitudes: tuple[int, ...] = (0,) * N_CHANNELS
        self.frequencies_dHz: tuple[int, ...] = (0,) * N_CHANNELS
        self.ready = False
        self.watchdog_tripped = False
        self.rejected = False
        self.events: list[Event] = []
        self.frames: list[Frame] = []
        self.dropped_tx = 0
        self._seq = 0
        self._t0 = time.monotonic()
        self._last_valid: float | None = None
        self._running = False
        self._master = -1
        self._slave = -1
        self.slave_name = ""
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def port(self) -> str:
        return str(self.link) if self.link is not None else self.slave_name

    def start(self) -> GloveEmulator:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: a byte pipe like a UART
        self.slave_name = os.ttyname(self._slave)
        os.set_blocking(self._master, False)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)
        self._running = True
        self._thread = threading.Thread(target=self._run, name="glove-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """The device goes away: the port disappears and the host's reads fail."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self.link is not None:
            with contextlib.suppress(FileNotFoundError):
                if os.readlink(self.link) == self.slave_name:
                    self.link.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    def __enter__(self) -> GloveEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- device behaviour -----------------------------------------------------------------

    def _apply(self, kind: str, amps: tuple[int, ...], freqs: tuple[int, ...]) -> None:
        with self._lock:
            self.amplitudes = amps
            self.frequencies_dHz = freqs
            self.events.append(Event(time.monotonic(), kind, amps, freqs))

    def _reply(self, ftype: MsgType, payload: bytes) -> None:
        ts = int((time.monotonic() - self._t0) * 1e6) & 0xFFFFFFFF
        data = encode_frame(Frame(ftype, self._seq, ts, payload))
        self._seq = (self._seq + 1) & 0xFFFF
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            self.dropped_tx += 1  # like a UART with nobody listening

    def _flags(self) -> int:
        return (
            (FLAG_READY if self.ready else 0)
            | (FLAG_WATCHDOG if self.watchdog_tripped else 0)
            | (FLAG_REJECTED if self.rejected else 0)
        )

    def _handle(self, f: Frame) -> None:
        self.frames.append(f)
        self._last_valid = time.monotonic()
        self.watchdog_tripped = False
        self.rejected = False
        if f.type == MsgType.HELLO:
            major, _minor = unpack_hello(f.payload)
            self.ready = major == self.version[0]
            ack = HelloAck(self.version, N_CHANNELS, int(self.actuator))
            self._reply(MsgType.HELLO_ACK, pack_hello_ack(ack))
            self._apply("hello", (0,) * N_CHANNELS, (0,) * N_CHANNELS)
            return
        if f.type == MsgType.COMMAND:
            if self.ready:
                vals = f.payload
                freqs = tuple(vals[3 * c] | vals[3 * c + 1] << 8 for c in range(N_CHANNELS))
                amps = tuple(vals[3 * c + 2] for c in range(N_CHANNELS))
                self._apply("command", amps, freqs)
            else:
                self.rejected = True
        elif f.type == MsgType.ALL_OFF:
            self._apply("all_off", (0,) * N_CHANNELS, (0,) * N_CHANNELS)
        elif f.type != MsgType.HEARTBEAT:
            self.rejected = True  # a device-to-host type sent by the host
        tel = Telemetry(
            f.seq, f.timestamp_us, self._flags(), self.decoder.crc_errors, self.amplitudes
        )
        self._reply(MsgType.TELEMETRY, pack_telemetry(tel))

    def _run(self) -> None:
        while self._running:
            try:
                r, _, _ = select.select([self._master], [], [], 0.002)
            except (OSError, ValueError):
                break
            if r:
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError:
                    data = b""
                    time.sleep(0.002)
                for f in self.decoder.feed(data):
                    self._handle(f)
            last = self._last_valid
            if (
                last is not None
                and not self.watchdog_tripped
                and time.monotonic() - last >= self.watchdog_s
            ):
                self.watchdog_tripped = True
                if any(self.amplitudes):
                    self._apply("watchdog", (0,) * N_CHANNELS, (0,) * N_CHANNELS)

    # --- inspection -----------------------------------------------------------------------

    @property
    def amplitude(self) -> tuple[float, ...]:
        return tuple(a / AMP_MAX for a in self.amplitudes)

    @property
    def frequency_Hz(self) -> tuple[float, ...]:
        return tuple(f / FREQ_SCALE for f in self.frequencies_dHz)

    def events_of(self, kind: str) -> list[Event]:
        with self._lock:
            return [e for e in self.events if e.kind == kind]
