"""Live browser view of the running system (viser).

Shows the backbone (each unit in its colour; the contacted unit thick and red) with a
frame at the tip, the disks and the scene's obstacles; for a contact the torque arrow at
o_(c−1) (4 mm per N·mm, at least 20 mm) labelled with its value, and the sim plant's
contact points and forces (red); the glove as a hand diagram with the six motors at their
places (:mod:`cathsense.ui.glove_svg`); a plot of the contact torque over time (seconds
since the view opened: |N| per unit, estimated solid and rendered dashed, and the
components of both) and one of every unit's |ΔM|; the fault state (what tripped, when,
what resets it) and the loop status. Controls write into the ``web`` master's state:
unit selector, α/β sliders and ±5° buttons for the selected unit, mode, clutch, e-stop
and reset, and a transform gizmo for the tip target in task mode. When a fault clears,
the sliders are set from the robot's target (the loop holds where the robot is).
Binds to 127.0.0.1 unless ``host`` says otherwise.

For user-study trials (``cathsense study run --operator master``): ``banner`` shows a
trial banner, ``on_end`` adds the subject's "End" button, and ``show_feedback=False``
hides everything that would show the contact (torque arrows, glove, plots, contact
status), so the condition's channel is the subject's only feedback.

The 3-D scene's drawing is :mod:`cathsense.ui.scene3d`; the panels' content
:mod:`cathsense.ui.panels` and :mod:`cathsense.ui.glove_svg`.

    view = LiveView(system, host="127.0.0.1", port=8080)   # system: runtime.system.SimSystem
    print(view.url); ...; view.close()
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from cathsense.kinematics import backbone_points, forward
from cathsense.ui.glove_svg import glove_svg
from cathsense.ui.panels import (
    SECONDS_AXIS,
    TorqueHistory,
    fault_html,
    plant_status_line,
    torque_plot_series,
)
from cathsense.ui.scene3d import (
    SAMPLES_PER_UNIT,
    SCALE,
    add_obstacles,
    colour,
    draw_contact,
    draw_robot,
)


def glove_html(amplitudes: tuple[float, ...], frequencies: tuple[float, ...]) -> str:
    """The glove panel (the hand diagram of :func:`cathsense.ui.glove_svg.glove_svg`)."""
    return glove_svg(amplitudes, frequencies)


class LiveView:
    """The viser server over a :class:`cathsense.runtime.system.SimSystem`."""

    def __init__(
        self,
        system: Any,
        host: str = "127.0.0.1",
        port: int = 8080,
        rate_Hz: float = 20.0,
        *,
        show_feedback: bool = True,
        banner: str | None = None,
        on_end: Callable[[], None] | None = None,
    ) -> None:
        try:
            import viser
        except ImportError:
            raise ImportError("the live view needs viser: pip install cathsense[view]") from None
        self.system = system
        self.runtime = system.runtime
        self.robot = system.robot
        self.state = system.web_state
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.host, self.port = host, self.server.get_port()
        self._stop = threading.Event()
        self.last_error: Exception | None = None
        self._period = 1.0 / rate_Hz
        self.show_feedback = show_feedback
        self._banner_text = banner
        self._on_end = on_end
        first = self.runtime.snapshot()
        # the plots' x: seconds since the first tick the view saw (set in update())
        self.t0 = float(first.t_s)
        self._t0_set = False
        self.history = TorqueHistory(self.robot.n_units)
        self._last_fault: str | None = first.fault
        self._follow = False  # sliders follow the robot's target (after a reset)
        self._offset_uv: np.ndarray | None = None  # robot uv − scale·master uv after a reset
        self._estop_pressed_at: float | None = None
        self._build_scene()
        self._build_gui()
        self._thread = threading.Thread(target=self._run, name="cathsense-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    # -- scene -----------------------------------------------------------------------------
    def _build_scene(self) -> None:
        sc = self.server.scene
        sc.add_grid("/ground", width=4.0, height=4.0, cell_size=0.1, plane="xy")
        # the camera close enough that a short tip unit's bend shows
        mid = forward(self.robot, self.runtime.snapshot().q_measured)[:, :3, 3].mean(axis=0)
        look = mid * SCALE
        reach = float(np.sum(self.robot.lengths)) * SCALE
        self.server.initial_camera.look_at = tuple(look)
        self.server.initial_camera.position = tuple(look + reach * np.array([1.1, -1.1, 0.6]))
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        add_obstacles(sc, self.system.scene.obstacles)
        self._tip_gizmo = sc.add_transform_controls("/tip_target", scale=0.2, visible=False)

        @self._tip_gizmo.on_update
        def _(_: Any) -> None:
            if self.state is not None:
                self.state.set_tip_target(np.asarray(self._tip_gizmo.position) / SCALE)

    # -- GUI -------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        n = self.robot.n_units
        snap = self.runtime.snapshot()
        self._banner = gui.add_markdown(self._banner_text) if self._banner_text else None
        self._end_button = None
        if self._on_end is not None:
            self._end_button = gui.add_button("End (no feedback felt)", color="green")
            on_end = self._on_end

            @self._end_button.on_click
            def _(_: Any) -> None:
                on_end()

        sel = self.state.snapshot(0.0).selected_unit if self.state is not None else n - 1
        self._unit = gui.add_dropdown(
            "Unit", tuple(str(i) for i in range(1, n + 1)), initial_value=str(sel + 1)
        )
        self._mode = gui.add_dropdown("Mode", ("joint", "task"), initial_value="joint")
        q = snap.q_target[sel]
        bmax = math.degrees(float(self.robot.beta_max[sel]))
        self._alpha = gui.add_slider("alpha (deg)", -180.0, 180.0, 1.0, math.degrees(q[0]))
        self._beta = gui.add_slider("beta (deg)", 0.0, bmax, 0.5, math.degrees(q[1]))
        self._minus = gui.add_button("beta -5 deg")
        self._plus = gui.add_button("beta +5 deg")
        self._clutch = gui.add_checkbox("Clutch engaged", True)
        self._estop = gui.add_button("E-STOP", color="red")
        self._reset = gui.add_button("Reset")
        self._fault = gui.add_html(fault_html(None, [], self.t0, None, None))
        self._status = gui.add_markdown("status")
        self._glove = self._plot = self._torque_plot = None
        if self.show_feedback:
            self._glove = gui.add_html(glove_html((0.0,) * 6, (0.0,) * 6))
            self._torque_plot = self._make_torque_plot()
            self._plot = self._make_plot()
        self._syncing = False

        def push(_: Any = None) -> None:
            if self._syncing or self.state is None:
                return
            u = int(self._unit.value) - 1
            want = (math.radians(self._alpha.value), math.radians(self._beta.value))
            scale = float(self.runtime.config.safety.motion_scale)
            if self._follow:  # the first move after a reset: where the anchor maps from
                self._follow = False
                jt = self.state.snapshot(0.0).joint_target
                if jt is not None:
                    q = self.runtime.snapshot().q_target[u]
                    self._offset_uv = _uv(q) - scale * _uv(jt)
            if self._offset_uv is not None:
                want = master_for_target(want, self._offset_uv, scale)
            with contextlib.suppress(ValueError):  # beyond the master's range: no move
                self.state.set_joint_target(u, *want)

        self._alpha.on_update(push)
        self._beta.on_update(push)

        @self._minus.on_click
        def _(_: Any) -> None:
            self._beta.value = max(0.0, self._beta.value - 5.0)  # type: ignore[misc]
            push()

        @self._plus.on_click
        def _(_: Any) -> None:
            self._beta.value = min(self._beta.max, self._beta.value + 5.0)  # type: ignore[misc]
            push()

        @self._unit.on_update
        def _(_: Any) -> None:
            self.sync_controls(self.runtime.snapshot().q_target)

        @self._mode.on_update
        def _(_: Any) -> None:
            if self.state is None:
                return
            if self._mode.value == "task":
                tip = forward(self.robot, self.runtime.snapshot().q_target)[-1, :3, 3]
                self._tip_gizmo.position = tuple(tip * SCALE)
                self.state.set_tip_target(tip)
            self._tip_gizmo.visible = self._mode.value == "task"
            self.state.set_mode(self._mode.value)

        @self._clutch.on_update
        def _(_: Any) -> None:
            if self.state is not None:
                self.state.set_clutch(self._clutch.value)

        @self._estop.on_click
        def _(_: Any) -> None:
            self._estop_pressed_at = time.monotonic()
            if self.state is not None:
                self.state.press_estop()
            self.runtime.estop("e-stop (browser)")

        @self._reset.on_click
        def _(_: Any) -> None:
            self._estop_pressed_at = None
            if self.state is not None:
                self.state.release_estop()
            self.runtime.reset()

    def sync_controls(self, q_target: np.ndarray, to_master: bool = True) -> None:
        """Set the α/β sliders to the selected unit's target (the robot's); with
        ``to_master`` also make it the web master's target (a unit change)."""
        u = int(self._unit.value) - 1
        qt = np.asarray(q_target)[u]
        self._syncing = True
        try:
            self._beta.max = math.degrees(float(self.robot.beta_max[u]))
            self._alpha.value = math.degrees(float(qt[0]))  # type: ignore[misc]
            self._beta.value = math.degrees(float(qt[1]))  # type: ignore[misc]
        finally:
            self._syncing = False
        if to_master and self.state is not None:
            self._offset_uv = None  # the master's target is the robot's again
            self.state.set_joint_target(u, float(qt[0]), float(qt[1]))

    def _make_plot(self) -> Any:
        from viser import uplot

        n = self.robot.n_units
        series = [uplot.Series(label="t (s)")] + [
            uplot.Series(label=f"|dM| unit {i} (N·mm)", stroke="rgb({},{},{})".format(*colour(i)))
            for i in range(1, n + 1)
        ]
        data = tuple(np.zeros(2) for _ in range(n + 1))
        return self.server.gui.add_uplot(
            data,
            tuple(series),
            title="ΔM per unit (N·mm) over t (s)",
            aspect=1.6,
            scales=SECONDS_AXIS,  # type: ignore[arg-type]
            axes=({"label": "t (s)"}, {"label": "|ΔM| (N·mm)"}),
        )

    def _make_torque_plot(self) -> Any:
        series = torque_plot_series(self.robot.n_units)
        data = tuple(np.zeros(2) for _ in series)
        return self.server.gui.add_uplot(
            data,
            series,  # type: ignore[arg-type]
            title="Contact torque (N·mm) over t (s)",
            aspect=1.3,
            scales=SECONDS_AXIS,  # type: ignore[arg-type]
            axes=({"label": "t (s)"}, {"label": "N (N·mm)"}),
        )

    # -- update loop -----------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self._period):
            try:
                self.update()
            except Exception as exc:
                # a client that went away mid-update must not stop the view; the error is
                # kept for a failure report (and the next update starts afresh)
                self.last_error = exc
                continue

    def update(self) -> None:
        """Push the latest state to every client (the view thread calls this).

        The fault box, status and controls, the feedback panels (glove, plots) and the
        3-D scene are updated separately: a failure in one is kept in ``last_error`` and
        never freezes the others (the fault box must tell the loop's state, and the glove
        diagram follow it, whatever the rest does)."""
        snap = self.runtime.snapshot()
        if not self._t0_set and snap.tick > 0:
            self.t0, self._t0_set = float(snap.t_s), True
        error: Exception | None = None
        parts = [self._update_panels, self._update_scene]
        if self.show_feedback:
            parts.insert(1, self._update_feedback_panels)
        for part in parts:
            try:
                part(snap)
            except Exception as exc:
                error = exc
        if error is not None:
            self.last_error = error
            raise error

    def _update_panels(self, snap: Any) -> None:
        """Fault box and status first (whatever fails after them, they tell the truth),
        then the controls."""
        est = snap.estimate
        if snap.fault is None and self._last_fault is not None:
            # after a reset the loop holds where the robot is: the sliders follow the
            # robot's target until the operator moves one; that move is then mapped
            # through the loop's clutch anchor (master_for_target), so the robot moves
            # from where it is. (Re-sending the master's target here instead made the
            # loop's target jump into the tissue: a tension trip.)
            self._follow = True
            self._offset_uv = None
            self._estop_pressed_at = None
        self._last_fault = snap.fault
        self._fault.content = fault_html(
            snap.fault,
            list(getattr(self.runtime, "trips", [])),
            self.t0,
            getattr(self.runtime, "trip_wall_s", None),
            self._estop_pressed_at,
        )
        loop = self.runtime.stats
        late = loop.late / loop.ticks if loop.ticks else 0.0
        contact = (
            f"  \ncontact: {('unit ' + str(est.contact_unit)) if est.contact_unit else 'none'}, "
            f"|N| {np.linalg.norm(est.torque_base) * 1e3:.1f} N·mm"
            if self.show_feedback
            else ""
        )
        self._status.content = (
            f"**Status:** {'FAULT' if snap.fault else 'running'}, "
            f"t = {snap.t_s - self.t0:.1f} s  \n"
            f"robot {'held' if snap.held else 'following'}, master "
            f"{type(self.system.master).__name__}, glove {self.system.glove.interface}  \n"
            f"loop {self.runtime.config.rate_Hz:.0f} Hz, ticks {loop.ticks}, late "
            f"{100 * late:.2f} %, compute median "
            f"{loop.compute.quantile(0.5) * 1e3:.3f} ms" + contact + self._plant_line()
        )
        if self._follow and snap.fault is None:
            self.sync_controls(snap.q_target, to_master=False)

    def _plant_line(self) -> str:
        return plant_status_line(getattr(self.system.backend, "plant", None))

    def _update_scene(self, snap: Any) -> None:
        """The backbone, disks and tip frame, and (with feedback) the contact markers."""
        sc = self.server.scene
        view = getattr(self.system.backend.plant, "view", None)
        pv = view() if view is not None else None
        q = pv.q if pv is not None else snap.q_measured
        pts = (
            pv.backbone_m
            if pv is not None
            else backbone_points(self.robot, snap.q_measured, SAMPLES_PER_UNIT)
        )
        frames, per = draw_robot(sc, self.robot, q, pts)
        if self.show_feedback:
            self._update_feedback_scene(snap, frames, pts, pv, per)

    def set_banner(self, text: str) -> None:
        """Replace the trial banner (only if the view was made with one)."""
        if self._banner is not None:
            self._banner.content = text

    def _rendered(self, snap: Any) -> tuple[int, np.ndarray]:
        """(contact unit, rendered torque (3,) N·m): what the glove renders
        (cathsense.render.policy, computed by the loop's tick); zeros without a contact."""
        c = int(snap.estimate.contact_unit)
        return c, (np.asarray(snap.rendered_torque_Nm, float) if c else np.zeros(3))

    def _update_feedback_panels(self, snap: Any) -> None:
        """The glove diagram and the torque and ΔM plots."""
        c, rendered = self._rendered(snap)
        if snap.tick > 0:
            self.history.add(float(snap.t_s), c, snap.estimate.torque_base, rendered)
        g = snap.glove
        assert self._glove is not None and self._plot is not None
        assert self._torque_plot is not None
        self._glove.content = glove_html(g.amplitude, g.frequency_Hz)
        if self.history.count >= 2:
            self._torque_plot.data = self.history.plot_data(self.t0)
        t, dM = self.runtime.dM_history()
        if len(t) >= 2:
            mag_dM = np.hypot(dM[..., 0], dM[..., 1]) * 1e3
            self._plot.data = (t - self.t0, *[mag_dM[:, i] for i in range(self.robot.n_units)])

    def _update_feedback_scene(
        self, snap: Any, frames: np.ndarray, pts: np.ndarray, pv: Any, per: int
    ) -> None:
        """The torque arrow and its label, the contacted unit, the contact points, forces."""
        c, rendered = self._rendered(snap)
        draw_contact(self.server.scene, c, rendered, frames, pts, pv, per)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()


def _uv(q: Any) -> np.ndarray:
    """(u, v) = β (cos α, sin α) of one unit's (α, β): the loop's joint space."""
    return np.array([q[1] * math.cos(q[0]), q[1] * math.sin(q[0])])


def master_for_target(
    target_q: tuple[float, float], offset_uv: np.ndarray, scale: float
) -> tuple[float, float]:
    """The web master's (α, β) that moves the robot's target to ``target_q`` when the loop
    maps master motion as robot_uv = offset_uv + scale · master_uv (its clutch anchor)."""
    uv = (_uv(target_q) - offset_uv) / scale
    return (math.atan2(float(uv[1]), float(uv[0])), float(math.hypot(uv[0], uv[1])))


__all__ = ["SCALE", "LiveView", "glove_html", "master_for_target"]
