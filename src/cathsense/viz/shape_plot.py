"""3-D picture of a robot's shape: backbone, guide disks, cables and unit frames.

Geometry comes from the constant-curvature kinematics (PHYSICS.md §2); this
module only draws it. Figures are built on the Agg canvas directly (no pyplot
state), so it works headless and in threads. Plots show millimetres.

Disk placement (a choice PHYSICS.md leaves open): the base disk of unit 1 sits
at frame {0}; each unit's ``disks`` guide disks are spaced evenly along its arc
with the last one on its end disk, frame {i} (which is also the base disk of
unit i + 1).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from cathsense.kinematics import arc_points, backbone_points, forward
from cathsense.robot import Robot
from cathsense.util.types import FloatArray

_MM = 1e3
_CIRCLE_SEGMENTS = 40


def format_q_deg(q: ArrayLike) -> str:
    """(N, 2) joint variables in rad → "(α1, β1), (α2, β2), ..." in degrees, one decimal."""
    qa = np.asarray(q, dtype=float)
    return ", ".join(f"({math.degrees(a):.1f}°, {math.degrees(b):.1f}°)" for a, b in qa)


def disk_fractions(n_disks: int) -> FloatArray:
    """Arc fractions σ of a unit's guide disks, shape (n_disks,); the last is 1 (end disk)."""
    return np.arange(1, n_disks + 1, dtype=float) / n_disks


def disk_poses(robot: Robot, q: ArrayLike) -> FloatArray:
    """Poses T_0_disk of every guide disk, base disk first; shape (1 + Σ disks_i, 4, 4).

    q: (N, 2) joint variables (α, β) in rad. Each disk lies in the x-y plane of its pose.
    """
    qa = np.asarray(q, dtype=float)
    frames = forward(robot, qa)
    poses = [frames[:1]]
    for i, unit in enumerate(robot.units):
        poses.append(arc_points(robot, qa, i, disk_fractions(unit.disks), frames))
    return np.concatenate(poses, axis=0)


def disk_circles(robot: Robot, q: ArrayLike) -> FloatArray:
    """Rim of every guide disk as a closed polyline, shape (1 + Σ disks_i, S + 1, 3), m."""
    poses = disk_poses(robot, q)
    radii = [robot.units[0].disk_diameter / 2.0]
    for unit in robot.units:
        radii += [unit.disk_diameter / 2.0] * unit.disks
    t = np.linspace(0.0, 2.0 * math.pi, _CIRCLE_SEGMENTS + 1)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=-1)  # (S + 1, 3)
    local = np.asarray(radii)[:, None, None] * ring[None]  # (D, S + 1, 3)
    return np.einsum("dij,dsj->dsi", poses[:, :3, :3], local) + poses[:, None, :3, 3]


def cable_paths(robot: Robot, q: ArrayLike, samples_per_unit: int = 20) -> list[FloatArray]:
    """Path of every cable through its guide holes, base disk to its end disk.

    Cable j of unit i runs at (r_i cos φ_ij, r_i sin φ_ij, 0) of every cross-section
    frame of units 1…i (the frames do not twist). Returns N arrays, the i-th of
    shape (3, i·samples_per_unit + 1, 3), in m, frame {0}.
    """
    qa = np.asarray(q, dtype=float)
    frames = forward(robot, qa)
    sig = np.arange(0, samples_per_unit + 1, dtype=float) / samples_per_unit
    sections = [frames[:1]]
    for k in range(robot.n_units):
        sections.append(arc_points(robot, qa, k, sig[1:], frames))
    out = []
    for i, unit in enumerate(robot.units):
        T = np.concatenate(sections[: i + 2], axis=0)  # base + units 1…i
        phi = unit.hole_angles
        holes = unit.hole_radius * np.stack(
            [np.cos(phi), np.sin(phi), np.zeros(3)], axis=-1
        )  # (3, 3)
        out.append(np.einsum("mab,jb->jma", T[:, :3, :3], holes) + T[None, :, :3, 3])
    return out


def draw_shape(
    ax: Any,
    robot: Robot,
    q: ArrayLike,
    *,
    disks: bool = True,
    cables: bool = True,
    frames: bool = True,
    samples_per_unit: int = 30,
) -> None:
    """Draw the robot at joint variables q (N, 2) onto a 3-D matplotlib axes, in mm."""
    qa = np.asarray(q, dtype=float)
    pts = backbone_points(robot, qa, samples_per_unit) * _MM
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color="black", lw=2.0, label="backbone")
    extent = [pts]
    if disks:
        rims = disk_circles(robot, qa) * _MM
        for n, rim in enumerate(rims):
            ax.plot(
                rim[:, 0],
                rim[:, 1],
                rim[:, 2],
                color="0.55",
                lw=0.7,
                label="guide disks" if n == 0 else None,
            )
        extent.append(rims.reshape(-1, 3))
    if cables:
        colours = ["tab:orange", "tab:purple", "tab:cyan", "tab:olive", "tab:pink", "tab:brown"]
        for i, path in enumerate(cable_paths(robot, qa, samples_per_unit)):
            c = colours[i % len(colours)]
            for j, line in enumerate(path * _MM):
                ax.plot(
                    line[:, 0],
                    line[:, 1],
                    line[:, 2],
                    color=c,
                    lw=0.9,
                    label=f"cables of unit {i + 1}" if j == 0 else None,
                )
    if frames:
        T = forward(robot, qa)
        size = 0.25 * float(robot.lengths.min()) * _MM
        for i, T_0_i in enumerate(T):
            o = T_0_i[:3, 3] * _MM
            for axis, colour in enumerate(("red", "green", "blue")):
                e = o + size * T_0_i[:3, axis]
                ax.plot([o[0], e[0]], [o[1], e[1]], [o[2], e[2]], color=colour, lw=1.6)
            ax.text(o[0], o[1], o[2], f" {{{i}}}", fontsize=8)
    _equal_aspect(ax, np.concatenate(extent, axis=0))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")


def _equal_aspect(ax: Any, pts: FloatArray) -> None:
    """Cube limits around the points so that 1 mm is the same length on every axis."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = (lo + hi) / 2.0
    half = max(float((hi - lo).max()) / 2.0, 1e-9) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def shape_figure(
    robot: Robot,
    q: ArrayLike,
    *,
    title: str | None = None,
    cables: bool = True,
    size_in: tuple[float, float] = (7.0, 7.0),
) -> Figure:
    """A figure with one 3-D axes showing the robot at q (N, 2) rad, titled with q."""
    fig = Figure(figsize=size_in)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    draw_shape(ax, robot, q, cables=cables)
    ax.set_title(title or f"{robot.name}: (α, β) = {format_q_deg(q)}", fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    return fig


def save_shape(
    robot: Robot,
    q: ArrayLike,
    out: str | Path,
    *,
    title: str | None = None,
    cables: bool = True,
    dpi: int = 120,
) -> Path:
    """Write the shape picture to ``out`` (format from its suffix, e.g. .png); returns the path."""
    path = Path(out)
    fig = shape_figure(robot, q, title=title, cables=cables)
    fig.savefig(path, dpi=dpi)
    return path
