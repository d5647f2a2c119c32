"""Serial backend against the device emulator on a pseudo-terminal (real pyserial stack)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial

from cathsense.devices.glove import GloveError, open_glove
from cathsense.devices.glove.emulator import GloveEmulator
from cathsense.devices.glove.protocol import (
    PROTOCOL_VERSION,
    Frame,
    FrameDecoder,
    MsgType,
    encode_frame,
    pack_command,
    pack_hello,
)
from cathsense.devices.glove.serial_link import SerialGlove
from cathsense.render import ALL_OFF, GloveCommand, RenderSettings, render_torque

pytestmark = pytest.mark.timeout(60)

CMD = render_torque([0.05, -0.02, 0.03], RenderSettings())


def _until(cond: Callable[[], bool], timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


@pytest.fixture
def link(tmp_path: Path) -> Path:
    return tmp_path / "glove"


@pytest.fixture
def emu(link: Path) -> Iterator[GloveEmulator]:
    e = GloveEmulator(link).start()
    yield e
    e.stop()


def test_round_trip(emu: GloveEmulator) -> None:
    with open_glove("serial", port=emu.port) as g:
        assert isinstance(g, SerialGlove)
        assert g.hello is not None and g.hello.version == PROTOCOL_VERSION
        assert g.send(CMD)
        tel = g.wait_ack(1.0)
        assert tel is not None and tel.ready
        assert tel.amplitudes == tuple(round(a * 255) for a in CMD.amplitude)
        assert emu.frequency_Hz == pytest.approx(CMD.frequency_Hz, abs=0.05)
        assert g.rtt_s is not None and 0 < g.rtt_s < 0.5
        # The first frames after the handshake are HELLO then ALL_OFF, then ours.
        kinds = [e.kind for e in emu.events]
        assert kinds[:3] == ["hello", "all_off", "command"]


def test_heartbeat_keeps_motors_on_past_the_watchdog(emu: GloveEmulator) -> None:
    with open_glove("serial", port=emu.port) as g:
        g.send(CMD)
        g.wait_ack(1.0)
        time.sleep(0.35)
        assert emu.amplitudes == tuple(round(a * 255) for a in CMD.amplitude)
        assert not emu.events_of("watchdog")
        assert any(f.type == MsgType.HEARTBEAT for f in emu.frames)


def test_all_off_on_close(emu: GloveEmulator) -> None:
    g = open_glove("serial", port=emu.port)
    g.send(CMD)
    g.wait_ack(1.0)
    g.close()
    assert _until(lambda: emu.events[-1].kind == "all_off")
    assert emu.amplitudes == (0,) * 6
    assert not emu.events_of("watchdog")  # off because of ALL_OFF, not the watchdog
    with pytest.raises(GloveError, match="after close"):
        g.send(CMD)


def test_reconnect_after_device_goes_away_and_comes_back(emu: GloveEmulator, link: Path) -> None:
    g = open_glove("serial", port=str(link), reconnect_s=0.02)
    try:
        g.send(CMD)
        g.wait_ack(1.0)
        emu.stop()
        assert _until(lambda: not g.connected)
        assert g.faults
        assert g.send(CMD) is False  # link down: refused, not raised
        time.sleep(0.1)
        back = GloveEmulator(link).start()
        try:
            assert _until(lambda: g.connected)
            assert g.reconnects == 1
            assert g.send(CMD)
            assert g.wait_ack(1.0) is not None
            kinds = [e.kind for e in back.events]
            assert kinds[:3] == ["hello", "all_off", "command"]
        finally:
            g.close()
            back.stop()
    finally:
        g.close()


def test_emulator_watchdog_switches_off_after_100ms_of_silence(emu: GloveEmulator) -> None:
    # A raw pyserial host that stops talking (no heartbeat): the device must switch off.
    port = serial.Serial(emu.port, 1_000_000, timeout=0.01)
    try:
        dec = FrameDecoder()
        port.write(encode_frame(Frame(MsgType.HELLO, 0, 0, pack_hello())))
        assert _until(lambda: any(f.type == MsgType.HELLO_ACK for f in dec.feed(port.read(64))))
        port.write(
            encode_frame(
                Frame(MsgType.COMMAND, 1, 0, pack_command(CMD.frequency_Hz, CMD.amplitude))
            )
        )
        assert _until(lambda: bool(emu.events_of("command")))
        t_last = emu.frames[-1]
        assert t_last.type == MsgType.COMMAND
        t_cmd = emu.events_of("command")[-1].t_s
        assert _until(lambda: bool(emu.events_of("watchdog")), 1.0)
        delay = emu.events_of("watchdog")[0].t_s - t_cmd
        assert 0.100 <= delay < 0.150
        assert emu.amplitudes == (0,) * 6
    finally:
        port.close()


def test_command_before_handshake_is_refused(emu: GloveEmulator) -> None:
    port = serial.Serial(emu.port, 1_000_000, timeout=0.01)
    try:
        port.write(
            encode_frame(
                Frame(MsgType.COMMAND, 1, 0, pack_command(CMD.frequency_Hz, CMD.amplitude))
            )
        )
        time.sleep(0.05)
        assert not emu.events_of("command")
        assert emu.amplitudes == (0,) * 6
    finally:
        port.close()


def test_version_mismatch_is_an_error(link: Path) -> None:
    with (
        GloveEmulator(link, version=(PROTOCOL_VERSION[0] + 1, 0)),
        pytest.raises(GloveError, match="version mismatch"),
    ):
        open_glove("serial", port=str(link), handshake_timeout_s=0.5)


def test_missing_port_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(GloveError, match="nothing-here"):
        open_glove("serial", port=str(tmp_path / "nothing-here"))


def test_non_finite_command_never_reaches_the_wire(emu: GloveEmulator) -> None:
    with open_glove("serial", port=emu.port) as g:
        g.send(CMD)
        g.wait_ack(1.0)
        bad = object.__new__(GloveCommand)  # bypass validation, as a buggy caller might
        object.__setattr__(bad, "frequency_Hz", (float("nan"),) * 6)
        object.__setattr__(bad, "amplitude", (1.0,) * 6)
        with pytest.raises(ValueError, match="frequency_Hz"):
            g.send(bad)
        assert _until(lambda: emu.amplitudes == (0,) * 6)  # the fault sent all-off
        assert all(e.kind != "command" or e.amplitudes != (255,) * 6 for e in emu.events)


def test_missing_pyserial_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "serial", None)
    with pytest.raises(GloveError, match=r"pip install cathsense\[serial\]"):
        open_glove("serial", port="/dev/null")


def test_registry_and_sim_backend() -> None:
    with pytest.raises(GloveError, match="unknown glove backend 'usb'"):
        open_glove("usb")
    g = open_glove("sim")
    g.send(CMD)
    assert g.telemetry() is not None and g.telemetry().amplitudes[0] == 255  # type: ignore[union-attr]
    g.close()
    hist = g.history  # type: ignore[attr-defined]
    assert [c for _, c in hist] == [CMD, ALL_OFF]
