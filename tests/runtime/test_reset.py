"""E-stop and reset: a reset resumes holding where the robot is, with no transient.

After an e-stop in contact the robot is deflected; resuming from the measured joint
variables commanded a set-point tens of mrad away and the drive answered with a saturated
torque (a ~93 N pull, "tension limit" at once). The reset now resumes from the command
whose set-point is the held motor angles.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest

from cathsense.runtime.loop import LoopConfig, SafetyConfig
from cathsense.runtime.system import SimSystem, build_sim_system


@pytest.fixture
def two_busy_processes() -> Iterator[None]:
    """Two CPU-bound processes beside the test, as on a loaded CI machine."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=10)


def _tension_rise(s: SimSystem, ticks: int) -> float:
    """Largest measured tension over ``ticks`` virtual ticks."""
    rt = s.runtime
    mx = 0.0
    for _ in range(ticks):
        rt.run_for(2e-3)
        mx = max(mx, float(rt.snapshot().tensions_N.max()))
    return mx


def test_reset_in_contact_holds_without_a_transient() -> None:
    s = build_sim_system(scene="disengage", master="web", realtime=False)
    try:
        rt = s.runtime
        rt.run_for(0.3)
        before = float(rt.snapshot().tensions_N.max())
        assert before > 10.0  # in contact: the case that used to trip
        for _ in range(50):
            rt.estop("e-stop (test)")
            rt.run_for(0.01)
            assert rt.fault == "e-stop (test)"
            rt.reset()
            peak = _tension_rise(s, 25)
            assert rt.fault is None, rt.trips[-1]
            # the hold yields by the drive's steady-state error; nothing near a pull
            assert peak < before + 3.0
        q_cmd = rt.snapshot().q_target
        assert np.all(np.isfinite(q_cmd))
    finally:
        s.close()


def test_fifty_resets_in_real_time_beside_two_busy_processes(two_busy_processes: None) -> None:
    # the watchdog is not under test here: a generous one, so that a loaded machine's
    # scheduling stalls cannot trip it; every trip must be one of the test's e-stops
    cfg = LoopConfig(safety=SafetyConfig(watchdog_s=2.0))
    s = build_sim_system(scene="disengage", master="web", config=cfg, realtime=True)
    rt = s.runtime
    try:
        rt.start()
        time.sleep(0.3)
        for k in range(50):
            rt.estop(f"e-stop {k}")
            deadline = time.monotonic() + 5.0
            while rt.fault is None and time.monotonic() < deadline:
                time.sleep(0.002)
            assert rt.fault == f"e-stop {k}", rt.trips[-3:]
            rt.reset()
            deadline = time.monotonic() + 5.0
            while rt.fault is not None and time.monotonic() < deadline:
                time.sleep(0.002)
            time.sleep(0.03)
            assert rt.fault is None, rt.trips[-1]
        reasons = [r for _, r in rt.trips]
        assert reasons == [f"e-stop {k}" for k in range(50)]
    finally:
        s.close()


def test_a_trip_from_another_thread_finishes_before_a_reset_resumes() -> None:
    # The watchdog thread latched an e-stop, and was descheduled before it held the robot;
    # the loop's reset then cleared the latch and re-enabled the robot, the late hold
    # faulted it again, and the next tick tripped on "robot fault: e-stop 0" (a loaded
    # machine, test_fifty_resets_in_real_time_beside_two_busy_processes).
    import threading

    from cathsense.runtime.safety import SafetyMonitor

    events: list[str] = []

    def safe(reason: str | None) -> None:
        time.sleep(0.2)  # descheduled between the latch and the hold
        events.append(f"hold {reason}")

    mon = SafetyMonitor(SafetyConfig(), realtime=True, safe_outputs=safe)
    th = threading.Thread(target=mon.trip, args=(0.0, "e-stop 0"))
    th.start()
    while mon.fault is None:
        time.sleep(0.001)
    mon.reset_request = True
    cleared = mon.take_requests(0.1, lambda t: events.append("enable"))
    th.join()
    assert cleared
    assert events == ["hold e-stop 0", "enable"]
    assert mon.fault is None
