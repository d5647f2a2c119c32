"""A glove device emulated in Python on a pseudo-terminal (tests and ``glove test --emulator``).

It implements the device side of docs/glove-protocol.md exactly as the firmware's
``glove_core.c`` does: HELLO → HELLO_ACK (ready if the major version matches), COMMAND
applied only when ready and in range, ALL_OFF, HEARTBEAT, a TELEMETRY reply to each
valid host frame, and the watchdog (started at power-up, fed by every valid frame) that
switches all motors off after 100 ms of silence and latches WATCHDOG until the next
HELLO, ALL_OFF or applied COMMAND has been answered.

Fault injection for tests: ``n_channels`` (what HELLO_ACK reports), ``dead_channels``
(drivers that fail: the device applies, and reports, 0 there), ``corrupt_reply`` (a
predicate on the host frame; its reply goes out with a bad CRC) and ``inject`` (raw
bytes to the host).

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
from collections.abc import Callable, Collection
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
#: The reference voice-coil device refuses a COMMAND above 1000.0 Hz on a channel that is on.
VOICE_COIL_MAX_FREQUENCY_DHZ = 10_000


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
        n_channels: int = N_CHANNELS,
        max_frequency_dHz: int | None = None,
        dead_channels: Collection[int] = (),
        corrupt_reply: Callable[[Frame], bool] | None = None,
    ) -> None:
        self.link = Path(link) if link is not None else None
        self.actuator = actuator
        self.version = version
        self.watchdog_s = watchdog_s
        self.n_channels = n_channels
        if max_frequency_dHz is None and actuator == Actuator.VOICE_COIL:
            max_frequency_dHz = VOICE_COIL_MAX_FREQUENCY_DHZ
        self.max_frequency_dHz = max_frequency_dHz
        self.dead_channels = frozenset(dead_channels)
        self.corrupt_reply = corrupt_reply
        self.decoder = FrameDecoder()
        self.amplitudes: tuple[int, ...] = (0,) * N_CHANNELS
        self.frequencies_dHz: tuple[int, ...] = (0,) * N_CHANNELS
        self.ready = False
        self.watchdog_tripped = False  # the WATCHDOG flag
        self._armed = True  # the watchdog timer runs
        self.watchdog_trips = 0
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
        self._t0 = self._last_valid = time.monotonic()  # power-up: clock epoch, watchdog starts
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

    def inject(self, data: bytes) -> None:
        """Write raw bytes to the host (garbage, truncated or foreign frames)."""
        os.write(self._master, data)

    def _apply(self, kind: str, amps: tuple[int, ...], freqs: tuple[int, ...]) -> None:
        amps = tuple(0 if c in self.dead_channels else a for c, a in enumerate(amps))
        with self._lock:
            self.amplitudes = amps
            self.frequencies_dHz = freqs
            self.events.append(Event(time.monotonic(), kind, amps, freqs))

    def _reply(self, ftype: MsgType, payload: bytes, answering: Frame) -> None:
        # Timestamps count µs since power-up (start()), as the firmware's micros().
        ts = int((time.monotonic() - self._t0) * 1e6) & 0xFFFFFFFF
        data = encode_frame(Frame(ftype, self._seq, ts, payload))
        self._seq = (self._seq + 1) & 0xFFFF
        if self.corrupt_reply is not None and self.corrupt_reply(answering):
            data = data[:-2] + bytes([data[-2] ^ 0x01]) + data[-1:]  # the CRC no longer matches
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            self.dropped_tx += 1  # like a UART with nobody listening

    def _handle(self, f: Frame) -> None:
        self.frames.append(f)
        self._last_valid = time.monotonic()  # every valid frame feeds it, refused ones too
        self._armed = True
        rejected = clears = False
        if f.type == MsgType.HELLO:
            major, _minor = unpack_hello(f.payload)
            self.ready = major == self.version[0]
            self.watchdog_tripped = False
            self._apply("hello", (0,) * N_CHANNELS, (0,) * N_CHANNELS)
            ack = HelloAck(self.version, self.n_channels, int(self.actuator))
            self._reply(MsgType.HELLO_ACK, pack_hello_ack(ack), f)
            return
        if f.type == MsgType.COMMAND:
            vals = f.payload
            freqs = tuple(vals[3 * c] | vals[3 * c + 1] << 8 for c in range(N_CHANNELS))
            amps = tuple(vals[3 * c + 2] for c in range(N_CHANNELS))
            fmax = self.max_frequency_dHz
            rejected = not self.ready or (
                fmax is not None and any(a and fq > fmax for a, fq in zip(amps, freqs, strict=True))
            )
            if not rejected:  # all six at once, or nothing
                self._apply("command", amps, freqs)
                clears = True
        elif f.type == MsgType.ALL_OFF:
            self._apply("all_off", (0,) * N_CHANNELS, (0,) * N_CHANNELS)
            clears = True
        elif f.type != MsgType.HEARTBEAT:
            rejected = True  # a device-to-host type sent by the host
        flags = (
            (FLAG_READY if self.ready else 0)
            | (FLAG_WATCHDOG if self.watchdog_tripped else 0)
            | (FLAG_REJECTED if rejected else 0)
        )
        tel = Telemetry(f.seq, f.timestamp_us, flags, self.decoder.crc_errors, self.amplitudes)
        self._reply(MsgType.TELEMETRY, pack_telemetry(tel), f)
        if clears:  # the reply told the host of the trip; now it clears
            self.watchdog_tripped = False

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
            if last is not None and self._armed and time.monotonic() - last >= self.watchdog_s:
                self._armed = False
                self.watchdog_tripped = True
                self.watchdog_trips += 1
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
