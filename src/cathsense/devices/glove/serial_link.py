"""Serial glove backend: the framed protocol of docs/glove-protocol.md over pyserial.

A background thread reads the device's frames (HELLO_ACK, TELEMETRY), sends a
HEARTBEAT whenever nothing else went out for ``heartbeat_s`` (so the device's
100 ms watchdog stays fed while the command is unchanged), and watches for faults:
a read or write error, a frame left unanswered for ``ack_timeout_s``, or a device that
reports it lost the handshake. On a fault it sends all-off (best effort), closes the
port and reopens it every ``reconnect_s`` until the device answers a new handshake;
after a reconnect it sends ALL_OFF, then re-sends the current command.

The link trusts the device's replies only as far as they go: a REJECTED reply does not
acknowledge the command; a reply whose applied amplitudes differ from the current
command (a lost COMMAND, a watchdog trip) makes it re-send the command once; its own
receive errors are counted by kind (``stats``). ``close`` sends all-off and drains.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from typing import Any, NamedTuple

from cathsense.devices.glove.base import GloveDevice, GloveError
from cathsense.devices.glove.protocol import (
    ACTUATOR_PROFILE,
    N_CHANNELS,
    PROTOCOL_VERSION,
    Actuator,
    Frame,
    FrameDecoder,
    HelloAck,
    MsgType,
    ProtocolError,
    Telemetry,
    actuator_for_profile,
    encode_frame,
    pack_command,
    pack_hello,
    quantise_command,
    seq_at_or_after,
    unpack_hello_ack,
    unpack_telemetry,
)
from cathsense.render.vibrotactile import GloveCommand

_OFF = (0,) * N_CHANNELS


def _import_serial() -> Any:
    try:
        import serial
    except ImportError:
        raise GloveError(
            "the serial glove backend needs pyserial: pip install cathsense[serial]"
        ) from None
    return serial


class _Sent(NamedTuple):
    seq: int
    t_s: float
    type: int


def _expected_actuator(actuator: Actuator | int | str | None) -> int | None:
    if actuator is None:
        return None
    if isinstance(actuator, str):
        return int(actuator_for_profile(actuator))
    return int(Actuator(actuator))


def _actuator_name(code: int) -> str:
    return ACTUATOR_PROFILE.get(code, f"unknown ({code})")


class SerialGlove(GloveDevice):
    """Glove on a serial port (USB CDC or UART), default 1 Mbaud.

    actuator: the actuator kind the caller renders for (an Actuator, its code, or a
    profile name such as "voice-coil"); a device reporting another kind is refused.
    """

    interface = "serial"

    def __init__(
        self,
        port: str,
        baudrate: int = 1_000_000,
        heartbeat_s: float | None = 0.04,
        ack_timeout_s: float = 0.3,
        handshake_timeout_s: float = 1.0,
        reconnect_s: float = 0.05,
        actuator: Actuator | int | str | None = None,
        **_: Any,
    ) -> None:
        self._serial = _import_serial()
        if heartbeat_s is not None and not 0 < heartbeat_s < 0.1:
            raise ValueError("heartbeat_s: must lie in (0, 0.1) s to feed the 100 ms watchdog")
        self.port = port
        self.baudrate = baudrate
        self.heartbeat_s = heartbeat_s
        self.ack_timeout_s = ack_timeout_s
        self.handshake_timeout_s = handshake_timeout_s
        self.reconnect_s = reconnect_s
        self.expected_actuator = _expected_actuator(actuator)
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._ser: Any = None
        self._decoder = FrameDecoder()
        self._t0 = time.monotonic()  # the host's timestamp epoch: this object's creation
        self._seq = 0
        self._last_tx = 0.0
        self._outstanding: deque[_Sent] = deque()  # frames sent and not yet answered
        self._closed = False
        self.hello: HelloAck | None = None
        self._telemetry: Telemetry | None = None
        self._replies: deque[Telemetry] = deque(maxlen=1024)  # recent TELEMETRY, in order
        # The current command: what the caller last asked for, held across faults.
        self._current_payload: bytes | None = None  # None: all off
        self._current_amps: tuple[int, ...] = _OFF
        self._current_seq: int | None = None  # the frame that carried it (last re-send)
        self._current_rejected = False
        self._resend_budget = 0
        self._device_watchdog = False
        self._dev_seq_next: int | None = None
        self.rtt_s: float | None = None
        self.faults: list[str] = []
        self.last_connect_error: str | None = None
        self.reconnects = 0
        self.frames_sent = 0
        self.frames_received = 0
        self.rejected = 0  # replies with REJECTED
        self.watchdog_trips = 0  # the device reported a (new) watchdog trip
        self.resends = 0  # current command re-sent (reconnect, mismatch, watchdog)
        self.mismatches = 0  # replies whose applied amplitudes differ from the command
        self.lost_replies = 0  # gaps in the device's seq
        self.unexpected = 0  # valid frames the host has no use for
        self._connect()
        self._thread = threading.Thread(target=self._run, name=f"glove:{port}", daemon=True)
        self._thread.start()

    # --- link management ------------------------------------------------------------------

    def _now_us(self) -> int:
        return int((time.monotonic() - self._t0) * 1e6) & 0xFFFFFFFF

    def _write(self, ser: Any, ftype: MsgType, payload: bytes = b"") -> int:
        seq = self._seq
        ser.write(encode_frame(Frame(ftype, seq, self._now_us(), payload)))
        self._seq = (seq + 1) & 0xFFFF
        self._last_tx = time.monotonic()
        if ftype != MsgType.HELLO:  # HELLO is answered by HELLO_ACK, during the handshake
            self._outstanding.append(_Sent(seq, self._last_tx, ftype))
        self.frames_sent += 1
        return seq

    def _write_current(self, ser: Any) -> int:
        """Send the current command (COMMAND, or ALL_OFF when it is all off)."""
        if self._current_payload is None:
            seq = self._write(ser, MsgType.ALL_OFF)
        else:
            seq = self._write(ser, MsgType.COMMAND, self._current_payload)
        self._current_seq = seq
        self._current_rejected = False
        return seq

    def _check_hello(self, ack: HelloAck) -> None:
        if ack.version[0] != PROTOCOL_VERSION[0]:
            raise GloveError(
                f"{self.port}: protocol version mismatch: host "
                f"{PROTOCOL_VERSION[0]}.{PROTOCOL_VERSION[1]}, device "
                f"{ack.version[0]}.{ack.version[1]}"
            )
        if ack.n_channels != N_CHANNELS:
            raise GloveError(
                f"{self.port}: HELLO_ACK channels: the device reports {ack.n_channels} "
                f"channels; this host drives exactly {N_CHANNELS}"
            )
        if ack.actuator not in ACTUATOR_PROFILE:
            raise GloveError(f"{self.port}: HELLO_ACK actuator: unknown code {ack.actuator}")
        want = self.expected_actuator
        if want is not None and ack.actuator != want:
            raise GloveError(
                f"{self.port}: HELLO_ACK actuator: the device drives "
                f"{_actuator_name(ack.actuator)} actuators, but the profile is "
                f"{_actuator_name(want)}"
            )

    def _connect(self) -> None:
        """Open the port, handshake, send all-off and the current command. GloveError on failure."""
        try:
            ser = self._serial.Serial(
                port=self.port, baudrate=self.baudrate, timeout=0.005, write_timeout=0.25
            )
        except (self._serial.SerialException, OSError, ValueError) as exc:
            raise GloveError(f"{self.port}: cannot open serial port: {exc}") from None
        try:
            ser.reset_input_buffer()
            decoder = self._decoder
            decoder.reset()
            deadline = time.monotonic() + self.handshake_timeout_s
            ack: Frame | None = None
            next_hello = 0.0
            while ack is None and time.monotonic() < deadline:
                if time.monotonic() >= next_hello:  # repeat: the device may still be booting
                    self._write(ser, MsgType.HELLO, pack_hello())
                    next_hello = time.monotonic() + 0.1
                for f in decoder.feed(ser.read(ser.in_waiting or 1)):
                    self.frames_received += 1
                    if f.type == MsgType.HELLO_ACK:
                        ack = f
                    else:
                        self.unexpected += 1  # e.g. a TELEMETRY from before the reset
            if ack is None:
                raise GloveError(f"{self.port}: no HELLO_ACK within {self.handshake_timeout_s} s")
            hello = unpack_hello_ack(ack.payload)
            self._check_hello(hello)
            with self._lock:
                self._outstanding.clear()
                self._dev_seq_next = (ack.seq + 1) & 0xFFFF
                self._device_watchdog = False
                self._write(ser, MsgType.ALL_OFF)
                if self._current_payload is not None:  # the motors come back after a fault
                    self._write_current(ser)
                    self.resends += 1
                    self._resend_budget = 1
                else:
                    self._current_seq = self._seq - 1 & 0xFFFF
        except GloveError:
            ser.close()
            raise
        except (self._serial.SerialException, OSError) as exc:
            ser.close()
            raise GloveError(f"{self.port}: handshake failed: {exc}") from None
        with self._lock:
            self.hello = hello
            self._ser = ser

    def _fault(self, ser: Any, reason: str) -> None:
        """All-off (best effort), close, and leave reconnection to the worker."""
        with self._lock:
            if self._ser is not ser or ser is None:
                return
            self.faults.append(reason)
            # The port is already failing: all-off is best effort.
            with contextlib.suppress(Exception):
                self._write(ser, MsgType.ALL_OFF)
                ser.flush()
            with contextlib.suppress(Exception):
                ser.close()
            self._ser = None
            self._outstanding.clear()
            self._cond.notify_all()

    def _answered(self, ack_seq: int) -> _Sent | None:
        """Drop the outstanding frames up to ack_seq (replies come in order); the answered one."""
        found: _Sent | None = None
        out = self._outstanding
        if not any(s.seq == ack_seq for s in out):
            return None  # stale (from before a reconnect) or not ours
        while out and seq_at_or_after(ack_seq, out[0].seq):
            found = out.popleft()
            if found.seq == ack_seq:
                break
        return found

    def _handle(self, frame: Frame) -> None:
        self.frames_received += 1
        with self._lock:
            nxt = self._dev_seq_next
            if nxt is not None and frame.seq != nxt:
                gap = (frame.seq - nxt) & 0xFFFF
                if gap < 0x8000:
                    self.lost_replies += gap
            self._dev_seq_next = (frame.seq + 1) & 0xFFFF
        if frame.type != MsgType.TELEMETRY:
            self.unexpected += 1  # a late HELLO_ACK, or a host → device type
            return
        t = unpack_telemetry(frame.payload)
        ser = self._ser
        with self._lock:
            sent = self._answered(t.ack_seq)
            if sent is None:
                self.unexpected += 1
                return
            self._telemetry = t
            self._replies.append(t)
            self.rtt_s = ((self._now_us() - t.echo_timestamp_us) & 0xFFFFFFFF) * 1e-6
            if t.rejected:
                self.rejected += 1
                if sent.seq == self._current_seq:
                    self._current_rejected = True
            if t.watchdog and not self._device_watchdog:
                self.watchdog_trips += 1
                self._resend_budget = 1  # a new trip: bring the motors back once
            self._device_watchdog = t.watchdog
            cur = self._current_seq
            if (
                t.ready
                and ser is not None
                and cur is not None
                and seq_at_or_after(t.ack_seq, cur)
                and not self._current_rejected
                and t.amplitudes != self._current_amps
            ):
                # The device is not applying the current command (a lost COMMAND, the
                # watchdog): re-send it, once per command or trip.
                self.mismatches += 1
                if self._resend_budget > 0:
                    self._resend_budget -= 1
                    try:
                        self._write_current(ser)
                        self.resends += 1
                    except Exception as exc:
                        self._fault(ser, f"write failed: {exc}")
            self._cond.notify_all()
        if not t.ready:
            self._fault(ser, "device lost the handshake (reset?)")

    def _run(self) -> None:
        while not self._closed:
            ser = self._ser
            if ser is None:
                time.sleep(self.reconnect_s)
                if self._closed:
                    break
                try:
                    self._connect()
                    self.reconnects += 1
                    self.last_connect_error = None
                except GloveError as exc:
                    self.last_connect_error = str(exc)
                continue
            try:
                data = ser.read(ser.in_waiting or 1)
            except Exception as exc:  # pyserial raises several types on unplug
                if not self._closed:
                    self._fault(ser, f"read failed: {exc}")
                continue
            if data:
                for frame in self._decoder.feed(data):
                    self._handle(frame)
            now = time.monotonic()
            try:
                with self._lock:
                    if self._ser is ser and not self._closed:
                        if self.heartbeat_s is not None and now - self._last_tx >= self.heartbeat_s:
                            self._write(ser, MsgType.HEARTBEAT)
                        # The clock runs from the send time of the oldest unanswered frame.
                        out = self._outstanding
                        if out and now - out[0].t_s > self.ack_timeout_s:
                            raise TimeoutError(
                                f"frame seq {out[0].seq} unanswered for {self.ack_timeout_s} s"
                            )
            except Exception as exc:
                self._fault(ser, f"link fault: {exc}")

    # --- GloveDevice ----------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._ser is not None

    @property
    def last_seq(self) -> int:
        """seq of the last frame sent."""
        return (self._seq - 1) & 0xFFFF

    def send(self, command: GloveCommand) -> bool:
        if self._closed:
            raise GloveError(f"{self.port}: send after close")
        try:
            payload = pack_command(command.frequency_Hz, command.amplitude)
            _, amps = quantise_command(command.frequency_Hz, command.amplitude)
        except (ProtocolError, AttributeError, TypeError) as exc:
            with self._lock:  # never bring a refused command's predecessor back
                self._current_payload, self._current_amps = None, _OFF
            self._fault(self._ser, f"refused command: {exc}")
            raise ValueError(f"command: {exc}") from None
        with self._lock:
            self._current_payload = payload if any(amps) else None
            self._current_amps = amps
            self._resend_budget = 1
            ser = self._ser
            if ser is None:
                self._current_seq = None
                return False
            try:
                self._write(ser, MsgType.COMMAND, payload)
                self._current_seq = self.last_seq
                self._current_rejected = False
                return True
            except Exception as exc:
                self._fault(ser, f"write failed: {exc}")
                return False

    def telemetry(self) -> Telemetry | None:
        return self._telemetry

    def wait_ack(self, timeout_s: float = 0.5, seq: int | None = None) -> Telemetry | None:
        """Wait for the reply to frame ``seq`` (default: the last sent) or to a later frame.

        A later reply stands in for a lost one: the device answers in order, so it shows
        the state after ``seq``. Returns None on timeout. The telemetry may carry
        REJECTED (``.rejected``): the frame was refused, the motors did not change.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            want = self.last_seq if seq is None else seq
            while True:
                t = self._telemetry
                if t is not None and seq_at_or_after(t.ack_seq, want):
                    return t
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def replies_since(self, seq: int | None = None) -> list[Telemetry]:
        """The last 1024 replies at most (oldest first) that answer ``seq`` or a later frame."""
        with self._lock:
            return [t for t in self._replies if seq is None or seq_at_or_after(t.ack_seq, seq)]

    def close(self) -> None:
        if self._closed:
            return
        with self._lock:
            self._closed = True
            ser = self._ser
            if ser is not None:
                with contextlib.suppress(Exception):  # closing anyway
                    self._write(ser, MsgType.ALL_OFF)
                    ser.flush()
        self._thread.join(timeout=1.0)
        with self._lock:
            if self._ser is not None:
                with contextlib.suppress(Exception):
                    self._ser.close()
                self._ser = None

    def rx_errors(self) -> dict[str, int]:
        """The host's own receive errors by kind (frames it dropped)."""
        return self._decoder.errors()

    def stats(self) -> dict[str, Any]:
        """Link counters: frames, the host's receive errors, what the device reported."""
        with self._lock:
            return {
                "frames_sent": self.frames_sent,
                "frames_received": self.frames_received,
                "rx_errors": self.rx_errors(),
                "lost_replies": self.lost_replies,
                "unexpected": self.unexpected,
                "rejected": self.rejected,
                "watchdog_trips": self.watchdog_trips,
                "mismatches": self.mismatches,
                "resends": self.resends,
                "reconnects": self.reconnects,
                "faults": len(self.faults),
            }

    def info(self) -> dict[str, Any]:
        h = self.hello
        return {
            "interface": self.interface,
            "port": self.port,
            "baudrate": self.baudrate,
            "device_protocol": f"{h.version[0]}.{h.version[1]}" if h else None,
            "channels": h.n_channels if h else None,
            "actuator": _actuator_name(h.actuator) if h else None,
            "reconnects": self.reconnects,
            "faults": list(self.faults),
            "last_connect_error": self.last_connect_error,
            "stats": self.stats(),
        }
