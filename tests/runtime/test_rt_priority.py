"""The loop thread's SCHED_FIFO priority (``LoopConfig.rt_priority``, opt-in): in effect
where the system permits it, restored after the run, and said in the summary; refused
values named; by default the normal scheduler."""

import os
import threading
from typing import Any

import pytest

from cathsense.runtime.config import LoopConfig
from cathsense.runtime.system import build_sim_system
from cathsense.runtime.timing import realtime_thread, restore_scheduler, set_fifo


def _in_thread(fn: Any) -> Any:
    """``fn()``'s result, run in a new thread (the scheduler is set per thread)."""
    out: list[Any] = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join()
    return out[0]


def _permitted() -> bool:
    def probe() -> bool:
        old = set_fifo(1)
        if old is None:
            return False
        restore_scheduler(old)
        return True

    return bool(_in_thread(probe))


@pytest.mark.parametrize("bad", [-1, 100, 2.5])
def test_rt_priority_outside_0_to_99_is_refused_by_name(bad: Any) -> None:
    with pytest.raises(ValueError, match="rt_priority"):
        LoopConfig(rt_priority=bad)


def test_the_thread_runs_under_sched_fifo_and_is_restored() -> None:
    def run() -> tuple[Any, ...]:
        before = os.sched_getscheduler(0)
        with realtime_thread(False, 7) as rt:
            inside = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        return before, rt["rt_priority"], inside, os.sched_getscheduler(0)

    before, said, inside, after = _in_thread(run)
    assert after == before
    if _permitted():
        assert said == 7 and inside == (os.SCHED_FIFO, 7)
    else:
        assert said == 0 and inside[0] == before


def test_not_permitted_runs_on_the_normal_scheduler_and_the_summary_says_so(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    permitted = _permitted()

    def refused(*args: Any) -> None:
        raise PermissionError(1, "Operation not permitted")

    for allow in (True, False):
        if not allow:
            monkeypatch.setattr(os, "sched_setscheduler", refused)
        cfg = LoopConfig(rt_priority=10)
        s = build_sim_system(scene="free", master="web", config=cfg, realtime=True)
        try:
            s.runtime.run_for(0.3)
            loop = s.runtime.summary()["loop"]
        finally:
            s.close()
        assert loop["rt_priority"] == (10 if allow and permitted else 0)
        assert loop["ticks"] > 100


def test_by_default_the_normal_scheduler() -> None:
    s = build_sim_system(scene="free", master="web", realtime=True)
    try:
        s.runtime.run_for(0.2)
        assert s.runtime.summary()["loop"]["rt_priority"] == 0
    finally:
        s.close()
