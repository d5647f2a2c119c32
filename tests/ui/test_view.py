"""The live view in headless Chromium: page, scene, glove panel, a control moves the robot."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from cathsense.render import MOTOR_NAMES
from cathsense.runtime.loop import LoopConfig, SafetyConfig
from cathsense.runtime.system import build_sim_system
from cathsense.ui.view import glove_html

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def test_glove_panel_shows_every_motor() -> None:
    text = glove_html((0.0, 0.5, 0.0, 1.0, 0.0, 0.0), (0.0, 80.0, 0.0, 200.0, 0.0, 0.0))
    for name in MOTOR_NAMES:
        assert f'data-motor="{name}"' in text
    assert 'data-motor="thumb_root" data-amplitude="1.000"' in text


@pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} not installed (apt-get install chromium)"
)
def test_browser_view_loads_and_a_control_moves_the_robot() -> None:
    from playwright.sync_api import sync_playwright

    from cathsense.ui.view import LiveView

    # the browser and the view share this process and its GIL: a generous watchdog
    cfg = LoopConfig(safety=SafetyConfig(watchdog_s=2.0))
    s = build_sim_system(scene="disengage", master="web", config=cfg, realtime=True)
    view = LiveView(s, host="127.0.0.1", port=0)
    s.runtime.start()
    try:
        assert view.url.startswith("http://127.0.0.1:")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                page = browser.new_page()
                page.goto(view.url)
                page.wait_for_selector("#glove-panel", timeout=30000)
                assert page.locator(".glove-motor").count() == 6
                assert page.locator("canvas").count() >= 1  # the 3D scene
                page.get_by_text("ΔM per unit").wait_for(timeout=10000)
                beta0 = s.runtime.snapshot().q_measured[2, 1]
                page.get_by_role("button", name="beta +5 deg").click()
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    if s.runtime.snapshot().q_measured[2, 1] - beta0 > np.radians(3.0):
                        break
                    time.sleep(0.05)
                assert s.runtime.fault is None, s.runtime.fault
                assert s.runtime.snapshot().q_measured[2, 1] - beta0 > np.radians(3.0)
            finally:
                browser.close()
    finally:
        view.close()
        s.close()
