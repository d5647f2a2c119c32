"""Protocol codec: CRC and COBS vectors, frame round trips, decoder fuzzing."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.devices.glove.protocol import (
    MAX_FRAME_BYTES,
    MAX_STUFFED_BYTES,
    PAYLOAD_BYTES,
    Frame,
    FrameDecoder,
    MsgType,
    ProtocolError,
    Telemetry,
    cobs_decode,
    cobs_encode,
    crc16,
    encode_frame,
    pack_command,
    pack_telemetry,
    quantise_command,
    seq_at_or_after,
    unpack_command,
    unpack_telemetry,
)

SEEDED = settings(derandomize=True, max_examples=300, deadline=None)


def test_crc16_ccitt_false_check_value() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF


@pytest.mark.parametrize(
    ("raw", "encoded"),
    [  # the reference examples of Cheshire & Baker's COBS paper (as on Wikipedia)
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
        (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
        (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    ],
)
def test_cobs_reference_vectors(raw: bytes, encoded: bytes) -> None:
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@SEEDED
@given(st.binary(max_size=600))
def test_cobs_round_trip(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


frames = st.sampled_from(list(PAYLOAD_BYTES)).flatmap(
    lambda t: st.builds(
        Frame,
        st.just(int(t)),
        st.integers(0, 0xFFFF),
        st.integers(0, 0xFFFFFFFF),
        st.binary(min_size=PAYLOAD_BYTES[t], max_size=PAYLOAD_BYTES[t]),
    )
)


@SEEDED
@given(frames)
def test_frame_round_trip_and_size(frame: Frame) -> None:
    wire = encode_frame(frame)
    assert len(wire) <= MAX_FRAME_BYTES
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    assert FrameDecoder().feed(wire) == [frame]


def test_bad_frames_refused_naming_the_field() -> None:
    with pytest.raises(ProtocolError, match="payload"):
        encode_frame(Frame(MsgType.COMMAND, 0, 0, b"\x00"))
    with pytest.raises(ProtocolError, match="type"):
        encode_frame(Frame(0x55, 0, 0, b""))
    with pytest.raises(ProtocolError, match="seq"):
        encode_frame(Frame(MsgType.HEARTBEAT, 70000, 0, b""))
    with pytest.raises(ProtocolError, match="timestamp_us"):
        encode_frame(Frame(MsgType.HEARTBEAT, 0, -1, b""))
    with pytest.raises(ProtocolError, match=r"amplitude\[3\]"):
        pack_command([0.0] * 6, [0, 0, 0, math.nan, 0, 0])
    with pytest.raises(ProtocolError, match=r"frequency_Hz\[1\]"):
        pack_command([0, math.inf, 0, 0, 0, 0], [0.0] * 6)


@SEEDED
@given(
    st.lists(st.floats(0, 6553.5), min_size=6, max_size=6),
    st.lists(st.floats(0, 1), min_size=6, max_size=6),
)
def test_command_payload_round_trip(freq: list[float], amp: list[float]) -> None:
    f2, a2 = unpack_command(pack_command(freq, amp))
    assert all(abs(x - y) <= 0.05 + 1e-9 for x, y in zip(freq, f2, strict=True))
    assert all(abs(x - y) <= 0.5 / 255 + 1e-12 for x, y in zip(amp, a2, strict=True))


def test_telemetry_round_trip() -> None:
    t = Telemetry(65535, 4_000_000_000, 0x07, 123, (0, 1, 2, 253, 254, 255))
    assert unpack_telemetry(pack_telemetry(t)) == t


# --- decoder fuzzing ----------------------------------------------------------------------


def _reference_decode(stream: bytes) -> list[Frame]:
    """Independent check: every delimited chunk on its own, kept iff it fully verifies."""
    out = []
    for chunk in stream.split(b"\x00")[:-1]:
        if not chunk or len(chunk) > MAX_FRAME_BYTES - 2:
            continue
        try:
            raw = cobs_decode(chunk)
        except ProtocolError:
            continue
        if len(raw) < 9 or crc16(raw[:-2]) != int.from_bytes(raw[-2:], "little"):
            continue
        if PAYLOAD_BYTES.get(raw[0]) != len(raw) - 9:
            continue
        out.append(
            Frame(
                raw[0],
                int.from_bytes(raw[1:3], "little"),
                int.from_bytes(raw[3:7], "little"),
                bytes(raw[7:-2]),
            )
        )
    return out


@SEEDED
@given(st.binary(max_size=400), st.lists(st.integers(1, 50), max_size=20))
def test_random_streams_never_crash_nor_yield_unverified_frames(
    stream: bytes, cuts: list[int]
) -> None:
    dec = FrameDecoder()
    got: list[Frame] = []
    pos = 0
    for c in [*cuts, len(stream)]:  # arbitrary chunking of the same stream
        got += dec.feed(stream[pos : pos + c])
        pos += c
    got += dec.feed(stream[pos:])
    # Only chunks after a delimiter can start cleanly; the reference sees the same split,
    # except that a frame's bytes before the first delimiter count towards an overflow.
    assert got == _reference_decode(stream)


@SEEDED
@given(st.lists(frames, min_size=2, max_size=8), st.data())
def test_corruption_loses_only_the_hit_frame_and_resyncs(
    good: list[Frame], data: st.DataObject
) -> None:
    wires = [encode_frame(f) for f in good]
    k = data.draw(st.integers(0, len(good) - 1), label="frame hit")
    w = bytearray(wires[k])
    # Flip bits of one COBS data byte (not a code byte): the raw frame then differs in
    # one byte, which CRC-16 always detects.
    codes = set()
    i = 1
    while i < len(w) - 1:
        codes.add(i)
        i += w[i]
    data_pos = [p for p in range(1, len(w) - 1) if p not in codes]
    if data_pos:
        p = data.draw(st.sampled_from(data_pos), label="byte")
        w[p] ^= data.draw(st.integers(1, 255), label="xor")
    wires[k] = bytes(w)
    dec = FrameDecoder()
    got = dec.feed(b"".join(wires))
    expected = [f for j, f in enumerate(good) if j != k or not data_pos]
    assert got == expected


@SEEDED
@given(st.lists(frames, min_size=2, max_size=6), st.data())
def test_truncated_frame_then_next_good_frame_decodes(
    good: list[Frame], data: st.DataObject
) -> None:
    wires = [encode_frame(f) for f in good]
    k = data.draw(st.integers(0, len(good) - 2))
    cut = data.draw(st.integers(1, len(wires[k]) - 2))  # lose the end of frame k
    stream = b"".join(wires[:k]) + wires[k][:cut] + b"".join(wires[k + 1 :])
    got = FrameDecoder().feed(stream)
    assert got == good[:k] + good[k + 1 :]


def test_overlong_garbage_is_discarded_and_counted() -> None:
    dec = FrameDecoder()
    good = Frame(MsgType.HEARTBEAT, 7, 99, b"")
    assert dec.feed(b"\x01" * 100) == []
    assert dec.feed(b"\x02" * 50 + encode_frame(good)) == [good]
    assert dec.overflows >= 1


def test_frame_sizes_raw_stuffed_and_on_the_wire() -> None:
    # docs/glove-protocol.md, "Sizes": raw → stuffed → on the wire (both delimiters).
    sizes = {MsgType.COMMAND: (27, 28, 30), MsgType.TELEMETRY: (24, 25, 27)}
    for t, (raw, stuffed, wire) in sizes.items():
        w = encode_frame(Frame(t, 0x1234, 0x89ABCDEF, bytes(PAYLOAD_BYTES[t])))
        assert len(cobs_decode(w[1:-1])) == raw
        assert len(w) - 2 == stuffed and len(w) == wire <= MAX_FRAME_BYTES
    assert MAX_STUFFED_BYTES == MAX_FRAME_BYTES - 2 == 30


def test_decoder_counts_each_kind_of_receive_error() -> None:
    good = encode_frame(Frame(MsgType.TELEMETRY, 1, 2, bytes(15)))
    bad_crc = bytearray(good)
    bad_crc[-2] ^= 0x40
    raw = bytes((0x7E, 0, 0, 0, 0, 0, 0))
    unknown = b"\x00" + cobs_encode(raw + crc16(raw).to_bytes(2, "little")) + b"\x00"
    raw = bytes((MsgType.HELLO, 0, 0, 0, 0, 0, 0, 1))  # HELLO needs 2 payload bytes
    short_payload = b"\x00" + cobs_encode(raw + crc16(raw).to_bytes(2, "little")) + b"\x00"
    dec = FrameDecoder()
    stream = (
        bytes(bad_crc)
        + good[:5]  # truncated: ends at the next frame's leading delimiter
        + short_payload
        + b"\x00\x05\x01\x00"  # a COBS block running past the delimiter
        + unknown
        + b"\x00"
        + b"\x11" * 31
        + b"\x00"  # one byte too long for any frame
        + good
    )
    assert dec.feed(stream) == [Frame(MsgType.TELEMETRY, 1, 2, bytes(15))]
    assert dec.errors() == {"crc": 1, "truncated": 3, "unknown_type": 1, "garbage": 1}
    assert dec.framing_errors == 4 and dec.overflows == 1
    dec.feed(b"\x11\x22")  # a partial frame ...
    dec.reset()  # ... dropped on reopening; the counters stay
    assert dec.feed(good) != [] and dec.errors()["crc"] == 1


@pytest.mark.parametrize(
    ("amp", "q"),
    [(0.0, 0), (1.0, 255), (0.5, 128), (1.5 / 255, 2), (2.5 / 255, 3), (0.4999 / 255, 0)],
)
def test_amplitude_maps_half_up_to_0_255(amp: float, q: int) -> None:
    assert quantise_command((0.0,) * 6, (amp,) * 6)[1] == (q,) * 6


def test_frequency_maps_half_up_to_tenths_and_the_range_is_enforced() -> None:
    assert quantise_command((0.25, 0.35, 6553.5, 0, 100, 0.04), (0,) * 6)[0] == (
        3,
        4,
        65535,
        0,
        1000,
        0,
    )
    with pytest.raises(ProtocolError, match=r"frequency_Hz\[2\]"):
        quantise_command((0, 0, 6553.6, 0, 0, 0), (0,) * 6)
    with pytest.raises(ProtocolError, match=r"amplitude\[5\]"):
        quantise_command((0,) * 6, (0, 0, 0, 0, 0, 1.0001))


def test_sequence_numbers_compare_across_the_wrap() -> None:
    assert seq_at_or_after(5, 5) and seq_at_or_after(6, 5) and seq_at_or_after(2, 65530)
    assert not seq_at_or_after(4, 5) and not seq_at_or_after(65530, 2)
