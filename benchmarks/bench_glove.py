"""Glove benchmarks: render + encode time per frame, and link throughput over a pty.

    .venv/bin/python benchmarks/bench_glove.py

Targets (issue 6): render + encode ≤ 50 µs per frame; the link sustains ≥ 500 frames/s
at 1 Mbaud with frames ≤ 32 bytes. The pty carries bytes faster than a UART, so the
wire-limited rate at 1 Mbaud (10 bits per byte, 8N1) is printed beside the measured one.
"""

from __future__ import annotations

import time

import numpy as np

from cathsense.devices.glove import open_glove
from cathsense.devices.glove.emulator import GloveEmulator
from cathsense.devices.glove.protocol import Frame, MsgType, encode_frame, pack_command
from cathsense.render import RenderSettings, RenderState, UnitTorque, step


def bench_render_encode(n: int = 20000) -> float:
    s = RenderSettings()
    rng = np.random.default_rng(0)
    samples = [
        [UnitTorque(3, rng.normal(0, 0.04, 3)), UnitTorque(2, rng.normal(0, 0.04, 3))]
        for _ in range(256)
    ]
    state = RenderState()
    t0 = time.perf_counter()
    for k in range(n):
        state, cmd = step(s, state, samples[k & 255], k * 1e-3)
        encode_frame(
            Frame(MsgType.COMMAND, k & 0xFFFF, k, pack_command(cmd.frequency_Hz, cmd.amplitude))
        )
    return (time.perf_counter() - t0) / n


def bench_link(duration_s: float = 2.0) -> tuple[float, float, int]:
    """Commands/s the host sends and the emulated device applies (each acknowledged)."""
    s = RenderSettings(unit_cue=False)
    with GloveEmulator() as emu, open_glove("serial", port=emu.port, baudrate=1_000_000) as g:
        state = RenderState()
        sent = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < duration_s:
            state, cmd = step(s, state, [UnitTorque(1, np.array([0.03, -0.01, 0.02]))], sent * 1e-3)
            g.send(cmd)
            sent += 1
            if sent % 64 == 0:  # bound the queue like a real-time loop would
                g.wait_ack(0.5)
        g.wait_ack(1.0)
        elapsed = time.perf_counter() - t0
        applied = len(emu.events_of("command"))
        lost = sent - applied
    frame_bytes = len(encode_frame(Frame(MsgType.COMMAND, 0, 0, bytes(18))))
    wire_rate = 1_000_000 / (10 * frame_bytes)
    return applied / elapsed, wire_rate, lost


def main() -> None:
    per_frame = bench_render_encode()
    print(f"render+encode: {per_frame * 1e6:.1f} us/frame (target <= 50 us)")
    rate, wire_rate, lost = bench_link()
    frame_bytes = len(encode_frame(Frame(MsgType.COMMAND, 0, 0, bytes(18))))
    print(
        f"link over pty (pyserial, acknowledged by emulator): {rate:.0f} frames/s, "
        f"{lost} lost (target >= 500 frames/s)"
    )
    print(
        f"wire limit at 1 Mbaud 8N1: {wire_rate:.0f} command frames/s "
        f"({frame_bytes} bytes/frame, telemetry flows the other way on full duplex)"
    )


if __name__ == "__main__":
    main()
