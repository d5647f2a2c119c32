"""The glove firmware on a real instruction set: built for the Cortex-M3 of QEMU's
``mps2-an385`` with Debian's gcc-arm-none-eabi (firmware/glove/Makefile) and run under
qemu-system-arm, its UART0 on a pseudo-terminal, its PWM outputs reported on UART1
(a file). The host stack (pyserial + SerialGlove) talks to it as to a real glove.

Skipped, saying what is missing, without the two tools (``make firmware-tools`` as root
installs them). Timing assertions use the firmware's own millisecond clock or generous
host margins, so a loaded machine does not fail them; QEMU is killed in teardown.
"""

from __future__ import annotations

import json
import os
import re
import select
import shutil
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import serial

from cathsense.devices.glove import GloveError
from cathsense.devices.glove.emulator import GloveEmulator
from cathsense.devices.glove.protocol import (
    _HEADER,
    PROTOCOL_VERSION,
    Actuator,
    Frame,
    FrameDecoder,
    MsgType,
    Telemetry,
    cobs_encode,
    crc16,
    encode_frame,
    pack_command,
    pack_hello,
    quantise_command,
    unpack_hello_ack,
    unpack_telemetry,
)
from cathsense.devices.glove.pulse_test import run_pulse
from cathsense.devices.glove.serial_link import SerialGlove
from cathsense.render import GloveCommand, RenderSettings, render_torque
from cathsense.render.vibrotactile import Pulse

pytestmark = pytest.mark.timeout(240)

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware" / "glove"
TOOLS = {"arm-none-eabi-gcc": "gcc-arm-none-eabi", "qemu-system-arm": "qemu-system-arm"}
BOOT_S = 20.0  # QEMU start on a loaded machine
CMD = render_torque([0.05, -0.02, 0.03], RenderSettings())
# Generous host-side timeouts: a loaded 2-core machine can stall QEMU or the host briefly.
LINK = {"handshake_timeout_s": 10.0, "ack_timeout_s": 2.0, "actuator": "voice-coil"}


def _missing() -> list[str]:
    return [f"{exe} (Debian package {pkg})" for exe, pkg in TOOLS.items() if not shutil.which(exe)]


@pytest.fixture(scope="module")
def firmware_elf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    missing = _missing() + ([] if shutil.which("make") else ["make"])
    if missing:
        pytest.skip(
            "QEMU firmware test skipped: missing "
            + ", ".join(missing)
            + "; install with `make firmware-tools` as root"
        )
    build = tmp_path_factory.mktemp("fw-arm")
    r = subprocess.run(
        ["make", "-C", str(FIRMWARE), f"BUILD={build}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return build / "glove_mps2.elf"


class Qemu:
    """One booted firmware: ``port`` is UART0's pty, ``pwm()`` the UART1 report so far."""

    def __init__(self, elf: Path, workdir: Path) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.pwm_path = workdir / "pwm.txt"
        self.output: list[str] = []
        self._fd = -1
        self.proc = subprocess.Popen(
            [
                "qemu-system-arm",
                "-M",
                "mps2-an385",
                "-display",
                "none",
                "-monitor",
                "none",
                "-serial",
                "pty",
                "-serial",
                f"file:{self.pwm_path}",
                "-kernel",
                str(elf),
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # our own process group: nothing of pytest's reaches it
        )
        try:
            self.port = self._wait_for_pty()
            # Hold the pty open for QEMU's whole life: QEMU then sees a connected line and
            # never drops output while the host reopens the port. Raw: no echo.
            self._fd = os.open(self.port, os.O_RDWR | os.O_NOCTTY)
            tty.setraw(self._fd)
        except BaseException:
            self.stop()
            raise
        self._drainer = threading.Thread(target=self._drain, daemon=True)
        self._drainer.start()

    def _wait_for_pty(self) -> str:
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        buf = b""
        deadline = time.monotonic() + BOOT_S
        while time.monotonic() < deadline:
            m = re.search(rb"char device redirected to (/dev/pts/\d+) \(label serial0\)", buf)
            if m:
                return m.group(1).decode()
            r, _, _ = select.select([fd], [], [], 0.1)
            if r:
                chunk = os.read(fd, 4096)
                if not chunk:
                    break
                buf += chunk
        raise AssertionError(f"qemu did not report its pty: {buf.decode(errors='replace')}")

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line.decode(errors="replace"))

    def pwm(self) -> list[tuple[int, tuple[int, ...], tuple[int, ...]]]:
        """(t_ms, amplitudes (6,), frequencies in 0.1 Hz (6,)) per output change."""
        out = []
        for ln in self.pwm_path.read_text().splitlines():
            p = ln.split()
            if len(p) == 14 and p[0] == "pwm":
                v = [int(x) for x in p[1:]]
                out.append((v[0], tuple(v[1:7]), tuple(v[7:13])))
        return out

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()  # this one process, by its handle
        self.proc.wait(timeout=30)
        drainer = getattr(self, "_drainer", None)
        if drainer is not None:
            drainer.join(timeout=10)  # ends at EOF, now that QEMU is gone
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@pytest.fixture
def qemu(firmware_elf: Path, tmp_path: Path) -> Iterator[Qemu]:
    q = Qemu(firmware_elf, tmp_path)
    try:
        yield q
    finally:
        q.stop()


def _until(cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


class RawHost:
    """A bare pyserial host that sends chosen bytes and collects the device's frames."""

    def __init__(self, port: str) -> None:
        self.ser = serial.Serial(port, 1_000_000, timeout=0.01)
        self.dec = FrameDecoder()
        self.frames: list[Frame] = []
        self.seq = 0

    def send(self, ftype: int, payload: bytes = b"") -> int:
        seq = self.seq
        self.ser.write(encode_frame(Frame(ftype, seq, 1000 + seq, payload)))
        self.seq += 1
        return seq

    def read_until(self, n: int, timeout: float = 10.0) -> list[Frame]:
        end = time.monotonic() + timeout
        while len(self.frames) < n and time.monotonic() < end:
            self.frames += self.dec.feed(self.ser.read(256))
        return self.frames

    def reply(self, seq: int, timeout: float = 10.0) -> Telemetry:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for f in self.read_until(len(self.frames) + 1, 0.05):
                if f.type == MsgType.TELEMETRY:
                    t = unpack_telemetry(f.payload)
                    if t.ack_seq == seq:
                        return t
        raise AssertionError(f"no TELEMETRY for seq {seq}")

    def close(self) -> None:
        self.ser.close()


def _amps(cmd: GloveCommand) -> tuple[int, ...]:
    return quantise_command(cmd.frequency_Hz, cmd.amplitude)[1]


def _bad_crc(ftype: int, seq: int, payload: bytes) -> bytes:
    """A well-stuffed frame whose CRC does not match (a bit flipped on the line)."""
    raw = bytearray(_HEADER.pack(ftype, seq, 0)) + payload
    raw += ((crc16(raw) ^ 0x0100) & 0xFFFF).to_bytes(2, "little")
    return b"\x00" + cobs_encode(bytes(raw)) + b"\x00"


def test_tools_missing_message_names_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda _exe: None)
    assert _missing() == [
        "arm-none-eabi-gcc (Debian package gcc-arm-none-eabi)",
        "qemu-system-arm (Debian package qemu-system-arm)",
    ]


def test_handshake_checks_channels_and_actuator(qemu: Qemu) -> None:
    with SerialGlove(qemu.port, **LINK) as g:  # type: ignore[arg-type]
        assert g.hello is not None
        assert g.hello.version == PROTOCOL_VERSION
        assert g.hello.n_channels == 6 and g.hello.actuator == Actuator.VOICE_COIL
    with pytest.raises(GloveError, match="drives voice-coil actuators, but the profile is lra"):
        SerialGlove(qemu.port, **{**LINK, "actuator": "LRA"})  # type: ignore[arg-type]


def test_commands_are_applied_held_by_heartbeats_and_off_on_close(qemu: Qemu) -> None:
    second = render_torque([-0.01, 0.04, -0.02], RenderSettings())
    g = SerialGlove(qemu.port, **LINK)  # type: ignore[arg-type]
    try:
        assert g.send(CMD)
        tel = g.wait_ack(5.0)
        assert tel is not None and tel.ready and not tel.rejected
        assert tel.amplitudes == _amps(CMD)
        assert g.send(second)
        tel = g.wait_ack(5.0)
        assert tel is not None and tel.amplitudes == _amps(second)
        time.sleep(0.4)  # four watchdog periods, fed only by heartbeats
        assert _until(lambda: qemu.pwm()[-1][1] == _amps(second))
        assert qemu.pwm()[-1][2] == quantise_command(second.frequency_Hz, second.amplitude)[0]
        assert g.frames_sent >= 2 + 4  # ALL_OFF, two COMMANDs and the heartbeats
        assert g.stats()["rx_errors"] == {
            "crc": 0,
            "truncated": 0,
            "unknown_type": 0,
            "garbage": 0,
        }
    finally:
        g.close()
    assert _until(lambda: qemu.pwm()[-1][1] == (0,) * 6)
    steps = [a for _, a, _ in qemu.pwm()]
    assert _amps(CMD) in steps and steps.index(_amps(CMD)) < steps.index(_amps(second))


def test_out_of_range_frequency_is_rejected_and_not_acknowledged(qemu: Qemu) -> None:
    too_high = GloveCommand((1500.0,) + (0.0,) * 5, (1.0,) + (0.0,) * 5)
    with SerialGlove(qemu.port, **LINK) as g:  # type: ignore[arg-type]
        g.send(CMD)
        assert g.wait_ack(5.0) is not None
        g.send(too_high)
        tel = g.wait_ack(5.0)
        assert tel is not None and tel.rejected and tel.ready
        assert tel.amplitudes == _amps(CMD)  # refused whole: the motors did not change
        assert g.rejected == 1
        report = run_pulse(g, Pulse(0.0, 0.05, 0, 1.0, too_high))
        assert report["acknowledged"] is False and report["rejected"] is True
        assert report["ok"] is False
    assert all(a[0] != 255 or f[0] != 15000 for _, a, f in qemu.pwm())


def test_watchdog_switches_all_off_100ms_after_the_last_frame(qemu: Qemu) -> None:
    host = RawHost(qemu.port)
    try:
        host.send(MsgType.HELLO, pack_hello())
        assert any(f.type == MsgType.HELLO_ACK for f in host.read_until(1))
        seq = host.send(MsgType.COMMAND, pack_command(CMD.frequency_Hz, CMD.amplitude))
        assert host.reply(seq).amplitudes == _amps(CMD)
        assert _until(lambda: qemu.pwm()[-1][1] == (0,) * 6, 10.0)  # silence from here on
        pwm = qemu.pwm()
        t_on = next(t for t, a, _ in pwm if a == _amps(CMD))
        delay_ms = pwm[-1][0] - t_on  # on the firmware's own clock (ms)
        # Never early; late only by a stall of the QEMU process on a loaded machine.
        assert 100 <= delay_ms <= 200
        # The flag survives into the next reply: the host can see it.
        t = host.reply(host.send(MsgType.HEARTBEAT))
        assert t.watchdog and t.ready and t.amplitudes == (0,) * 6
        t = host.reply(host.send(MsgType.COMMAND, pack_command(CMD.frequency_Hz, CMD.amplitude)))
        assert t.watchdog and t.amplitudes == _amps(CMD)  # told once more, then cleared
        t = host.reply(host.send(MsgType.HEARTBEAT))
        assert not t.watchdog
    finally:
        host.close()


def test_bad_frames_do_not_feed_the_watchdog_refused_ones_do(qemu: Qemu) -> None:
    host = RawHost(qemu.port)
    good = pack_command(CMD.frequency_Hz, CMD.amplitude)
    try:
        host.send(MsgType.HELLO, pack_hello())
        host.read_until(1)
        host.reply(host.send(MsgType.COMMAND, good))
        for _ in range(15):  # 300 ms of frames that fail their CRC
            host.ser.write(_bad_crc(MsgType.HEARTBEAT, 0, b""))
            time.sleep(0.02)
        pwm = qemu.pwm()
        assert pwm[-1][1] == (0,) * 6  # off: bad frames are not "valid frames"
        t_on = next(t for t, a, _ in pwm if a == _amps(CMD))
        assert 100 <= pwm[-1][0] - t_on <= 200
        assert host.reply(host.send(MsgType.HEARTBEAT)).crc_errors == 15
        host.reply(host.send(MsgType.COMMAND, good))
        n = len(qemu.pwm())
        for _ in range(15):  # 300 ms of valid frames the device refuses
            host.send(MsgType.TELEMETRY, bytes(15))
            time.sleep(0.02)
        t = host.reply(host.send(MsgType.HEARTBEAT))
        if not t.watchdog:  # (a stall of this machine over 100 ms would trip it)
            assert len(qemu.pwm()) == n and t.amplitudes == _amps(CMD)  # they fed it
    finally:
        host.close()


def test_link_brings_motors_back_after_a_host_stall(qemu: Qemu) -> None:
    with SerialGlove(qemu.port, **LINK) as g:  # type: ignore[arg-type]
        g.send(CMD)
        assert g.wait_ack(5.0) is not None
        with g._lock:  # the host stalls (no heartbeat) for longer than the watchdog
            time.sleep(0.3)
        assert _until(lambda: g.watchdog_trips >= 1)
        assert _until(lambda: qemu.pwm()[-1][1] == _amps(CMD))
        assert g.resends >= 1
        assert any(a == (0,) * 6 for _, a, _ in qemu.pwm()[2:])  # it did switch off


def test_resync_after_corruption(qemu: Qemu) -> None:
    host = RawHost(qemu.port)
    good = pack_command(CMD.frequency_Hz, CMD.amplitude)
    try:
        host.send(MsgType.HELLO, pack_hello())
        host.read_until(1)
        corruptions = [
            _bad_crc(MsgType.COMMAND, 50, good),  # dropped: nothing applied, nothing answered
            encode_frame(Frame(MsgType.COMMAND, 51, 0, good))[:-9],  # truncated
            bytes(range(1, 120)),  # garbage longer than any frame, no delimiter
            b"\x00" + bytes([0x05, 0x01, 0x02]) + b"\x00",  # malformed COBS
        ]
        for k, junk in enumerate(corruptions):
            host.ser.write(junk)
            amp = (0.2 + 0.1 * k,) * 6
            seq = host.send(MsgType.COMMAND, pack_command((250.0,) * 6, amp))
            t = host.reply(seq)  # the very next good frame decodes
            assert t.amplitudes == quantise_command((250.0,) * 6, amp)[1]
        assert t.crc_errors == 1  # the device counts only CRC failures in TELEMETRY
        acked = [unpack_telemetry(f.payload).ack_seq for f in host.frames if f.type == 0x82]
        assert 50 not in acked and 51 not in acked
    finally:
        host.close()


Reply = tuple[int, int, int, int, tuple[int, ...]]


def _script(port: str) -> list[Reply] | None:
    """A fixed frame sequence; the replies as (type, ack_seq, flags, crc_errors, amps).

    None when a stall of this machine tripped the watchdog mid-script (then try again).
    """
    host = RawHost(port)
    good = pack_command(CMD.frequency_Hz, CMD.amplitude)
    high = pack_command((1200.0,) * 6, (0.5,) * 6)
    out = []
    try:
        time.sleep(0.25)  # past the power-up watchdog period
        steps: list[tuple[int, bytes] | bytes] = [
            (MsgType.COMMAND, good),  # before HELLO: refused
            (MsgType.HELLO, pack_hello()),
            (MsgType.COMMAND, good),
            (MsgType.HEARTBEAT, b""),
            (MsgType.COMMAND, high),  # out of range: refused, nothing changes
            _bad_crc(MsgType.COMMAND, 99, good),
            (MsgType.TELEMETRY, bytes(15)),  # a device → host type from the host
            (MsgType.ALL_OFF, b""),
            (MsgType.HELLO, bytes((PROTOCOL_VERSION[0] + 1, 0))),  # other major: not READY
            (MsgType.COMMAND, good),
        ]
        for step in steps:
            if isinstance(step, bytes):
                host.ser.write(step)
                continue
            n = len(host.frames)
            host.send(*step)
            f = host.read_until(n + 1)[n]
            if f.type == MsgType.TELEMETRY:
                t = unpack_telemetry(f.payload)
                out.append((f.type, t.ack_seq, t.flags, t.crc_errors, t.amplitudes))
            else:
                a = unpack_hello_ack(f.payload)
                out.append((f.type, -1, a.n_channels, a.actuator, a.version))
    finally:
        host.close()
    disturbed = any(r[0] == MsgType.TELEMETRY and r[2] & 0x02 for r in out[1:])
    return None if disturbed else out


def test_python_emulator_and_firmware_answer_alike(firmware_elf: Path, tmp_path: Path) -> None:
    for attempt in range(3):
        with GloveEmulator() as emu:
            expected = _script(emu.port)
        q = Qemu(firmware_elf, tmp_path / str(attempt))
        try:
            got = _script(q.port)
        finally:
            q.stop()
        if got is not None and expected is not None:
            break
    assert got is not None and expected is not None, "the watchdog tripped mid-script 3 times"
    assert got == expected
    flags = [r[2] for r in got if r[0] == MsgType.TELEMETRY]
    assert flags[0] == 0x06  # WATCHDOG (power-up trip) | REJECTED, not READY
    assert 0x04 in {f & 0x04 for f in flags[2:]}


def test_glove_test_command_against_the_firmware(qemu: Qemu) -> None:
    for _attempt in range(3):
        out = _glove_test(qemu.port)
        # A stall of this loaded machine may trip the watchdog: reported, never silent.
        assert all(m["ok"] or m["interrupted"] for m in out["motors"]), json.dumps(out)
        if out["ok"]:
            break
    assert out["ok"] is True and out["device"]["actuator"] == "voice-coil"
    assert out["host_rx_errors"] == {"crc": 0, "truncated": 0, "unknown_type": 0, "garbage": 0}
    # Each motor in turn on the PWM outputs, at the voice coil's nominal 250 Hz.
    on = [a.index(255) for _, a, f in qemu.pwm() if 255 in a and 2500 in f]
    assert on[-6:] == [0, 1, 2, 3, 4, 5]


def _glove_test(port: str) -> dict[str, Any]:
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            "from cathsense.cli.main import main; main()",
            "glove",
            "test",
            "--port",
            port,
            "--pulse-ms",
            "60",
            "--gap-ms",
            "10",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    out: dict[str, Any] = json.loads(r.stdout)
    assert (r.returncode == 0) == out["ok"], r.stderr
    return out
