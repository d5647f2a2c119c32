"""``cathsense robot show``."""

from __future__ import annotations

import click

from cathsense.cli.common import emit_json, get_robot, robot_option
from cathsense.robot import robot_to_dict


@click.group()
def robot() -> None:
    """Robot descriptions."""


@robot.command("show")
@robot_option
def show(robot_name: str) -> None:
    """Print the validated description as JSON."""
    emit_json(robot_to_dict(get_robot(robot_name)))
