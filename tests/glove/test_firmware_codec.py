"""The firmware's C codec (firmware/glove/glove_protocol.c), built with the host's gcc,
against the Python codec on the same vectors: CRC, encoded frames, decoded streams and
the decoder's error counters must agree exactly."""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from cathsense.devices.glove.protocol import (
    PAYLOAD_BYTES,
    Frame,
    FrameDecoder,
    crc16,
    encode_frame,
)

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware" / "glove"


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not available")
    exe = tmp_path_factory.mktemp("fw") / "host_vectors"
    subprocess.run(
        [
            gcc,
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-O2",
            "-o",
            str(exe),
            str(FIRMWARE / "test" / "host_vectors.c"),
            str(FIRMWARE / "glove_protocol.c"),
            str(FIRMWARE / "glove_core.c"),  # built too, so the host's gcc checks it
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return exe


def _run(exe: Path, lines: list[str]) -> list[str]:
    r = subprocess.run(
        [str(exe)],
        input="\n".join(lines) + "\n",
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    return r.stdout.splitlines()


def _hex(b: bytes) -> str:
    return b.hex() or "-"


def _random_frame(rng: random.Random) -> Frame:
    t = rng.choice(list(PAYLOAD_BYTES))
    # Bias payloads towards zeros and 0xFF so COBS blocks of every shape occur.
    pay = bytes(rng.choice((0, 0xFF, rng.randrange(256))) for _ in range(PAYLOAD_BYTES[t]))
    return Frame(int(t), rng.randrange(1 << 16), rng.randrange(1 << 32), pay)


def test_crc_matches(harness: Path) -> None:
    rng = random.Random(1)
    data = [b"123456789", b""] + [rng.randbytes(rng.randrange(1, 200)) for _ in range(200)]
    out = _run(harness, [f"crc {_hex(d)}" for d in data])
    assert out[0] == "29b1"
    assert [int(x, 16) for x in out] == [crc16(d) for d in data]


def test_encoded_frames_match(harness: Path) -> None:
    rng = random.Random(2)
    frames = [_random_frame(rng) for _ in range(500)]
    out = _run(
        harness, [f"enc {f.type:x} {f.seq} {f.timestamp_us} {_hex(f.payload)}" for f in frames]
    )
    assert out == [encode_frame(f).hex() for f in frames]
    # A payload of the wrong length is refused by both.
    assert _run(harness, ["enc 2 0 0 00"]) == ["error"]


def _parse_dec(lines: list[str]) -> list[tuple[list[Frame], tuple[int, int, int]]]:
    out: list[tuple[list[Frame], tuple[int, int, int]]] = []
    cur: list[Frame] = []
    for ln in lines:
        parts = ln.split()
        if parts[0] == "end":
            out.append((cur, (int(parts[1]), int(parts[2]), int(parts[3]))))
            cur = []
        else:
            pay = b"" if parts[3] == "-" else bytes.fromhex(parts[3])
            cur.append(Frame(int(parts[0], 16), int(parts[1]), int(parts[2]), pay))
    return out


def test_decoders_agree_on_good_corrupted_and_random_streams(harness: Path) -> None:
    rng = random.Random(3)
    streams: list[bytes] = []
    for _ in range(300):
        wires = bytearray(
            b"".join(encode_frame(_random_frame(rng)) for _ in range(rng.randrange(1, 8)))
        )
        kind = rng.randrange(4)
        if kind == 1 and wires:  # corrupt bytes
            for _ in range(rng.randrange(1, 4)):
                wires[rng.randrange(len(wires))] ^= rng.randrange(1, 256)
        elif kind == 2:  # truncate and splice
            cut = rng.randrange(len(wires))
            wires = wires[:cut] + wires[cut + rng.randrange(1, 40) :]
        elif kind == 3:  # random garbage around
            wires = (
                bytearray(rng.randbytes(rng.randrange(60)))
                + wires
                + rng.randbytes(rng.randrange(60))
            )
        streams.append(bytes(wires))
    streams.append(b"\x01" * 100 + encode_frame(_random_frame(rng)))  # overflow then resync
    results = _parse_dec(_run(harness, [f"dec {_hex(s)}" for s in streams]))
    assert len(results) == len(streams)
    decoded_any = 0
    for s, (frames_c, counters_c) in zip(streams, results, strict=True):
        dec = FrameDecoder()
        frames_py = dec.feed(s)
        assert frames_c == frames_py
        assert counters_c == (dec.crc_errors, dec.framing_errors, dec.overflows)
        decoded_any += len(frames_py)
    assert decoded_any > 300


@pytest.mark.parametrize("driver", ["ERM", "LRA", "VOICECOIL"])
def test_sketch_type_checks_against_host_arduino_stubs(driver: str) -> None:
    # Not a cross-compile (no ESP32 toolchain here): g++ checks the sketch's syntax and
    # types for each compile-time driver against minimal stand-ins of the Arduino API.
    gxx = shutil.which("g++")
    if gxx is None:
        pytest.skip("g++ not available")
    r = subprocess.run(
        [
            gxx,
            "-std=gnu++17",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-fsyntax-only",
            f"-I{FIRMWARE / 'test' / 'arduino_stub'}",
            f"-I{FIRMWARE}",
            f"-DGLOVE_DRIVER_{driver}",
            "-x",
            "c++",
            str(FIRMWARE / "glove.ino"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
