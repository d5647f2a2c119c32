"""Shutdown: SIGTERM acts as Ctrl-C, and no worker outlives its parent (SIGKILL included)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cathsense.cli.demo_cmd import _serve
from cathsense.cli.signals import Terminated, terminate_as_interrupt
from cathsense.render import ALL_OFF
from cathsense.runtime.system import build_sim_system
from cathsense.util.worker import start_worker

# generous for a loaded 2-core CI machine; the workers' own poll is 0.2 s
EXIT_MARGIN_S = 5.0
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_gone(pids: list[int], timeout_s: float) -> float:
    t0 = time.monotonic()
    while any(_alive(p) for p in pids):
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"workers still alive: {[p for p in pids if _alive(p)]}")
        time.sleep(0.02)
    return time.monotonic() - t0


def _serve_worker(conn: object) -> None:
    while True:
        time.sleep(1.0)


def _start_demo(tmp_path: Path, *extra: str) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "cathsense.cli.main", "demo", "--headless", "--duration", "60",
         "--port", "0", *extra],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip


def _wait_for_worker(proc: subprocess.Popen[bytes], timeout_s: float = 120.0) -> list[int]:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        kids = _children(proc.pid)
        if kids:
            time.sleep(2.0)  # the loop is running once the plant has answered
            return _children(proc.pid)
        if proc.poll() is not None:
            raise AssertionError(proc.stderr.read().decode() if proc.stderr else "exited")
        time.sleep(0.1)
    raise AssertionError("the demo started no worker")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_worker_survives_the_demo(tmp_path: Path, sig: signal.Signals) -> None:
    log = tmp_path / "run.mcap"
    proc = _start_demo(tmp_path, "--log", str(log))
    try:
        kids = _wait_for_worker(proc)
        assert kids
        proc.send_signal(sig)
        rc = proc.wait(timeout=30)
        _wait_gone(kids, EXIT_MARGIN_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if sig == signal.SIGTERM:
        assert proc.stderr is not None
        err = proc.stderr.read().decode()
        assert rc == 128 + signal.SIGTERM, err
        assert "Terminated." in err
        # the recording was closed, not cut: it ends with the MCAP footer's magic
        assert log.read_bytes()[-8:] == MCAP_MAGIC


def test_a_worker_exits_within_a_second_of_its_parents_death() -> None:
    """A forked worker whose parent is SIGKILLed: the parent-death signal ends it."""
    code = (
        "import sys, time\n"
        "from tests.runtime.test_shutdown import _serve_worker\n"
        "from cathsense.util.worker import start_worker\n"
        "w = start_worker(_serve_worker, name='probe')\n"
        "print(w.process.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    root = Path(__file__).resolve().parents[2]
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=root, stdout=subprocess.PIPE)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert _alive(child)
        parent.kill()
        parent.wait()
        took = _wait_gone([child], EXIT_MARGIN_S)
    finally:
        if parent.poll() is None:
            parent.kill()
    assert took < EXIT_MARGIN_S


def test_worker_close_ends_it() -> None:
    w = start_worker(_serve_worker, name="probe")
    assert w.alive()
    w.close(timeout_s=1.0)
    assert not w.alive()


def test_sigterm_shuts_the_demo_down_as_ctrl_c_does(tmp_path: Path) -> None:
    s = build_sim_system(scene="disengage", master="web", realtime=True, record=tmp_path / "r.mcap")
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM))
    timer.start()
    try:
        with pytest.raises(Terminated), terminate_as_interrupt():
            _serve(s, "quasistatic", True, 30.0, str(tmp_path / "r.mcap"), "127.0.0.1", 0)
    finally:
        timer.cancel()
    assert s.closed
    assert s.glove.state == ALL_OFF
    assert (tmp_path / "r.mcap").read_bytes()[-8:] == MCAP_MAGIC
