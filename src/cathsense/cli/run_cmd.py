"""``cathsense run``: the main job (until later issues replace it).

Prints the robot description as a readable summary and writes a picture of the
robot at a representative configuration.
"""

from __future__ import annotations

import math

import click
import numpy as np

from cathsense.cli.common import get_robot, robot_option
from cathsense.cli.plot_cmd import check_out_path
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


def representative_q(robot: Robot) -> FloatArray:
    """A spatial (non-planar) configuration within limits, shape (N, 2) rad.

    Unit i bends by min(30°, β_max/2) towards α = (i − 1)·120°, so the picture
    shows every unit's frame and cables distinctly.
    """
    n = robot.n_units
    alpha = np.radians(120.0 * np.arange(n))
    alpha = np.where(alpha > math.pi, alpha - 2.0 * math.pi, alpha)
    beta = np.minimum(math.radians(30.0), robot.beta_max / 2.0)
    return np.stack([alpha, beta], axis=-1)


def robot_summary(robot: Robot) -> str:
    """Human-readable multi-line description of a robot (mm, GPa, deg, N·mm²)."""
    lines = [
        f"robot {robot.name!r} ({robot.source}): {robot.n_units} unit(s), "
        f"total length {robot.total_length * 1e3:g} mm",
    ]
    for i, u in enumerate(robot.units, start=1):
        tube = (
            f" (tube, inner {u.backbone_inner_diameter * 1e3:g} mm)"
            if u.backbone_inner_diameter > 0
            else ""
        )
        holes = ", ".join(f"{math.degrees(p) % 360.0:g}°" for p in u.hole_angles)
        lines.append(
            f"  unit {i}: L = {u.length * 1e3:g} mm, backbone Ø {u.backbone_diameter * 1e3:g} mm"
            f"{tube}, E = {u.youngs_modulus * 1e-9:g} GPa, ν = {u.poisson_ratio:g}, "
            f"EI = {u.bending_stiffness * 1e6:.4g} N·mm², GJ = {u.torsional_stiffness * 1e6:.4g}"
            f" N·mm²"
        )
        lines.append(
            f"          {u.disks} disks Ø {u.disk_diameter * 1e3:g} mm × "
            f"{u.disk_thickness * 1e3:g} mm, holes at r = {u.hole_radius * 1e3:g} mm, "
            f"φ = {holes}, β_max = {math.degrees(u.beta_max):g}°"
        )
    c, a = robot.cables, robot.actuation
    lines.append(
        f"  cables: Ø {c.diameter * 1e3:g} mm, E = {c.youngs_modulus * 1e-9:g} GPa, "
        f"routed {c.routed_length * 1e3:g} mm to unit 1, min tension {c.min_tension:g} N"
    )
    kt = (
        f"K_t = {a.torque_constant_Nm_per_A:g} N·m/A"
        if a.torque_constant_Nm_per_A > 0
        else "motors report torque"
    )
    lines.append(
        f"  actuation: drum r = {a.drum_radius * 1e3:g} mm, gear ratio {a.gear_ratio:g}, "
        f"efficiency {a.efficiency:g}, {kt}"
    )
    if robot.gravity is None:
        lines.append("  gravity: none")
    else:
        g = robot.gravity
        lines.append(
            f"  gravity: {list(g.vector_m_s2)} m/s², linear density {g.linear_density_kg_m:g} kg/m"
        )
    return "\n".join(lines)


@click.command()
@robot_option
@click.option(
    "--out",
    "out",
    default="cathsense-robot.png",
    show_default=True,
    metavar="FILE.png",
    help="Picture of the robot to write.",
)
def run(robot_name: str, out: str) -> None:
    """Main job: describe the robot and write a picture of it (prints the picture's path)."""
    from cathsense.viz.shape_plot import format_q_deg, save_shape

    robot = get_robot(robot_name)
    path = check_out_path(out)
    q = representative_q(robot)
    click.echo(robot_summary(robot))
    click.echo(f"configuration (α, β): {format_q_deg(q)}")
    save_shape(robot, q, path)
    click.echo(f"picture: {path}")
