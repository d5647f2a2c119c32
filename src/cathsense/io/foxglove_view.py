"""Foxglove / Lichtblick channels derived from the recorded stream (in the writer).

The writer feeds every recorded message to :class:`FoxgloveDeriver`; it keeps the latest
motor state, tensions, estimate and glove command and emits, at most at the rates given:

- ``/tf`` (``foxglove.FrameTransforms``): ``world`` → ``disk0`` … ``diskN``, the disk
  frames {0}…{N} of ``forward(robot, q)``, q from the motor angles and tensions
  (``joints_from_motor_angles``), metres;
- ``/scene`` (``foxglove.SceneUpdate``, frame ``world``): the backbone (the contacted
  unit drawn thick and red), the disks, the contact-torque arrow at o_(c−1) (4 mm per
  N·mm, at least 20 mm) with its value as text, the force arrow and a sphere at the
  contact point where the estimate locates it, and the scene's obstacles;
- ``/plot/contact_torque`` and ``/plot/glove`` (JSON, N·mm and per motor; plot paths such
  as ``/plot/contact_torque.estimate_Nmm.norm``).

Nothing here runs in the 1 kHz loop; with ``Recorder(writer="process")`` it runs in the
writer process.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from cathsense.io.mcap_schema import MOTOR_KEYS
from cathsense.kinematics import arc_points, backbone_points, forward, joints_from_motor_angles
from cathsense.robot import Robot

UNIT_RGB = [(230, 80, 60), (60, 160, 230), (90, 200, 90), (220, 180, 40), (180, 90, 220)]
TORQUE_ARROW_M_PER_NMM = 4e-3
MIN_ARROW_M = 20e-3
FORCE_ARROW_M_PER_N = 20e-3


def quat_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix R (3, 3) (Shepperd's method)."""
    m = np.asarray(R, float)
    tr = float(m[0, 0] + m[1, 1] + m[2, 2])
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
    q = [0.0, 0.0, 0.0, 0.0]
    q[0] = (m[k, j] - m[j, k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (m[j, i] + m[i, j]) / s
    q[1 + k] = (m[k, i] + m[i, k]) / s
    return (q[0], q[1], q[2], q[3])


def quat_axis_to(axis: np.ndarray, direction: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the shortest rotation taking unit ``axis`` (3,) onto ``direction``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    d = np.asarray(direction, float)
    nd = float(np.linalg.norm(d))
    if nd == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    d = d / nd
    c = float(a @ d)
    if c < -1 + 1e-12:  # opposite: half a turn about any perpendicular
        p = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(a, [0.0, 1.0, 0.0])
        p = p / np.linalg.norm(p)
        return (0.0, float(p[0]), float(p[1]), float(p[2]))
    w = math.sqrt((1 + c) / 2)
    xyz = np.cross(a, d) / (2 * w)
    return (w, float(xyz[0]), float(xyz[1]), float(xyz[2]))


def unit_rgb(unit: int) -> tuple[int, int, int]:
    """The colour of unit ``unit`` (1-based), shared by the view and the recording."""
    return UNIT_RGB[(unit - 1) % len(UNIT_RGB)]


def rendered_torque(est: Mapping[str, Any]) -> Any:
    """The torque the feedback rendered, from an ``/estimate`` payload (its
    ``rendered_torque_Nm``, the loop's ``render.policy`` value; else as that policy)."""
    if est.get("rendered_torque_Nm") is not None:
        return est["rendered_torque_Nm"]
    if est.get("observable") and est.get("torque_origin_base_Nm") is not None:
        return est["torque_origin_base_Nm"]
    return est.get("torque_base_Nm")


def _vec3(v: Any, scale: float) -> dict[str, float]:
    a = np.zeros(3) if v is None else np.nan_to_num(np.asarray(v, float)) * scale
    return {"x": float(a[0]), "y": float(a[1]), "z": float(a[2]), "norm": float(np.linalg.norm(a))}


def _per_unit(est: Mapping[str, Any]) -> dict[str, Any]:
    """ΔM per unit {x, y, norm} in N·mm and χ² per unit, for Foxglove's plots (the
    ``/estimate`` blocks hold them too, but a plot reads one value per message)."""
    out: dict[str, Any] = {}
    dM = est.get("dM_Nm")
    if dM is not None:
        d = np.nan_to_num(np.asarray(dM, float).reshape(-1, 2)) * 1e3
        out["dM_Nmm"] = [
            {"x": float(x), "y": float(y), "norm": float(math.hypot(x, y))} for x, y in d
        ]
    chi2 = est.get("chi2")
    if chi2 is not None:
        out["chi2"] = [float(v) for v in np.nan_to_num(np.asarray(chi2, float).ravel())]
    return out


class FoxgloveDeriver:
    """Derives the Foxglove channels (module docstring) from recorded messages.

    rates_Hz: the maximum rate per derived topic (``/tf``, ``/scene``,
    ``/plot/contact_torque``; ``/plot/glove`` follows every glove command).
    """

    def __init__(
        self,
        robot: Robot,
        scene: Mapping[str, Any] | None = None,
        rates_Hz: Mapping[str, float] | None = None,
    ) -> None:
        import foxglove.messages as fm

        self.fm = fm
        self.robot = robot
        rates = dict(rates_Hz or {})
        self._period = {
            k: 1.0 / rates[k] for k in ("/tf", "/scene", "/plot/contact_torque") if rates.get(k)
        }
        self._next: dict[str, float] = {}
        self._theta: np.ndarray | None = None
        self._tensions: np.ndarray | None = None
        self._est: Mapping[str, Any] | None = None
        self._obstacles = self._obstacle_entities(scene or {})

    def _due(self, topic: str, t_s: float) -> bool:
        nxt = self._next.get(topic)
        if nxt is not None and t_s < nxt:
            return False
        self._next[topic] = t_s + self._period.get(topic, 0.0)
        return True

    def feed(
        self, topic: str, t_s: float, payload: Mapping[str, Any]
    ) -> list[tuple[str, float, Any]]:
        """Take one recorded message; return the derived ``(topic, t_s, message)`` due now
        (message: a foxglove-sdk object, or a dict for the JSON plot channels)."""
        out: list[tuple[str, float, Any]] = []
        if topic == "/robot/motor_state":
            self._theta = np.asarray(payload["position_rad"], float)
            if self._due("/tf", t_s):
                out += self._geometry(t_s)
        elif topic == "/robot/tensions":
            self._tensions = np.asarray(payload["tensions_N"], float)
        elif topic == "/estimate":
            self._est = payload
            if self._due("/plot/contact_torque", t_s):
                c = int(payload.get("contact_unit") or 0)
                est = payload.get("torque_base_Nm") if c else None
                rend = rendered_torque(payload) if c else None
                out.append(
                    (
                        "/plot/contact_torque",
                        t_s,
                        {
                            "unit": c,
                            "estimate_Nmm": _vec3(est, 1e3),
                            "rendered_Nmm": _vec3(rend, 1e3),
                            **_per_unit(payload),
                        },
                    )
                )
        elif topic == "/glove/command":
            amp, freq = payload["amplitude"], payload["frequency_Hz"]
            out.append(
                (
                    "/plot/glove",
                    t_s,
                    {
                        k: {"amplitude": float(a or 0.0), "frequency_Hz": float(f or 0.0)}
                        for k, a, f in zip(MOTOR_KEYS, amp, freq, strict=True)
                    },
                )
            )
        return out

    # -- geometry -----------------------------------------------------------------------
    def _geometry(self, t_s: float) -> list[tuple[str, float, Any]]:
        fm, robot = self.fm, self.robot
        if self._theta is None or self._theta.shape != (robot.n_units, 3):
            return []
        T = (
            self._tensions
            if self._tensions is not None and self._tensions.shape == self._theta.shape
            else None
        )
        q = joints_from_motor_angles(robot, self._theta, T)
        if not np.all(np.isfinite(q)):
            return []
        frames = forward(robot, q)
        sec = int(t_s // 1)
        stamp = fm.Timestamp(sec=max(sec, 0), nsec=round((t_s - sec) * 1e9) % 1_000_000_000)
        tfs = [
            fm.FrameTransform(
                timestamp=stamp,
                parent_frame_id="world",
                child_frame_id=f"disk{i}",
                translation=fm.Vector3(x=float(F[0, 3]), y=float(F[1, 3]), z=float(F[2, 3])),
                rotation=fm.Quaternion(
                    **dict(zip("wxyz", quat_from_matrix(F[:3, :3]), strict=True))
                ),
            )
            for i, F in enumerate(frames)
        ]
        out: list[tuple[str, float, Any]] = [("/tf", t_s, fm.FrameTransforms(transforms=tfs))]
        if self._due("/scene", t_s):
            out.append(("/scene", t_s, self._scene(stamp, q, frames)))
        return out

    def _colour(self, rgb: tuple[int, int, int], a: float = 1.0) -> Any:
        return self.fm.Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=a)

    def _pose(self, p: np.ndarray, wxyz: tuple[float, float, float, float] = (1, 0, 0, 0)) -> Any:
        fm = self.fm
        return fm.Pose(
            position=fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=fm.Quaternion(**dict(zip("wxyz", map(float, wxyz), strict=True))),
        )

    def _point(self, p: np.ndarray) -> Any:
        return self.fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))

    def _arrow(
        self, origin: np.ndarray, vec: np.ndarray, length: float, rgb: tuple[int, int, int]
    ) -> Any:
        return self.fm.ArrowPrimitive(
            pose=self._pose(origin, quat_axis_to(np.array([1.0, 0.0, 0.0]), vec)),
            shaft_length=0.75 * length,
            shaft_diameter=0.0025,
            head_length=0.25 * length,
            head_diameter=0.006,
            color=self._colour(rgb),
        )

    def _scene(self, stamp: Any, q: np.ndarray, frames: np.ndarray) -> Any:
        fm, robot = self.fm, self.robot
        spu = 12
        pts = backbone_points(robot, q, spu)
        est = self._est or {}
        c = int(est.get("contact_unit") or 0)
        lines = [
            fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip,
                thickness=0.002,
                points=[self._point(p) for p in pts],
                color=self._colour((60, 60, 60)),
            )
        ]
        spheres = [
            fm.SpherePrimitive(
                pose=self._pose(frames[i, :3, 3]),
                size=fm.Vector3(
                    x=robot.units[i - 1].disk_diameter, y=robot.units[i - 1].disk_diameter, z=0.002
                ),
                color=self._colour(unit_rgb(i), 0.9),
            )
            for i in range(1, robot.n_units + 1)
        ]
        arrows, texts = [], []
        if c:
            seg = pts[(c - 1) * spu : c * spu + 1]
            lines.append(
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    thickness=0.005,
                    points=[self._point(p) for p in seg],
                    color=self._colour((220, 30, 30)),
                )
            )
            tq = np.nan_to_num(np.asarray(rendered_torque(est), float))
            mag_Nmm = float(np.linalg.norm(tq)) * 1e3
            o = frames[c - 1, :3, 3]
            if mag_Nmm > 0:
                length = max(MIN_ARROW_M, TORQUE_ARROW_M_PER_NMM * mag_Nmm)
                arrows.append(self._arrow(o, tq, length, unit_rgb(c)))
                tip = o + tq / np.linalg.norm(tq) * length
                texts.append(
                    fm.TextPrimitive(
                        pose=self._pose(tip),
                        billboard=True,
                        font_size=14.0,
                        scale_invariant=True,
                        color=self._colour((20, 20, 20)),
                        text=f"unit {c}: |N| = {mag_Nmm:.1f} N·mm",
                    )
                )
            s, f = est.get("contact_s"), est.get("force_base_N")
            # the estimated point and force only where the estimate determines them
            if s is not None and f is not None and est.get("observable"):
                p = arc_points(robot, q, c - 1, float(s), frames)[0, :3, 3]
                spheres.append(
                    fm.SpherePrimitive(
                        pose=self._pose(p),
                        size=fm.Vector3(x=0.004, y=0.004, z=0.004),
                        color=self._colour((255, 0, 0)),
                    )
                )
                fv = np.nan_to_num(np.asarray(f, float))
                if np.linalg.norm(fv) > 0:
                    arrows.append(
                        self._arrow(
                            p,
                            fv,
                            max(MIN_ARROW_M, FORCE_ARROW_M_PER_N * float(np.linalg.norm(fv))),
                            (200, 0, 0),
                        )
                    )
        robot_entity = fm.SceneEntity(
            timestamp=stamp,
            frame_id="world",
            id="robot",
            lines=lines,
            spheres=spheres,
            arrows=arrows,
            texts=texts,
        )
        return fm.SceneUpdate(entities=[robot_entity, *self._with_stamp(stamp)])

    def _with_stamp(self, stamp: Any) -> list[Any]:
        fm = self.fm
        sph, cubes, cyl = self._obstacles
        if not (sph or cubes or cyl):
            return []
        return [
            fm.SceneEntity(
                timestamp=stamp,
                frame_id="world",
                id="obstacles",
                spheres=sph,
                cubes=cubes,
                cylinders=cyl,
            )
        ]

    def _obstacle_entities(
        self, scene: Mapping[str, Any]
    ) -> tuple[list[Any], list[Any], list[Any]]:
        fm = self.fm
        col = self._colour((240, 150, 150), 0.5)
        sph: list[Any] = []
        cubes: list[Any] = []
        cyl: list[Any] = []
        for ob in scene.get("obstacles", []) or []:
            kind = ob.get("type")
            if kind == "sphere":
                d = 2 * float(ob["radius_m"])
                sph.append(
                    fm.SpherePrimitive(
                        pose=self._pose(np.asarray(ob["centre_m"])),
                        size=fm.Vector3(x=d, y=d, z=d),
                        color=col,
                    )
                )
            elif kind == "plane":
                rot = quat_axis_to(np.array([0.0, 0.0, 1.0]), np.asarray(ob["normal"], float))
                cubes.append(
                    fm.CubePrimitive(
                        pose=self._pose(np.asarray(ob["point_m"]), rot),
                        size=fm.Vector3(x=0.3, y=0.3, z=0.001),
                        color=col,
                    )
                )
            elif kind == "cylinder":
                rot = quat_axis_to(np.array([0.0, 0.0, 1.0]), np.asarray(ob["axis"], float))
                d = 2 * float(ob["radius_m"])
                cyl.append(
                    fm.CylinderPrimitive(
                        pose=self._pose(np.asarray(ob["point_m"]), rot),
                        size=fm.Vector3(x=d, y=d, z=0.6),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=self._colour((240, 150, 150), 0.2),
                    )
                )
        return sph, cubes, cyl


__all__ = ["FoxgloveDeriver", "quat_axis_to", "quat_from_matrix", "rendered_torque", "unit_rgb"]
