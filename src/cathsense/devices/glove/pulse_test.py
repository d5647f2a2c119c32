"""Pulse each motor in turn and report what the device says it applied (``glove test``).

The pulse is timed from the moment its COMMAND is sent, never from its
acknowledgement: neither a lost nor a late reply lengthens it (a lost one is stood in
for by the next, a heartbeat's). Every reply to a frame sent during the pulse is
checked: the motor must show the commanded level from the first reply to the last,
the others must be off, and no fault, reconnect or watchdog trip may occur. ``ok`` is
true only then.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from cathsense.devices.glove.base import GloveDevice
from cathsense.devices.glove.protocol import AMP_MAX, seq_at_or_after
from cathsense.render.vibrotactile import MOTOR_NAMES, Pulse

_POLL_S = 0.002


def _counters(device: GloveDevice) -> tuple[int, int, int]:
    """Faults, reconnects and device watchdog trips so far (0 for backends without them)."""
    return (
        len(getattr(device, "faults", ())),
        int(getattr(device, "reconnects", 0)),
        int(getattr(device, "watchdog_trips", 0)),
    )


def _level(q: int | None) -> float | None:
    return None if q is None else q / AMP_MAX


def run_pulse(
    device: GloveDevice,
    pulse: Pulse,
    clock: Callable[[], float] = time.monotonic,
    ack_timeout_s: float = 1.0,
) -> dict[str, Any]:
    """One pulse on ``pulse.channel`` for ``pulse.duration_s``, then all-off; its report.

    The all-off goes out ``duration_s`` after the COMMAND whatever the replies do; the
    replies to the frames sent meanwhile (the COMMAND, heartbeats) are then read from
    the device's reply log, up to the reply to the all-off (``ack_timeout_s``), so a
    slow link is judged on what the device said, not on when it said it.
    """
    ch = pulse.channel
    want = math.floor(pulse.level * AMP_MAX + 0.5)  # the wire quantisation
    before = _counters(device)
    t_on = clock()
    device.send(pulse.command)
    seq: int | None = getattr(device, "last_seq", None)
    while (left := t_on + pulse.duration_s - clock()) > 0:
        time.sleep(min(_POLL_S, left))
    device.all_off()
    t_off = clock()
    off_seq: int | None = getattr(device, "last_seq", None)
    off = device.wait_ack(ack_timeout_s, seq=off_seq)
    after = _counters(device)
    seen = [
        t
        for t in device.replies_since(seq)
        if off_seq is None or not seq_at_or_after(t.ack_seq, off_seq)
    ]
    first = seen[0] if seen else None
    rtt = getattr(device, "rtt_s", None)
    accepted = [t for t in seen if not t.rejected]
    acknowledged = first is not None and not first.rejected
    last = seen[-1] if seen else None
    held = bool(accepted) and all(t.amplitudes[ch] == want and not t.watchdog for t in accepted)
    others_off = bool(accepted) and all(
        a == 0 for t in accepted for c, a in enumerate(t.amplitudes) if c != ch
    )
    faults, reconnects, trips = (a - b for a, b in zip(after, before, strict=True))
    interrupted = bool(faults or reconnects or trips)
    report: dict[str, Any] = {
        "name": MOTOR_NAMES[ch],
        "commanded_amplitude": pulse.level,
        "frequency_Hz": pulse.command.frequency_Hz[ch],
        "acknowledged": acknowledged,
        "rejected": first is not None and first.rejected,
        "applied_amplitude": _level(first.amplitudes[ch]) if acknowledged and first else None,
        "applied_at_end": _level(last.amplitudes[ch]) if last is not None else None,
        "replies_during_pulse": len(seen),
        "held": held,
        "others_off": others_off,
        "off_after_pulse": off is not None and not off.rejected and not any(off.amplitudes),
        "on_time_ms": round((t_off - t_on) * 1e3, 3),
        "interrupted": interrupted,
        "faults": faults,
        "reconnects": reconnects,
        "watchdog_trips": trips,
        "rtt_ms": None if rtt is None or first is None else round(rtt * 1e3, 3),
    }
    report["ok"] = bool(
        acknowledged
        and held
        and others_off
        and report["off_after_pulse"]
        and not interrupted
        and last is not None
        and last.amplitudes[ch] == want
    )
    return report


def run_pulse_test(
    device: GloveDevice,
    pulses: Sequence[Pulse],
    gap_s: float,
    clock: Callable[[], float] = time.monotonic,
) -> list[dict[str, Any]]:
    """Every pulse in turn (``run_pulse``), ``gap_s`` of all-off between them."""
    out: list[dict[str, Any]] = []
    for p in pulses:
        out.append(run_pulse(device, p, clock))
        time.sleep(gap_s)
    return out
