"""Serial backend against the device emulator on a pseudo-terminal (real pyserial stack)."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial

from cathsense.devices.glove import GloveError, open_glove
from cathsense.devices.glove.emulator import GloveEmulator
from cathsense.devices.glove.protocol import (
    PROTOCOL_VERSION,
    Actuator,
    Frame,
    FrameDecoder,
    MsgType,
    cobs_encode,
    crc16,
    encode_frame,
    pack_command,
    pack_hello,
    quantise_command,
)
from cathsense.devices.glove.pulse_test import run_pulse
from cathsense.devices.glove.serial_link import SerialGlove
from cathsense.render import ALL_OFF, GloveCommand, RenderSettings, render_torque
from cathsense.render.vibrotactile import Pulse

pytestmark = pytest.mark.timeout(60)

CMD = render_torque([0.05, -0.02, 0.03], RenderSettings())


def _q(cmd: GloveCommand) -> tuple[int, ...]:
    return quantise_command(cmd.frequency_Hz, cmd.amplitude)[1]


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


# --- the host trusts less (issue 21, glove points 1-3) ------------------------------------


def test_rejected_reply_is_not_an_acknowledgement(emu: GloveEmulator) -> None:
    too_high = GloveCommand((1500.0,) + (0.0,) * 5, (1.0,) + (0.0,) * 5)  # > 1000 Hz
    with open_glove("serial", port=emu.port) as g:
        assert isinstance(g, SerialGlove)
        g.send(CMD)
        assert g.wait_ack(1.0) is not None
        g.send(too_high)
        tel = g.wait_ack(1.0)
        assert tel is not None and tel.rejected
        assert tel.amplitudes == _q(CMD)  # refused whole: nothing changed
        time.sleep(0.2)
        assert g.rejected == 1
        assert g.resends == 0  # a refused command is not pushed again
        report = run_pulse(g, Pulse(0.0, 0.05, 0, 1.0, too_high))
        assert report["acknowledged"] is False and report["ok"] is False


@pytest.mark.parametrize("channels", [5, 7])
def test_hello_ack_with_other_than_six_channels_is_refused(link: Path, channels: int) -> None:
    with (
        GloveEmulator(link, n_channels=channels),
        pytest.raises(GloveError, match=f"reports {channels} channels; this host drives exactly 6"),
    ):
        open_glove("serial", port=str(link))


def test_actuator_other_than_the_profile_is_refused(link: Path) -> None:
    with GloveEmulator(link, actuator=Actuator.LRA):
        with pytest.raises(GloveError, match="drives lra actuators, but the profile is voice-coil"):
            open_glove("serial", port=str(link), actuator="voice-coil")
        with open_glove("serial", port=str(link), actuator="LRA") as g:
            assert g.info()["actuator"] == "lra"


def test_watchdog_trip_is_counted_and_the_command_comes_back(emu: GloveEmulator) -> None:
    with open_glove("serial", port=emu.port) as g:
        assert isinstance(g, SerialGlove)
        g.send(CMD)
        assert g.wait_ack(1.0) is not None
        with g._lock:  # the host stalls: no heartbeat for longer than the watchdog
            time.sleep(0.3)
        assert _until(lambda: g.watchdog_trips == 1)
        assert emu.events_of("watchdog")
        assert _until(lambda: emu.amplitudes == _q(CMD))  # re-sent by the link
        assert g.resends >= 1
        assert g.connected and not g.faults


def test_motors_come_back_after_a_reconnect_without_a_new_send(
    emu: GloveEmulator, link: Path
) -> None:
    g = open_glove("serial", port=str(link), reconnect_s=0.02)
    try:
        g.send(CMD)
        g.wait_ack(1.0)
        emu.stop()
        assert _until(lambda: not g.connected)
        back = GloveEmulator(link).start()
        try:
            assert _until(lambda: g.connected)
            assert _until(lambda: back.amplitudes == _q(CMD))
            assert [e.kind for e in back.events][:3] == ["hello", "all_off", "command"]
        finally:
            g.close()
            back.stop()
    finally:
        g.close()


def test_a_lost_reply_neither_lengthens_the_pulse_nor_hides_the_state(link: Path) -> None:
    lost: list[int] = []

    def lose_first_command_reply(f: Frame) -> bool:
        if f.type == MsgType.COMMAND and not lost:
            lost.append(f.seq)
            return True
        return False

    with GloveEmulator(link, corrupt_reply=lose_first_command_reply) as emu:
        with open_glove("serial", port=str(link)) as g:
            assert isinstance(g, SerialGlove)
            cmd = GloveCommand((250.0,) + (0.0,) * 5, (1.0,) + (0.0,) * 5)
            report = run_pulse(g, Pulse(0.0, 0.2, 0, 1.0, cmd))
            assert lost
            # the host's reader counts the bad frame on its own thread: on a loaded machine
            # that can come after the pulse has ended
            deadline = time.monotonic() + 6.0
            while (g.rx_errors()["crc"], g.lost_replies) != (1, 1):
                if time.monotonic() > deadline:
                    break
                time.sleep(0.01)
            assert g.rx_errors()["crc"] == 1 and g.lost_replies == 1
        on = emu.events_of("command")[0].t_s
        off = next(e.t_s for e in emu.events if e.kind == "all_off" and e.t_s > on)
    # The old host waited 0.5 s for the lost reply first: 0.7 s on. Now 0.2 s + latency.
    assert 0.19 <= off - on < 0.45  # 0.2 s, less the timer slack of a loaded machine
    assert report["acknowledged"] is True  # a heartbeat's reply stood in for the lost one
    assert report["applied_amplitude"] == 1.0
    assert report["ok"] is True or report["interrupted"]  # a stall of this machine, reported


def test_pulse_test_fails_when_a_motor_does_not_apply(link: Path) -> None:
    with GloveEmulator(link, dead_channels={2}), open_glove("serial", port=str(link)) as g:
        cmd = GloveCommand((0.0,) * 2 + (250.0,) + (0.0,) * 3, (0.0,) * 2 + (1.0,) + (0.0,) * 3)
        report = run_pulse(g, Pulse(0.0, 0.1, 2, 1.0, cmd))
    assert report["acknowledged"] is True
    assert report["applied_amplitude"] == 0.0 and report["applied_at_end"] == 0.0
    assert report["ok"] is False


def test_fault_during_a_pulse_is_reported(emu: GloveEmulator, link: Path) -> None:
    g = open_glove("serial", port=str(link), reconnect_s=0.02)
    backs: list[GloveEmulator] = []

    def unplug_and_replug() -> None:
        time.sleep(0.15)
        emu.stop()
        time.sleep(0.1)
        backs.append(GloveEmulator(link).start())

    try:
        cmd = GloveCommand((250.0,) + (0.0,) * 5, (1.0,) + (0.0,) * 5)
        t = threading.Thread(target=unplug_and_replug)
        t.start()
        report = run_pulse(g, Pulse(0.0, 1.5, 0, 1.0, cmd))
        t.join()
        assert report["faults"] >= 1 and report["reconnects"] >= 1
        assert report["interrupted"] is True and report["ok"] is False
        assert report["applied_at_end"] == 1.0  # the link brought the motor back
    finally:
        g.close()
        for b in backs:
            b.stop()


def test_host_counts_its_receive_errors_by_kind(emu: GloveEmulator) -> None:
    with open_glove("serial", port=emu.port) as g:
        assert isinstance(g, SerialGlove)
        good = encode_frame(Frame(MsgType.TELEMETRY, 7, 0, bytes(15)))
        bad_crc = bytearray(good)
        bad_crc[-2] ^= 0x01
        raw = bytes((0x99, 0, 0, 0, 0, 0, 0))  # a type nobody knows, with a good CRC
        unknown = b"\x00" + cobs_encode(raw + crc16(raw).to_bytes(2, "little")) + b"\x00"
        emu.inject(bytes(bad_crc))
        emu.inject(good[:6] + b"\x00")  # truncated
        emu.inject(b"\x00\x05\x01\x02\x00")  # a COBS block past the delimiter: truncated
        emu.inject(unknown)
        emu.inject(b"\x00" + bytes(range(1, 60)) + b"\x00")  # garbage: too long for any frame
        want = {"crc": 1, "truncated": 2, "unknown_type": 1, "garbage": 1}
        assert _until(lambda: g.rx_errors() == want)
        assert g.stats()["rx_errors"] == want
        time.sleep(0.1)
        assert g.connected and not g.faults  # dropped frames alone are no fault


def test_no_answer_for_300ms_is_a_fault(link: Path) -> None:
    with (
        GloveEmulator(link, corrupt_reply=lambda f: f.type == MsgType.HEARTBEAT),
        open_glove("serial", port=str(link), reconnect_s=1.0) as g,
    ):
        assert isinstance(g, SerialGlove)
        t0 = time.monotonic()
        assert _until(lambda: bool(g.faults), 3.0)
        # The clock ran from the first unanswered heartbeat (40 ms after the ALL_OFF).
        assert 0.3 <= time.monotonic() - t0 < 2.0
        assert "unanswered for 0.3 s" in g.faults[0]
