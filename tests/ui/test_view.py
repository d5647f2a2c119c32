"""The live view: its panels as data, and the page in headless Chromium (plots in seconds,
the glove diagram following a contact, the fault box, controls following the robot)."""

from __future__ import annotations

import contextlib
import math
import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cathsense.render import MOTOR_NAMES
from cathsense.runtime.loop import LoopConfig, SafetyConfig
from cathsense.runtime.system import build_sim_system
from cathsense.ui.glove_svg import PLACES, glove_svg
from cathsense.ui.panels import TorqueHistory, fault_html, torque_plot_series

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
WAIT_S = 90.0  # a loaded 2-core machine: the browser, the loop and the plant share it


def test_glove_diagram_has_every_motor_at_its_own_place() -> None:
    text = glove_svg((0.0, 0.5, 0.0, 1.0, 0.0, 0.0), (0.0, 80.0, 0.0, 200.0, 0.0, 0.0))
    assert text.startswith('<div id="glove-panel">') and "<svg" in text
    for name in MOTOR_NAMES:
        assert f'data-motor="{name}"' in text
    assert 'data-motor="thumb_root" data-amplitude="1.000" data-frequency="200.0"' in text
    assert len({(x, y) for x, y, _ in PLACES.values()}) == 6
    # the index fingertip is the highest point, the thenar eminence the lowest (SVG y down)
    ys = {k: v[1] for k, v in PLACES.items()}
    assert min(ys, key=ys.__getitem__) == "index_fingertip"
    assert max(ys, key=ys.__getitem__) == "thenar_eminence"
    off = glove_svg((math.nan,) * 6, (0.0,) * 6)
    assert off.count('data-amplitude="0.000"') == 6
    with pytest.raises(ValueError, match="6 amplitudes"):
        glove_svg((0.0,) * 5, (0.0,) * 5)


def test_torque_history_keeps_the_newest_in_order_per_unit() -> None:
    h = TorqueHistory(3, length=4)
    for k in range(6):
        unit = 3 if k % 2 else 0
        h.add(10.0 + k, unit, [0.0, -2e-3 * k, 0.0], [0.0, -3e-3 * k, 0.0])
    h.add(15.0, 3, [1.0, 1.0, 1.0], [1.0, 1.0, 1.0])  # the same snapshot again: ignored
    cols = h.plot_data(t0=10.0)
    assert len(cols) == len(torque_plot_series(3)) == 1 + 2 * 3 + 6
    np.testing.assert_array_equal(cols[0], [2.0, 3.0, 4.0, 5.0])  # seconds since t0
    est_u3, rend_u3 = cols[5], cols[6]
    np.testing.assert_allclose(est_u3, [0.0, 6.0, 0.0, 10.0])  # N·mm, only in contact
    np.testing.assert_allclose(rend_u3, [0.0, 9.0, 0.0, 15.0])
    assert not cols[1].any() and not cols[3].any()  # units 1, 2 never in contact
    np.testing.assert_allclose(cols[8], [0.0, -6.0, 0.0, -10.0])  # Ny estimated


def test_fault_box_says_what_tripped_when_and_what_resets_it() -> None:
    ok = fault_html(None, [], 0.0, None, None)
    assert 'data-state="ok"' in ok
    box = fault_html("robot fault: x", [(12.5, "robot fault: x")], 2.0, time.monotonic(), 1.0)
    assert 'data-state="fault"' in box and "robot fault: x" in box
    assert "t = 10.50 s" in box and "Reset" in box
    assert "E-STOP pressed" in box  # pressed while another fault is latched
    after = fault_html(None, [(12.5, "robot fault: x")], 2.0, None, None)
    assert "last trip" in after


def test_the_status_says_when_the_plant_failed_to_solve() -> None:
    from types import SimpleNamespace

    from cathsense.ui.panels import plant_status_line

    assert plant_status_line(None) == ""
    assert plant_status_line(SimpleNamespace(failures=0, last_error=None)) == ""
    line = plant_status_line(SimpleNamespace(failures=3, last_error="did not converge"))
    assert "3 failed solves" in line and "did not converge" in line


def test_a_move_after_a_reset_goes_through_the_clutch_anchor() -> None:
    from cathsense.ui.view import _uv, master_for_target

    # the loop: robot_uv = r0 + scale · (master_uv − m0), anchored at the reset
    rng = np.random.default_rng(5)
    for _ in range(50):
        scale = float(rng.uniform(0.3, 2.0))
        m0, r0 = rng.uniform(0.1, 1.0, 2), rng.uniform(0.1, 1.0, 2)
        target = (float(rng.uniform(-3, 3)), float(rng.uniform(0.05, 1.2)))
        master = master_for_target(target, r0 - scale * m0, scale)
        assert master[1] >= 0
        np.testing.assert_allclose(r0 + scale * (_uv(master) - m0), _uv(target), atol=1e-12)


def _wait(
    cond: Callable[[], Any],
    what: str,
    timeout_s: float = WAIT_S,
    state: Callable[[], str] | None = None,
) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    where = f"; {state()}" if state is not None else ""
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}{where}")


def _state(s: Any) -> str:
    """What the loop is doing, for a failure message."""
    snap = s.runtime.snapshot()
    plant = s.backend.plant
    view = plant.view() if hasattr(plant, "view") else None
    truth = (
        "?"
        if view is None
        else f"{view.contact_units.tolist()} |F| {np.linalg.norm(view.contact_forces_N):.3f} N"
    )
    return (
        f"tick {snap.tick}, contact unit {snap.estimate.contact_unit}, "
        f"chi2 {np.round(snap.estimate.chi2, 1).tolist()}, "
        f"q3 {np.degrees(snap.q_measured[-1]).round(1).tolist()} "
        f"(target {np.degrees(snap.q_target[-1]).round(1).tolist()}), plant contacts {truth}, "
        f"plant answers {getattr(plant, 'answers', '?')} "
        f"failures {getattr(plant, 'failures', '?')}, "
        f"glove {tuple(round(a, 3) for a in snap.glove.amplitude)}, fault {snap.fault!r}, "
        f"trips {list(getattr(s.runtime, 'trips', []))}"
    )


def _artifact_dir(tmp_path: Path) -> Path:
    d = Path(os.environ.get("CATHSENSE_TEST_ARTIFACTS", str(tmp_path)))
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} not installed (apt-get install chromium)"
)
def test_browser_view_plots_in_seconds_and_the_glove_follows_a_contact(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    from cathsense.ui.view import LiveView

    # the browser and the view share this machine and this process's GIL: a generous
    # watchdog, and every wait on the page a long one
    cfg = LoopConfig(safety=SafetyConfig(watchdog_s=3.0))
    s = build_sim_system(scene="disengage", master="web", config=cfg, realtime=True)
    view = LiveView(s, host="127.0.0.1", port=0)
    s.runtime.start()
    web = s.web_state
    assert web is not None
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                page = browser.new_page(viewport={"width": 1500, "height": 1500})
                page.set_default_timeout(WAIT_S * 1e3)
                page.goto(view.url)
                page.wait_for_selector("#glove-panel")
                assert page.locator("circle.glove-motor").count() == 6
                assert page.locator("canvas").count() >= 1  # the 3D scene

                def amplitudes() -> list[float]:
                    # the six motors' attributes in one round trip to the page (a busy
                    # browser answers each call late: six calls made each poll slow)
                    values = page.eval_on_selector_all(
                        "circle.glove-motor",
                        "els => els.map(e => e.getAttribute('data-amplitude'))",
                    )
                    assert len(values) == 6, values
                    return [float(v or 0) for v in values]

                # back unit 3 off the tissue: no contact, the glove goes quiet
                away = (math.radians(225.0), math.radians(45.0))

                def released() -> bool:
                    # set again while waiting: the page's first connection may send the
                    # sliders' values once
                    web.set_joint_target(2, *away)
                    return s.runtime.snapshot().estimate.contact_unit == 0 or bool(s.runtime.fault)

                _wait(released, "release", state=lambda: _state(s))
                assert s.runtime.fault is None, s.runtime.fault
                _wait(
                    lambda: max(amplitudes()) == 0.0,
                    "the glove diagram all off",
                    state=lambda: (
                        f"page {amplitudes()}, loop glove "
                        f"{list(s.runtime.snapshot().glove.amplitude)}, view error "
                        f"{view.last_error!r}"
                    ),
                )
                # and press it in again: a contact is made, the diagram lights up
                web.set_joint_target(2, math.radians(90.0), math.radians(30.0))
                _wait(
                    lambda: s.runtime.snapshot().estimate.contact_unit == 3 or s.runtime.fault,
                    "contact",
                    state=lambda: _state(s),
                )
                assert s.runtime.fault is None, s.runtime.fault
                # the loop's own glove output first (a fault or a released contact shows here)
                _wait(
                    lambda: max(s.runtime.snapshot().glove.amplitude) > 0 or s.runtime.fault,
                    "the loop's glove on",
                    state=lambda: _state(s),
                )
                assert s.runtime.fault is None, s.runtime.fault
                lit = _wait(
                    lambda: max(amplitudes()) > 0 and amplitudes(),
                    "a motor on",
                    state=lambda: f"{_state(s)}; page {amplitudes()}; view {view.last_error!r}",
                )
                on = {MOTOR_NAMES[c] for c in range(6) if lit[c] > 0}
                assert on, lit

                # the torque plot: x in seconds (uPlot's default would print dates)
                plot = page.locator(".uplot", has_text="Contact torque")
                plot.wait_for()
                time.sleep(1.0)  # a few more samples
                box = plot.locator(".u-over").bounding_box()
                assert box is not None
                page.mouse.move(box["x"] + 0.8 * box["width"], box["y"] + 0.5 * box["height"])
                x_text = _wait(
                    lambda: (
                        re.sub(
                            r"^t \(s\)\s*:?\s*",
                            "",
                            plot.locator(".u-legend .u-series").first.inner_text().strip(),
                        ).strip()
                        not in ("", "--")
                        and plot.locator(".u-legend .u-series").first.inner_text()
                    ),
                    "a cursor value on the torque plot",
                )
                value = re.sub(r"^t \(s\)\s*:?\s*", "", x_text.strip()).strip()
                assert re.fullmatch(r"-?\d+(\.\d+)?", value), x_text  # not "12/31/69 …"
                assert 0.0 <= float(value) < 3600.0
                est_u3 = plot.locator(".u-legend .u-series", has_text="|N| est. u3")
                assert est_u3.count() == 1
                # the test's artifact (issue 18): a screenshot of the view in contact
                shots = _artifact_dir(tmp_path)
                page.mouse.move(5, 5)
                # the "software WebGL" notice of a GPU-less browser would cover the scene
                notice = page.get_by_role("alert").get_by_role("button")
                if notice.count():
                    with contextlib.suppress(Exception):  # cosmetic: may be animating away
                        notice.first.click(timeout=5000, force=True)
                    time.sleep(0.5)
                page.screenshot(path=str(shots / "view.png"))
                assert (shots / "view.png").stat().st_size > 0

                # a button moves the robot
                beta0 = s.runtime.snapshot().q_measured[2, 1]
                page.get_by_role("button", name="beta +5 deg").click()
                _wait(
                    lambda: (
                        s.runtime.snapshot().q_measured[2, 1] - beta0 > math.radians(3.0)
                        or s.runtime.fault
                    ),
                    "the robot to follow the button",
                )
                assert s.runtime.fault is None, s.runtime.fault

                # e-stop: the fault box says what tripped; reset: the sliders follow the robot
                page.get_by_role("button", name="E-STOP").click()
                page.locator('#fault-panel[data-state="fault"]').wait_for()
                assert "e-stop" in page.locator("#fault-panel").inner_text()
                page.get_by_role("button", name="Reset").click()
                _wait(
                    lambda: s.runtime.fault is None or len(s.runtime.trips) > 1,
                    "the reset (or a new trip)",
                )
                if s.runtime.fault is not None:
                    # the loop tripped again at once (seen: the tension limit right after a
                    # reset, a runtime matter): the box must name the new trip
                    why = s.runtime.fault
                    _wait(
                        lambda: why in page.locator("#fault-panel").inner_text(),
                        "the new trip in the fault box",
                    )
                else:
                    try:
                        page.locator('#fault-panel[data-state="ok"]').wait_for()
                    except Exception as exc:  # what the view thread last failed on
                        sn = s.runtime.snapshot()
                        raise AssertionError(
                            f"fault box after reset: view error {view.last_error!r}, "
                            f"snapshot fault {sn.fault!r} at tick {sn.tick}, loop ticks "
                            f"{s.runtime.stats.ticks}, view thread alive "
                            f"{view._thread.is_alive()}"
                        ) from exc

                def at_target() -> bool:
                    q = s.runtime.snapshot().q_target[2]
                    return (
                        abs(view._alpha.value - math.degrees(q[0])) < 1e-6
                        and abs(view._beta.value - math.degrees(q[1])) < 1e-6
                    )

                if s.runtime.fault is None:
                    _wait(
                        lambda: at_target() or s.runtime.fault, "the sliders at the robot's target"
                    )
                    assert s.runtime.fault is not None or at_target()
            finally:
                browser.close()
    finally:
        view.close()
        s.close()


def test_a_failing_scene_update_does_not_freeze_the_glove_diagram(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dataclasses import replace

    from cathsense.render import GloveCommand
    from cathsense.ui.view import LiveView

    s = build_sim_system(scene="disengage", master="web", realtime=False)
    view = LiveView(s, host="127.0.0.1", port=0)
    try:
        view._stop.set()  # this test drives update() itself
        view._thread.join(timeout=5.0)
        lit = GloveCommand((0.0, 150.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0, 0.0, 0.0))
        snap = replace(s.runtime.snapshot(), glove=lit)
        monkeypatch.setattr(s.runtime, "snapshot", lambda: snap)

        def broken(_: Any) -> None:
            raise RuntimeError("the scene failed")

        monkeypatch.setattr(view, "_update_scene", broken)
        with pytest.raises(RuntimeError, match="the scene failed"):
            view.update()
        assert isinstance(view.last_error, RuntimeError)
        assert view._glove is not None
        assert 'data-amplitude="0.500"' in view._glove.content
    finally:
        view.close()
        s.close()


@pytest.mark.parametrize("part", ["sync_controls", "_update_feedback_panels"])
def test_failing_controls_or_plots_do_not_freeze_the_fault_box(
    monkeypatch: pytest.MonkeyPatch, part: str
) -> None:
    """After a reset the fault box says "ok" even where the controls' sync or the feedback
    panels fail on every update (the browser test once waited 90 s on a fault box still
    red after a reset)."""
    from dataclasses import replace

    from cathsense.ui.view import LiveView

    s = build_sim_system(scene="disengage", master="web", realtime=False)
    view = LiveView(s, host="127.0.0.1", port=0)
    try:
        view._stop.set()  # this test drives update() itself
        view._thread.join(timeout=5.0)
        snap = s.runtime.snapshot()
        tripped = replace(snap, fault="e-stop")
        monkeypatch.setattr(s.runtime, "snapshot", lambda: tripped)
        view.update()
        assert 'data-state="fault"' in view._fault.content

        def broken(*_: Any, **__: Any) -> None:
            raise RuntimeError(f"{part} failed")

        monkeypatch.setattr(view, part, broken)
        monkeypatch.setattr(s.runtime, "snapshot", lambda: snap)  # the reset
        with pytest.raises(RuntimeError, match=f"{part} failed"):
            view.update()
        assert 'data-state="ok"' in view._fault.content
        assert "running" in view._status.content
    finally:
        view.close()
        s.close()
