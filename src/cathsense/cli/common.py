"""Shared CLI helpers: robot option, joint-variable parsing, JSON output."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import click
import numpy as np

from cathsense.errors import CathsenseError
from cathsense.robot import DEFAULT_ROBOT, Robot, load_robot


class CLIError(CathsenseError):
    """A user error reported on one line, exit status 2."""


robot_option = click.option(
    "--robot",
    "robot_name",
    default=DEFAULT_ROBOT,
    show_default=True,
    help="Built-in robot name or path to a robot TOML file.",
)


def refine_option(help_text: str) -> Any:
    """``--refine none|rod``: re-solve contact estimates on the rod model (docs/estimation.md)."""
    return click.option(
        "--refine",
        type=click.Choice(["none", "rod"]),
        default="none",
        show_default=True,
        help=help_text,
    )


def get_robot(name: str) -> Robot:
    return load_robot(name)


def parse_matrix(text: str, what: str, cols: int | None = None) -> np.ndarray:
    """Parse "a,b;c,d" into a float array of shape (rows, cols)."""
    rows = [r for r in text.replace(" ", "").split(";") if r]
    if not rows:
        raise CLIError(f"{what}: empty")
    out: list[list[float]] = []
    for n, row in enumerate(rows, start=1):
        try:
            vals = [float(x) for x in row.split(",")]
        except ValueError:
            raise CLIError(f"{what}: row {n} ({row!r}) is not a list of numbers") from None
        if cols is not None and len(vals) != cols:
            raise CLIError(f"{what}: row {n} has {len(vals)} values, expected {cols}")
        if not all(math.isfinite(v) for v in vals):
            raise CLIError(f"{what}: row {n} contains a non-finite value")
        out.append(vals)
    width = {len(r) for r in out}
    if len(width) != 1:
        raise CLIError(f"{what}: rows have different lengths")
    return np.array(out, dtype=float)


def parse_q(text: str, robot: Robot, deg: bool) -> np.ndarray:
    """Joint variables "a1,b1;a2,b2;..." -> (N, 2) radians, checked against the robot."""
    q = parse_matrix(text, "--q", cols=2)
    if q.shape[0] != robot.n_units:
        raise CLIError(f"--q: {q.shape[0]} units given, robot '{robot.name}' has {robot.n_units}")
    if deg:
        q = np.radians(q)
    for i, (beta, bmax) in enumerate(zip(q[:, 1], robot.beta_max, strict=True), start=1):
        if beta < 0 or beta > bmax + 1e-12:
            raise CLIError(
                f"--q: unit {i} beta={math.degrees(beta):.3f} deg outside [0, "
                f"{math.degrees(bmax):.3f}] deg"
            )
    return q


def emit_json(obj: Any) -> None:
    json.dump(obj, sys.stdout, indent=2)
    sys.stdout.write("\n")
