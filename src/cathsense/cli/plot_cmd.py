"""``cathsense plot ...``: pictures written to files (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import click

from cathsense.cli.common import CLIError, get_robot, parse_q, robot_option


@click.group()
def plot() -> None:
    """Pictures of the robot and of results."""


def check_out_path(out: str) -> Path:
    """The output file must go into an existing directory (one-line error otherwise)."""
    path = Path(out)
    if not path.parent.is_dir():
        raise CLIError(f"--out: directory {str(path.parent)!r} does not exist")
    if path.suffix.lower() not in {".png", ".pdf", ".svg"}:
        raise CLIError(f"--out: {out!r} must end in .png, .pdf or .svg")
    return path


@plot.command("shape")
@robot_option
@click.option(
    "--q",
    "q_text",
    required=True,
    metavar='"a1,b1;a2,b2;..."',
    help="Joint variables (alpha_i, beta_i) per unit, base first; rad unless --deg.",
)
@click.option("--deg", is_flag=True, help="Angles in degrees instead of radians.")
@click.option("--out", "out", required=True, metavar="FILE.png", help="Picture to write.")
@click.option("--cables/--no-cables", default=True, show_default=True, help="Draw the cables.")
def shape(robot_name: str, q_text: str, deg: bool, out: str, cables: bool) -> None:
    """3-D picture of backbone, guide disks, cables and unit frames; prints the path."""
    from cathsense.viz.shape_plot import save_shape

    robot = get_robot(robot_name)
    q = parse_q(q_text, robot, deg)
    path = check_out_path(out)
    click.echo(str(save_shape(robot, q, path, cables=cables)))
