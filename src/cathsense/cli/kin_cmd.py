"""``cathsense fk``, ``cathsense ik`` and ``cathsense cables`` (JSON on stdout).

The JSON shapes are a contract other tools call (issue 2):

- fk     → {"frames": [{"position_m", "rotation"}, ...one per unit end disk...], "tip": {...}}
- ik     → {"q": [[alpha, beta], ...], "reached": bool, "residual_m": float}; exit status 2
           when the target is not reached (the JSON then gives the closest q found)
- cables → {"pull_m": N×3, "motor_rad": N×3}; with --from-pull → {"q": N×2, "common_mode_m": N}

Angles are radians unless ``--deg`` is given (input and output alike).
"""

from __future__ import annotations

import math
from typing import Any

import click
import numpy as np

from cathsense.cli.common import CLIError, emit_json, get_robot, parse_matrix, parse_q, robot_option
from cathsense.robot import Robot
from cathsense.util.types import FloatArray

q_option = click.option(
    "--q",
    "q_text",
    metavar='"a1,b1;a2,b2;..."',
    help="Joint variables (alpha_i, beta_i) per unit, base first; rad unless --deg.",
)
deg_option = click.option("--deg", is_flag=True, help="Angles in degrees instead of radians.")


def _pose_json(T: FloatArray) -> dict[str, Any]:
    """One homogeneous transform (4, 4) as {"position_m": [3], "rotation": [[3x3]]}."""
    return {"position_m": T[:3, 3].tolist(), "rotation": T[:3, :3].tolist()}


def _q_out(q: FloatArray, deg: bool) -> list[list[float]]:
    """(N, 2) joint variables for output, in degrees if ``deg``."""
    return (np.degrees(q) if deg else q).tolist()


def _vector3(text: str, what: str) -> FloatArray:
    """Parse "x,y,z" into a (3,) array; the message names the option."""
    v = parse_matrix(text, what, cols=3)
    if v.shape[0] != 1:
        raise CLIError(f"{what}: expected one vector x,y,z, got {v.shape[0]} rows")
    return v[0]


def _require_q(q_text: str | None) -> str:
    if q_text is None:
        raise CLIError('--q is required, e.g. --q "0,30;90,30;180,30" --deg')
    return q_text


@click.command()
@robot_option
@q_option
@deg_option
def fk(robot_name: str, q_text: str | None, deg: bool) -> None:
    """Forward kinematics: pose of every unit's end disk and of the tip, in frame {0}."""
    from cathsense.kinematics import forward

    robot = get_robot(robot_name)
    q = parse_q(_require_q(q_text), robot, deg)
    T_0_i = forward(robot, q)  # (N + 1, 4, 4); index 0 is the base frame {0}
    emit_json({"frames": [_pose_json(T) for T in T_0_i[1:]], "tip": _pose_json(T_0_i[-1])})


@click.command()
@robot_option
@click.option("--target-m", "target_text", required=True, metavar='"x,y,z"', help="Tip (m).")
@click.option(
    "--direction",
    "direction_text",
    default=None,
    metavar='"x,y,z"',
    help="Desired tip z-axis in frame {0} (any length).",
)
@deg_option
def ik(robot_name: str, target_text: str, direction_text: str | None, deg: bool) -> None:
    """Inverse kinematics (damped least squares within joint limits) to a tip position.

    Prints {"q", "reached", "residual_m"}. When the target is not reached (outside the
    workspace or the joint limits) the JSON still gives the closest q found, with
    "reached": false, one error line goes to stderr and the exit status is 2.
    """
    from cathsense.kinematics import inverse

    robot = get_robot(robot_name)
    target = _vector3(target_text, "--target-m")
    direction = None
    if direction_text is not None:
        direction = _vector3(direction_text, "--direction")
        if float(np.linalg.norm(direction)) < 1e-12:
            raise CLIError("--direction: must be a non-zero vector")
    res = inverse(robot, target, direction)
    emit_json(
        {
            "q": _q_out(res.q, deg),
            "reached": bool(res.reached),
            "residual_m": float(res.residual_m),
        }
    )
    if not res.reached:
        raise CLIError(
            f"--target-m: not reached, the closest tip is {res.residual_m * 1e3:.3f} mm away "
            '(the JSON gives that q, with "reached": false)'
        )


def _parse_pulls(text: str, robot: Robot) -> FloatArray:
    s = parse_matrix(text, "--from-pull", cols=3)
    if s.shape[0] != robot.n_units:
        raise CLIError(
            f"--from-pull: {s.shape[0]} units given, robot '{robot.name}' has {robot.n_units}"
        )
    return s


def _check_beta(q: FloatArray, robot: Robot) -> None:
    """Pulls that bend a unit beyond its joint limit are refused, naming the row (unit)."""
    for i, (beta, bmax) in enumerate(zip(q[:, 1], robot.beta_max, strict=True), start=1):
        if beta > bmax + 1e-12:
            raise CLIError(
                f"--from-pull: row {i} (unit {i}) gives beta={math.degrees(beta):.3f} deg, "
                f"beyond the joint limit {math.degrees(bmax):.3f} deg"
            )


@click.command()
@robot_option
@q_option
@click.option(
    "--from-pull",
    "pull_text",
    default=None,
    metavar='"s11,s12,s13;..."',
    help="Invert: cable pulls (m) per unit → joint variables and common mode.",
)
@deg_option
def cables(robot_name: str, q_text: str | None, pull_text: str | None, deg: bool) -> None:
    """Driving space: joint variables → cable pulls and motor angles, or pulls → joints."""
    from cathsense.kinematics import cable_pulls, common_mode, joints_from_pulls, motor_angles

    robot = get_robot(robot_name)
    if (q_text is None) == (pull_text is None):
        raise CLIError("give exactly one of --q (forward) or --from-pull (inverse)")
    if pull_text is not None:
        s = _parse_pulls(pull_text, robot)
        q = joints_from_pulls(robot, s)
        _check_beta(q, robot)
        emit_json({"q": _q_out(q, deg), "common_mode_m": common_mode(s).tolist()})
        return
    q = parse_q(_require_q(q_text), robot, deg)
    pulls = cable_pulls(robot, q)
    theta = motor_angles(robot, q)
    if not (np.all(np.isfinite(pulls)) and np.all(np.isfinite(theta))):
        # never hand a NaN to something that may drive a motor
        raise CLIError("cables: non-finite result")  # pragma: no cover - inputs are checked
    emit_json({"pull_m": pulls.tolist(), "motor_rad": theta.tolist()})
