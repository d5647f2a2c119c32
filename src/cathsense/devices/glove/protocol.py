"""The glove link protocol (docs/glove-protocol.md): pure codec, no I/O.

A frame on the wire is ``b"\\x00" + COBS(raw) + b"\\x00"`` where ``raw`` is

    type u8 | seq u16 LE | timestamp_us u32 LE | payload | crc u16 LE

and the CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final
XOR; check value 0x29B1 for b"123456789") over every raw byte before it. The leading
delimiter ends whatever partial frame a receiver holds (after a reset or a lost byte),
so the next good frame always decodes; empty frames are ignored. Every
payload has a fixed length per type. Sizes (raw → stuffed → on the wire with both
delimiters): COMMAND 27 → 28 → 30, TELEMETRY 24 → 25 → 27; a receiver keeps at most
``MAX_STUFFED_BYTES`` (30) stuffed bytes between delimiters (``MAX_FRAME_BYTES`` = 32
on the wire) and drops a longer run as garbage. The firmware's
``glove_protocol.c`` implements the same codec byte for byte (tested on the host).
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

from cathsense.errors import CathsenseError

PROTOCOL_VERSION: tuple[int, int] = (1, 0)
N_CHANNELS = 6
MAX_FRAME_BYTES = 32  # longest run a receiver accepts, on the wire with both 0x00 delimiters
MAX_STUFFED_BYTES = MAX_FRAME_BYTES - 2  # COBS bytes between the delimiters
HEADER_BYTES = 7  # type, seq, timestamp
CRC_BYTES = 2
FREQ_SCALE = 10  # frequency on the wire in units of 0.1 Hz
FREQ_MAX_HZ = 0xFFFF / FREQ_SCALE
AMP_MAX = 255  # amplitude on the wire, 0..255


class MsgType(IntEnum):
    """Frame types; bit 7 set marks device → host."""

    HELLO = 0x01
    COMMAND = 0x02
    HEARTBEAT = 0x03
    ALL_OFF = 0x04
    HELLO_ACK = 0x81
    TELEMETRY = 0x82


class Actuator(IntEnum):
    """Actuator kind a device reports in its HELLO_ACK."""

    ERM = 0
    LRA = 1
    VOICE_COIL = 2


# Telemetry flag bits.
FLAG_READY = 0x01  # handshake done with a matching major version
FLAG_WATCHDOG = 0x02  # the watchdog tripped and no HELLO/ALL_OFF/applied COMMAND came since
FLAG_REJECTED = 0x04  # the answered frame was valid but refused (not READY, out of range, ...)

PAYLOAD_BYTES: dict[int, int] = {
    MsgType.HELLO: 2,
    MsgType.COMMAND: 3 * N_CHANNELS,
    MsgType.HEARTBEAT: 0,
    MsgType.ALL_OFF: 0,
    MsgType.HELLO_ACK: 4,
    MsgType.TELEMETRY: 9 + N_CHANNELS,
}

_HEADER = struct.Struct("<BHI")
_COMMAND = struct.Struct("<" + "HB" * N_CHANNELS)
_TELEMETRY = struct.Struct("<HIBH" + "B" * N_CHANNELS)


#: Actuator kind for each render profile name (``--profile``).
PROFILE_ACTUATOR: dict[str, Actuator] = {
    "erm": Actuator.ERM,
    "lra": Actuator.LRA,
    "voice-coil": Actuator.VOICE_COIL,
}
ACTUATOR_PROFILE: dict[int, str] = {int(a): name for name, a in PROFILE_ACTUATOR.items()}


def actuator_for_profile(profile: str) -> Actuator:
    """The Actuator a glove must report for a render profile name (case-insensitive)."""
    try:
        return PROFILE_ACTUATOR[profile.lower()]
    except KeyError:
        raise ValueError(
            f"profile: unknown {profile!r}, choose one of {sorted(PROFILE_ACTUATOR)}"
        ) from None


def seq_at_or_after(a: int, b: int) -> bool:
    """True when 16-bit sequence number ``a`` is ``b`` or up to 32767 frames after it."""
    return ((a - b) & 0xFFFF) < 0x8000


class ProtocolError(CathsenseError, ValueError):
    """A frame or payload that cannot be encoded or decoded; the message names the field."""


def crc16(data: bytes | bytearray | memoryview, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (binascii.crc_hqx is exactly this polynomial, MSB first)."""
    return binascii.crc_hqx(data, init)


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Consistent-overhead byte stuffing: the result contains no 0x00 byte (no delimiter added)."""
    out = bytearray()
    start = 0
    n = len(data)
    while True:
        # Blocks of at most 254 data bytes, each prefixed by its length + 1.
        zero = data.find(0, start, min(start + 254, n))
        if zero < 0:
            end = min(start + 254, n)
            out.append(end - start + 1)
            out += data[start:end]
            if end >= n:
                # A full 254-byte block at the very end needs no trailing empty block.
                break
            start = end
        else:
            out.append(zero - start + 1)
            out += data[start:zero]
            start = zero + 1
    return bytes(out)


def cobs_decode(data: bytes | bytearray) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ProtocolError on a malformed block."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError(f"cobs: zero byte inside frame at offset {i}")
        end = i + code
        if end > n:
            raise ProtocolError(f"cobs: block at offset {i} runs past the end of the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise ProtocolError("cobs: zero byte inside frame")
        out += block
        i = end
        if code < 0xFF and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True)
class Frame:
    """One decoded frame. ``payload`` has the fixed length of ``type`` (PAYLOAD_BYTES)."""

    type: int
    seq: int
    timestamp_us: int
    payload: bytes = b""


def encode_frame(frame: Frame) -> bytes:
    """Frame → wire bytes: 0x00, COBS(raw), 0x00."""
    expected = PAYLOAD_BYTES.get(frame.type)
    if expected is None:
        raise ProtocolError(f"type: unknown frame type 0x{frame.type:02x}")
    if len(frame.payload) != expected:
        raise ProtocolError(
            f"payload: type 0x{frame.type:02x} needs {expected} bytes, got {len(frame.payload)}"
        )
    if not 0 <= frame.seq <= 0xFFFF:
        raise ProtocolError(f"seq: must lie in 0..65535 (got {frame.seq})")
    if not 0 <= frame.timestamp_us <= 0xFFFFFFFF:
        raise ProtocolError(f"timestamp_us: must lie in 0..2**32-1 (got {frame.timestamp_us})")
    raw = bytearray(_HEADER.pack(frame.type, frame.seq, frame.timestamp_us))
    raw += frame.payload
    raw += crc16(raw).to_bytes(2, "little")
    return b"\x00" + cobs_encode(raw) + b"\x00"


def parse_raw(raw: bytes) -> Frame:
    """COBS-decoded bytes → Frame, checking length, CRC, type and payload length."""
    if len(raw) < HEADER_BYTES + CRC_BYTES:
        raise ProtocolError(f"length: frame of {len(raw)} bytes is shorter than header + CRC")
    body, crc = raw[:-CRC_BYTES], int.from_bytes(raw[-CRC_BYTES:], "little")
    if crc16(body) != crc:
        raise ProtocolError("crc: mismatch")
    ftype, seq, ts = _HEADER.unpack_from(body)
    payload = bytes(body[HEADER_BYTES:])
    expected = PAYLOAD_BYTES.get(ftype)
    if expected is None:
        raise ProtocolError(f"type: unknown frame type 0x{ftype:02x}")
    if len(payload) != expected:
        raise ProtocolError(
            f"payload: type 0x{ftype:02x} needs {expected} bytes, got {len(payload)}"
        )
    return Frame(ftype, seq, ts, payload)


class FrameDecoder:
    """Streaming decoder: feed arbitrary byte chunks, get whole valid frames.

    Bytes are gathered up to each 0x00 delimiter. A run longer than MAX_FRAME_BYTES
    without a delimiter is discarded up to the next delimiter (resynchronisation),
    as is any frame failing COBS, length, CRC or type checks; the counters say why:
    ``crc_errors`` (bad CRC), ``truncated`` (a COBS block running past the delimiter,
    fewer raw bytes than header + CRC, or a payload length other than the type's: bytes
    were lost), ``unknown_type`` (good CRC, unknown type) and ``overflows`` (garbage:
    a run too long for any frame). ``framing_errors`` = truncated + unknown_type, the
    firmware's counter.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.crc_errors = 0
        self.truncated = 0
        self.unknown_type = 0
        self.overflows = 0
        self.frames = 0

    @property
    def framing_errors(self) -> int:
        """COBS, length, type or payload-length failures (the firmware's counter)."""
        return self.truncated + self.unknown_type

    def errors(self) -> dict[str, int]:
        """Receive errors by kind (frames dropped, nothing answered for them)."""
        return {
            "crc": self.crc_errors,
            "truncated": self.truncated,
            "unknown_type": self.unknown_type,
            "garbage": self.overflows,
        }

    def reset(self) -> None:
        """Drop any partial frame (after reopening a port); the counters are kept."""
        self._buf.clear()
        self._overflow = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        out: list[Frame] = []
        chunks = bytes(data).split(b"\x00")
        # All but the last chunk end at a delimiter.
        for k, chunk in enumerate(chunks):
            last = k == len(chunks) - 1
            if self._overflow:
                if not last:
                    self._overflow = False
                continue
            self._buf += chunk
            if len(self._buf) > MAX_STUFFED_BYTES:
                self._buf.clear()
                self.overflows += 1
                if last:
                    self._overflow = True
                continue
            if last:
                continue
            encoded = bytes(self._buf)
            self._buf.clear()
            if not encoded:
                continue  # back-to-back delimiters (idle line fill) are not errors
            frame = self._decode(encoded)
            if frame is not None:
                out.append(frame)
        return out

    def _decode(self, encoded: bytes) -> Frame | None:
        try:
            raw = cobs_decode(encoded)
        except ProtocolError:  # a block runs past the delimiter: the frame was cut short
            self.truncated += 1
            return None
        try:
            frame = parse_raw(raw)
        except ProtocolError as exc:
            kind = str(exc).split(":", 1)[0]
            if kind == "crc":
                self.crc_errors += 1
            elif kind == "type":
                self.unknown_type += 1
            else:  # length, payload
                self.truncated += 1
            return None
        self.frames += 1
        return frame


# --- payloads -----------------------------------------------------------------------------


def pack_hello(version: tuple[int, int] = PROTOCOL_VERSION) -> bytes:
    return bytes(version)


def unpack_hello(payload: bytes) -> tuple[int, int]:
    return payload[0], payload[1]


@dataclass(frozen=True)
class HelloAck:
    """The device's answer to HELLO: its protocol version, channel count and actuator kind."""

    version: tuple[int, int]
    n_channels: int
    actuator: int


def pack_hello_ack(ack: HelloAck) -> bytes:
    return bytes((*ack.version, ack.n_channels, ack.actuator))


def unpack_hello_ack(payload: bytes) -> HelloAck:
    return HelloAck((payload[0], payload[1]), payload[2], payload[3])


def quantise_command(
    frequency_Hz: Sequence[float], amplitude: Sequence[float]
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Six frequencies (Hz) and amplitudes (0–1) → wire integers (0.1 Hz, 0..255).

    ``q = floor(x * scale + 0.5)`` (round half up) with scale 10 for the frequency and
    255 for the amplitude. In range means finite with 0 <= f <= 6553.5 Hz and
    0 <= a <= 1; anything else raises ProtocolError naming the channel, so nothing
    that is not a finite, in-range number is ever put on the wire.
    """
    if len(frequency_Hz) != N_CHANNELS or len(amplitude) != N_CHANNELS:
        raise ProtocolError(
            f"command: needs {N_CHANNELS} frequencies and amplitudes "
            f"(got {len(frequency_Hz)}, {len(amplitude)})"
        )
    fq: list[int] = []
    aq: list[int] = []
    for ch in range(N_CHANNELS):
        f = float(frequency_Hz[ch])
        a = float(amplitude[ch])
        if not (math.isfinite(f) and 0.0 <= f <= FREQ_MAX_HZ):
            raise ProtocolError(f"frequency_Hz[{ch}]: must be finite in [0, {FREQ_MAX_HZ}] ({f})")
        if not (math.isfinite(a) and 0.0 <= a <= 1.0):
            raise ProtocolError(f"amplitude[{ch}]: must be finite in [0, 1] (got {a})")
        fq.append(min(0xFFFF, math.floor(f * FREQ_SCALE + 0.5)))
        aq.append(math.floor(a * AMP_MAX + 0.5))
    return tuple(fq), tuple(aq)


def pack_command(frequency_Hz: Sequence[float], amplitude: Sequence[float]) -> bytes:
    """COMMAND payload: per channel frequency u16 LE (0.1 Hz) then amplitude u8 (1/255)."""
    fq, aq = quantise_command(frequency_Hz, amplitude)
    return _COMMAND.pack(*(v for pair in zip(fq, aq, strict=True) for v in pair))


def unpack_command(payload: bytes) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """COMMAND payload → (frequency_Hz (6,), amplitude (6,)) as floats."""
    vals = _COMMAND.unpack(payload)
    freq = tuple(v / FREQ_SCALE for v in vals[0::2])
    amp = tuple(v / AMP_MAX for v in vals[1::2])
    return freq, amp


@dataclass(frozen=True)
class Telemetry:
    """TELEMETRY payload: the device's acknowledgement and state.

    ack_seq: seq of the host frame this answers; echo_timestamp_us: that frame's host
    timestamp (the host measures round-trip time with it); flags: FLAG_* bits;
    crc_errors: the device's count of bad-CRC frames (wraps at 65536);
    amplitudes: the six amplitudes actually applied, 0..255.
    """

    ack_seq: int
    echo_timestamp_us: int
    flags: int
    crc_errors: int
    amplitudes: tuple[int, ...]

    @property
    def ready(self) -> bool:
        return bool(self.flags & FLAG_READY)

    @property
    def watchdog(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG)

    @property
    def rejected(self) -> bool:
        return bool(self.flags & FLAG_REJECTED)


def pack_telemetry(t: Telemetry) -> bytes:
    return _TELEMETRY.pack(
        t.ack_seq, t.echo_timestamp_us, t.flags, t.crc_errors & 0xFFFF, *t.amplitudes
    )


def unpack_telemetry(payload: bytes) -> Telemetry:
    v = _TELEMETRY.unpack(payload)
    return Telemetry(v[0], v[1], v[2], v[3], tuple(v[4:]))


def encode_all(frames: Iterable[Frame]) -> bytes:
    """Concatenate the wire bytes of several frames (test and emulator convenience)."""
    return b"".join(encode_frame(f) for f in frames)
