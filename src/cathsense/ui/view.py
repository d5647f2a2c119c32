"""Live browser view of the running system (viser).

Shows the backbone and disks, the scene's obstacles, one contact-torque arrow per unit
(coloured by unit, drawn at o_(c−1), length ∝ |N|), the glove with its six motors' live
intensity, live plots of every unit's |ΔM|, and the device and loop status. Controls
write into the ``web`` master's state: unit selector, α/β sliders and ±5° buttons for
the selected unit, mode, clutch, e-stop and reset, and a transform gizmo for the tip
target in task mode. Binds to 127.0.0.1 unless ``host`` says otherwise.

For user-study trials (``cathsense study run --operator master``): ``banner`` shows a
trial banner, ``on_end`` adds the subject's "End" button, and ``show_feedback=False``
hides everything that would show the contact (torque arrows, glove panel, ΔM plot,
contact status), so the condition's channel is the subject's only feedback.

    view = LiveView(system, host="127.0.0.1", port=8080)   # system: runtime.system.SimSystem
    print(view.url); ...; view.close()
"""

from __future__ import annotations

import html
import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from cathsense.kinematics import backbone_points, forward
from cathsense.render import MOTOR_NAMES
from cathsense.sim.loads import CylinderWall, Plane, Sphere

SCALE = 10.0  # scene units per metre: the robot is ~1 unit long, a comfortable camera scale
UNIT_COLOURS = [(230, 80, 60), (60, 160, 230), (90, 200, 90), (220, 180, 40), (180, 90, 220)]
_LABELS = {
    "palm_centre": "palm centre (+x)",
    "index_fingertip": "index fingertip (−x)",
    "little_finger_root": "little-finger root (+y)",
    "thumb_root": "thumb root (−y)",
    "middle_finger_root": "middle-finger root (+z)",
    "thenar_eminence": "thenar eminence (−z)",
}


def _colour(unit: int) -> tuple[int, int, int]:
    return UNIT_COLOURS[(unit - 1) % len(UNIT_COLOURS)]


def glove_html(amplitudes: tuple[float, ...], frequencies: tuple[float, ...]) -> str:
    """The glove panel: one cell per motor, its background brightness = amplitude."""
    cells = []
    for name, a, f in zip(MOTOR_NAMES, amplitudes, frequencies, strict=True):
        g = int(255 - 200 * a)
        cells.append(
            f'<div class="glove-motor" data-motor="{name}" data-amplitude="{a:.3f}" '
            f'style="margin:2px;padding:4px;border-radius:4px;font-size:12px;'
            f'background:rgb(255,{g},{g})">{html.escape(_LABELS[name])}: '
            f"{a:.2f} @ {f:.0f} Hz</div>"
        )
    return '<div id="glove-panel"><b>Glove</b>' + "".join(cells) + "</div>"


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
        self._period = 1.0 / rate_Hz
        self.show_feedback = show_feedback
        self._banner_text = banner
        self._on_end = on_end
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
        for k, ob in enumerate(self.system.scene.obstacles):
            s = ob.shape
            name = f"/obstacles/{k}"
            if isinstance(s, Sphere):
                sc.add_icosphere(
                    name,
                    radius=float(s.radius) * SCALE,
                    color=(240, 150, 150),
                    position=tuple(np.asarray(s.centre) * SCALE),
                    opacity=0.6,
                )
            elif isinstance(s, Plane):
                n = np.asarray(s.normal, float)
                sc.add_box(
                    name,
                    color=(240, 150, 150),
                    dimensions=(1.0, 1.0, 0.002),
                    wxyz=_wxyz_z_to(n),
                    position=tuple(np.asarray(s.point) * SCALE),
                    opacity=0.5,
                )
            elif isinstance(s, CylinderWall):
                sc.add_cylinder(
                    name,
                    radius=float(s.radius) * SCALE,
                    height=3.0,
                    color=(240, 150, 150),
                    wxyz=_wxyz_z_to(np.asarray(s.axis)),
                    position=tuple(np.asarray(s.point) * SCALE),
                    opacity=0.25,
                )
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
        self._status = gui.add_markdown("status")
        self._glove = self._plot = None
        if self.show_feedback:
            self._glove = gui.add_html(glove_html((0.0,) * 6, (0.0,) * 6))
            self._plot = self._make_plot()
        self._syncing = False

        def push(_: Any = None) -> None:
            if self._syncing or self.state is None:
                return
            u = int(self._unit.value) - 1
            self.state.set_joint_target(
                u, math.radians(self._alpha.value), math.radians(self._beta.value)
            )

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
            u = int(self._unit.value) - 1
            qt = self.runtime.snapshot().q_target[u]
            self._syncing = True
            try:
                self._beta.max = math.degrees(float(self.robot.beta_max[u]))
                self._alpha.value = math.degrees(qt[0])  # type: ignore[misc]
                self._beta.value = math.degrees(qt[1])  # type: ignore[misc]
            finally:
                self._syncing = False
            if self.state is not None:
                self.state.set_joint_target(u, float(qt[0]), float(qt[1]))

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
            if self.state is not None:
                self.state.press_estop()
            self.runtime.estop("e-stop (browser)")

        @self._reset.on_click
        def _(_: Any) -> None:
            if self.state is not None:
                self.state.release_estop()
            self.runtime.reset()

    def _make_plot(self) -> Any:
        from viser import uplot

        n = self.robot.n_units
        series = [uplot.Series(label="t (s)")] + [
            uplot.Series(label=f"|dM| unit {i} (N·mm)", stroke="rgb({},{},{})".format(*_colour(i)))
            for i in range(1, n + 1)
        ]
        data = tuple(np.zeros(2) for _ in range(n + 1))
        return self.server.gui.add_uplot(data, tuple(series), title="ΔM per unit", aspect=1.6)

    # -- update loop -----------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self._period):
            try:
                self.update()
            except Exception:
                continue

    def update(self) -> None:
        """Push the latest state to every client (the view thread calls this)."""
        snap = self.runtime.snapshot()
        sc = self.server.scene
        view = getattr(self.system.backend.plant, "view", None)
        pv = view() if view is not None else None
        pts = pv.backbone_m if pv is not None else backbone_points(self.robot, snap.q_measured, 12)
        seg = np.stack([pts[:-1], pts[1:]], axis=1) * SCALE
        sc.add_line_segments("/robot/backbone", seg, colors=(40, 40, 40), thickness=0.01)
        q = pv.q if pv is not None else snap.q_measured
        frames = forward(self.robot, q)
        disks = frames[1:, :3, 3] * SCALE
        cols = np.array([_colour(i) for i in range(1, self.robot.n_units + 1)], dtype=np.uint8)
        sc.add_point_cloud("/robot/disks", disks, colors=cols, point_size=0.05)
        est = snap.estimate
        if self.show_feedback:
            self._update_feedback(snap, frames)
        loop = self.runtime.stats
        late = loop.late / loop.ticks if loop.ticks else 0.0
        status = "**FAULT: " + html.escape(snap.fault) + "**" if snap.fault else "running"
        contact = (
            f"  \ncontact: {('unit ' + str(est.contact_unit)) if est.contact_unit else 'none'}, "
            f"|N| {np.linalg.norm(est.torque_base) * 1e3:.1f} N·mm"
            if self.show_feedback
            else ""
        )
        self._status.content = (
            f"**Status:** {status}  \n"
            f"robot {'held' if snap.held else 'following'}, master "
            f"{type(self.system.master).__name__}, glove {self.system.glove.interface}  \n"
            f"loop {self.runtime.config.rate_Hz:.0f} Hz, ticks {loop.ticks}, late "
            f"{100 * late:.2f} %, compute median "
            f"{loop.compute.quantile(0.5) * 1e3:.3f} ms" + contact
        )

    def set_banner(self, text: str) -> None:
        """Replace the trial banner (only if the view was made with one)."""
        if self._banner is not None:
            self._banner.content = text

    def _update_feedback(self, snap: Any, frames: np.ndarray) -> None:
        """Torque arrows, glove panel and ΔM plot (hidden with ``show_feedback=False``)."""
        sc = self.server.scene
        est = snap.estimate
        for i in range(1, self.robot.n_units + 1):
            name = f"/torque/unit{i}"
            if est.contact_unit == i:
                o = frames[i - 1, :3, 3] * SCALE
                tip = o + np.asarray(est.torque_base) * 1e3 * 0.02  # 0.02 units per N·mm
                sc.add_arrows(
                    name,
                    np.stack([o, tip])[None],
                    colors=_colour(i),
                    shaft_radius=0.005,
                    head_radius=0.012,
                    head_length=0.03,
                )
            else:
                sc.add_arrows(name, np.zeros((1, 2, 3)), colors=_colour(i), visible=False)
        g = snap.glove
        assert self._glove is not None and self._plot is not None
        self._glove.content = glove_html(g.amplitude, g.frequency_Hz)
        t, dM = self.runtime.dM_history()
        if len(t) >= 2:
            mag = np.hypot(dM[..., 0], dM[..., 1]) * 1e3
            self._plot.data = (t - t[-1], *[mag[:, i] for i in range(self.robot.n_units)])

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()


def _wxyz_z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) rotating +z onto ``direction``."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -1 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, d)
    w = math.sqrt((1 + c) / 2)
    xyz = axis / (2 * w)
    return (w, float(xyz[0]), float(xyz[1]), float(xyz[2]))


__all__ = ["SCALE", "LiveView", "glove_html"]
