"""Serial glove backend: the framed protocol of docs/glove-protocol.md over pyserial.

A background thread reads the device's frames (HELLO_ACK, TELEMETRY), sends a
HEARTBEAT whenever nothing else went out for ``heartbeat_s`` (so the device's
100 ms watchdog stays fed while the command is unchanged), and watches for faults:
a read or write error, no acknowledgement within ``ack_timeout_s``, or a device that
reports it lost the handshake. On a fault it sends all-off (best effort), closes the
port and reopens it every ``reconnect_s`` until the device answers a new handshake;
the first frame after a reconnect is all-off. ``close`` sends all-off and drains.
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

from cathsense.devices.glove.base import GloveDevice, GloveError
from cathsense.devices.glove.protocol import (
    FLAG_READY,
    PROTOCOL_VERSION,
    Frame,
    FrameDecoder,
    HelloAck,
    MsgType,
    ProtocolError,
    Telemetry,
    encode_frame,
    pack_command,
    pack_hello,
    unpack_hello_ack,
    unpack_telemetry,
)
from cathsense.render.vibrotactile import GloveCommand


def _import_serial() -> Any:
    try:
        import serial
    except ImportError:
        raise GloveError(
            "the serial glove backend needs pyserial: pip install cathsense[serial]"
        ) from None
    return serial


class SerialGlove(GloveDevice):
    """Glove on a serial port (USB CDC or UART), default 1 Mbaud."""

    interface = "serial"

    def __init__(
        self,
        port: str,
        baudrate: int = 1_000_000,
        heartbeat_s: float | None = 0.04,
        ack_timeout_s: float = 0.3,
        handshake_timeout_s: float = 1.0,
        reconnect_s: float = 0.05,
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
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._ser: Any = None
        self._decoder = FrameDecoder()
        self._t0 = time.monotonic()
        self._seq = 0
        self._last_tx = 0.0
        self._unacked_since: float | None = None
        self._closed = False
        self.hello: HelloAck | None = None
        self._telemetry: Telemetry | None = None
        self.rtt_s: float | None = None
        self.faults: list[str] = []
        self.reconnects = 0
        self.frames_sent = 0
        self.frames_received = 0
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
        if self._unacked_since is None:
            self._unacked_since = self._last_tx
        self.frames_sent += 1
        return seq

    def _connect(self) -> None:
        """Open the port, handshake, send all-off. Raises GloveError on failure."""
        try:
            ser = self._serial.Serial(
                port=self.port, baudrate=self.baudrate, timeout=0.005, write_timeout=0.25
            )
        except (self._serial.SerialException, OSError, ValueError) as exc:
            raise GloveError(f"{self.port}: cannot open serial port: {exc}") from None
        try:
            ser.reset_input_buffer()
            decoder = FrameDecoder()
            deadline = time.monotonic() + self.handshake_timeout_s
            ack: HelloAck | None = None
            next_hello = 0.0
            while ack is None and time.monotonic() < deadline:
                if time.monotonic() >= next_hello:  # repeat: the device may still be booting
                    self._write(ser, MsgType.HELLO, pack_hello())
                    next_hello = time.monotonic() + 0.1
                for f in decoder.feed(ser.read(ser.in_waiting or 1)):
                    if f.type == MsgType.HELLO_ACK:
                        ack = unpack_hello_ack(f.payload)
            if ack is None:
                raise GloveError(f"{self.port}: no HELLO_ACK within {self.handshake_timeout_s} s")
            if ack.version[0] != PROTOCOL_VERSION[0]:
                raise GloveError(
                    f"{self.port}: protocol version mismatch: host "
                    f"{PROTOCOL_VERSION[0]}.{PROTOCOL_VERSION[1]}, device "
                    f"{ack.version[0]}.{ack.version[1]}"
                )
            self._write(ser, MsgType.ALL_OFF)
        except GloveError:
            ser.close()
            raise
        except (self._serial.SerialException, OSError) as exc:
            ser.close()
            raise GloveError(f"{self.port}: handshake failed: {exc}") from None
        with self._lock:
            self.hello = ack
            self._decoder = decoder
            self._unacked_since = time.monotonic()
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
            self._cond.notify_all()

    def _handle(self, frame: Frame) -> None:
        self.frames_received += 1
        if frame.type == MsgType.TELEMETRY:
            t = unpack_telemetry(frame.payload)
            with self._lock:
                self._telemetry = t
                self._unacked_since = None
                self.rtt_s = ((self._now_us() - t.echo_timestamp_us) & 0xFFFFFFFF) * 1e-6
                self._cond.notify_all()
            if not t.flags & FLAG_READY:
                self._fault(self._ser, "device lost the handshake (reset?)")
        elif frame.type == MsgType.HELLO_ACK:
            with self._lock:
                self._unacked_since = None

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
                except GloveError:
                    pass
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
                        unacked = self._unacked_since
                        if unacked is not None and now - unacked > self.ack_timeout_s:
                            raise TimeoutError(f"no acknowledgement for {self.ack_timeout_s} s")
            except Exception as exc:
                self._fault(ser, f"link fault: {exc}")

    # --- GloveDevice ----------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._ser is not None

    def send(self, command: GloveCommand) -> bool:
        if self._closed:
            raise GloveError(f"{self.port}: send after close")
        try:
            payload = pack_command(command.frequency_Hz, command.amplitude)
        except (ProtocolError, AttributeError, TypeError) as exc:
            self._fault(self._ser, f"refused command: {exc}")
            raise ValueError(f"command: {exc}") from None
        with self._lock:
            ser = self._ser
            if ser is None:
                return False
            try:
                self._write(ser, MsgType.COMMAND, payload)
                return True
            except Exception as exc:
                self._fault(ser, f"write failed: {exc}")
                return False

    def telemetry(self) -> Telemetry | None:
        return self._telemetry

    def wait_ack(self, timeout_s: float = 0.5) -> Telemetry | None:
        """Wait until the last frame sent is acknowledged; its telemetry, or None."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            want = (self._seq - 1) & 0xFFFF
            while True:
                t = self._telemetry
                if t is not None and t.ack_seq == want:
                    return t
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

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

    def info(self) -> dict[str, Any]:
        h = self.hello
        return {
            "interface": self.interface,
            "port": self.port,
            "baudrate": self.baudrate,
            "device_protocol": f"{h.version[0]}.{h.version[1]}" if h else None,
            "channels": h.n_channels if h else None,
            "actuator": h.actuator if h else None,
            "reconnects": self.reconnects,
            "faults": list(self.faults),
        }
