"""The live view's 3-D scene (viser): obstacles, the robot, and the contact markers.

Scene units are ``SCALE`` per metre. The backbone is drawn each unit in its colour
(:func:`cathsense.io.foxglove_view.unit_rgb`) with the disks and a frame at the tip; for
a contact the torque arrow at o_(c−1) (4 mm per N·mm, at least 20 mm) labelled with its
value, the contacted unit thick and red, and the sim plant's contact points and forces.
Each function takes the viser scene (``server.scene``) it draws into.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cathsense.io.foxglove_view import quat_axis_to, quat_from_matrix, unit_rgb
from cathsense.kinematics import forward
from cathsense.robot import Robot
from cathsense.runtime.scene import SceneObstacle
from cathsense.sim.loads import CylinderWall, Plane, Sphere

SCALE = 10.0  # scene units per metre: the robot is ~1 unit long, a comfortable camera scale
TORQUE_ARROW_PER_NMM = 4e-3 * SCALE  # 4 mm per N·mm
MIN_ARROW = 20e-3 * SCALE
FORCE_ARROW_PER_N = 20e-3 * SCALE
CONTACT_RGB = (220, 30, 30)
SAMPLES_PER_UNIT = 12


def colour(unit: int) -> tuple[int, int, int]:
    """The RGB colour of unit ``unit`` (1-based), as in the Foxglove view."""
    return unit_rgb(unit)


def wxyz_z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) rotating +z onto ``direction``."""
    return quat_axis_to(np.array([0.0, 0.0, 1.0]), direction)


def wxyz_of(R: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of the rotation matrix R (3, 3)."""
    return quat_from_matrix(R)


def add_obstacles(sc: Any, obstacles: Sequence[SceneObstacle]) -> None:
    """The scene's obstacles, translucent red: spheres, planes and cylinder walls."""
    for k, ob in enumerate(obstacles):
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
                wxyz=wxyz_z_to(n),
                position=tuple(np.asarray(s.point) * SCALE),
                opacity=0.5,
            )
        elif isinstance(s, CylinderWall):
            sc.add_cylinder(
                name,
                radius=float(s.radius) * SCALE,
                height=3.0,
                color=(240, 150, 150),
                wxyz=wxyz_z_to(np.asarray(s.axis)),
                position=tuple(np.asarray(s.point) * SCALE),
                opacity=0.25,
            )


def draw_robot(sc: Any, robot: Robot, q: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, int]:
    """The backbone (points ``pts`` (M, 3) m) in the units' colours, the disks and the tip
    frame at joint variables q (N, 2); returns the frames (N+1, 4, 4) and the backbone's
    segments per unit (0 where they do not follow the units)."""
    seg = np.stack([pts[:-1], pts[1:]], axis=1) * SCALE
    # each unit in its colour (where the backbone's samples follow the units)
    n = robot.n_units
    per = len(seg) // n if len(seg) % n == 0 else 0
    cols = np.array(
        [colour(min(k // per, n - 1) + 1) if per else (40, 40, 40) for k in range(len(seg))],
        dtype=np.uint8,
    )
    sc.add_line_segments(
        "/robot/backbone", seg, colors=cols[:, None, :].repeat(2, 1), thickness=0.015
    )
    frames = forward(robot, q)
    disks = frames[1:, :3, 3] * SCALE
    dcols = np.array([colour(i) for i in range(1, n + 1)], dtype=np.uint8)
    sc.add_point_cloud("/robot/disks", disks, colors=dcols, point_size=0.035, point_shape="circle")
    tip = frames[-1]
    sc.add_frame(
        "/robot/tip",
        axes_length=0.12,
        axes_radius=0.006,
        position=tuple(tip[:3, 3] * SCALE),
        wxyz=wxyz_of(tip[:3, :3]),
    )
    return frames, per


def draw_contact(
    sc: Any,
    c: int,
    rendered: np.ndarray,
    frames: np.ndarray,
    pts: np.ndarray,
    pv: Any,
    per: int,
) -> None:
    """The torque arrow and its label for contact unit ``c`` (1-based; 0: none) and its
    rendered torque (3,) N·m, the contacted unit, and the plant view ``pv``'s contact
    points and forces (None: none shown)."""
    mag = float(np.linalg.norm(rendered)) * 1e3
    if c and mag > 0 and np.all(np.isfinite(rendered)):
        o = frames[c - 1, :3, 3] * SCALE
        length = max(MIN_ARROW, TORQUE_ARROW_PER_NMM * mag)
        tip = o + rendered / np.linalg.norm(rendered) * length
        sc.add_arrows(
            "/contact/torque",
            np.stack([o, tip])[None],
            colors=colour(c),
            shaft_radius=0.012,
            head_radius=0.03,
            head_length=0.06,
        )
        sc.add_label(
            "/contact/torque_label",
            f"unit {c}: |N| = {mag:.1f} N·mm",
            position=tuple(tip),
            font_screen_scale=1.2,
        )
        if per:
            seg = pts[(c - 1) * per : c * per + 1] * SCALE
            hl = np.stack([seg[:-1], seg[1:]], axis=1)
            sc.add_line_segments("/contact/unit", hl, colors=CONTACT_RGB, thickness=0.025)
    else:
        for name in ("/contact/torque", "/contact/torque_label", "/contact/unit"):
            sc.remove_by_name(name)
    # where the contacts are and how hard they push (the sim plant's ground truth)
    points = np.zeros((0, 3)) if pv is None else np.asarray(pv.contact_points_m)
    forces = np.zeros((0, 3)) if pv is None else np.asarray(pv.contact_forces_N)
    if len(points):
        sc.add_point_cloud(
            "/contact/points",
            points * SCALE,
            colors=np.array([CONTACT_RGB] * len(points), dtype=np.uint8),
            point_size=0.045,
            point_shape="circle",
        )
        ends = []
        for p, f in zip(points, forces, strict=True):
            fn = float(np.linalg.norm(f))
            if fn > 0:
                ends.append([p * SCALE, (p + f / fn * max(0.015, 0.02 * fn)) * SCALE])
        if ends:
            sc.add_arrows(
                "/contact/force",
                np.array(ends),
                colors=CONTACT_RGB,
                shaft_radius=0.008,
                head_radius=0.02,
                head_length=0.04,
            )
    else:
        sc.remove_by_name("/contact/points")
        sc.remove_by_name("/contact/force")
