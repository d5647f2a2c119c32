"""``cathsense simulate``: one Cosserat-rod reference solve (the contract of issue 4)."""

from __future__ import annotations

import math
from typing import Any

import click
import numpy as np

from cathsense.cli.common import CLIError, emit_json, get_robot, parse_matrix, parse_q, robot_option


def parse_load(text: str, n_units: int) -> Any:
    """Parse "unit=2,s=0.5,force=0,1.5,0[,moment=..][,frame=base|local]" (unit 1-based)."""
    from cathsense.sim import PointLoad

    fields: dict[str, list[str]] = {}
    key = None
    for tok in text.replace(" ", "").split(","):
        if "=" in tok:
            key, val = tok.split("=", 1)
            if key in fields:
                raise CLIError(f"--load {text!r}: '{key}' given twice")
            fields[key] = [val]
        elif key is None:
            raise CLIError(f"--load {text!r}: expected key=value, got {tok!r}")
        else:
            fields[key].append(tok)
    unknown = set(fields) - {"unit", "s", "force", "moment", "frame"}
    if unknown:
        raise CLIError(f"--load {text!r}: unknown key(s) {', '.join(sorted(unknown))}")
    for req in ("unit", "s"):
        if req not in fields:
            raise CLIError(f"--load {text!r}: missing '{req}='")

    def nums(k: str, count: int) -> list[float]:
        try:
            vals = [float(v) for v in fields[k]]
        except ValueError:
            raise CLIError(f"--load {text!r}: {k} must be numbers") from None
        if len(vals) != count or not all(math.isfinite(v) for v in vals):
            raise CLIError(f"--load {text!r}: {k} needs {count} finite number(s)")
        return vals

    unit = nums("unit", 1)[0]
    if unit != int(unit) or not 1 <= unit <= n_units:
        raise CLIError(f"--load {text!r}: unit must be an integer in 1..{n_units}")
    s = nums("s", 1)[0]
    if not 0.0 <= s <= 1.0:
        raise CLIError(f"--load {text!r}: s is the fraction of the unit's length, in [0, 1]")
    force = nums("force", 3) if "force" in fields else [0.0, 0.0, 0.0]
    moment = nums("moment", 3) if "moment" in fields else [0.0, 0.0, 0.0]
    frame = fields.get("frame", ["base"])[0]
    if frame not in ("base", "local") or len(fields.get("frame", ["x"])) != 1:
        raise CLIError(f"--load {text!r}: frame must be 'base' or 'local'")
    return PointLoad(int(unit) - 1, s, np.array(force), np.array(moment), frame)  # type: ignore[arg-type]


def _plot(res: Any, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = res.positions_m * 1e3
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "k-", lw=2)
    o = res.T_0_i[:, :3, 3] * 1e3
    ax.scatter(o[:, 0], o[:, 1], o[:, 2], c="tab:blue", s=20)
    for ld in res.loads:
        a, f = ld.point_m * 1e3, ld.force_N
        if np.linalg.norm(f) > 0:
            d = 10.0 * f / np.linalg.norm(f)
            ax.quiver(a[0], a[1], a[2], d[0], d[1], d[2], color="tab:red")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{res.hold} hold, residual {res.residual:.1e}")
    fig.savefig(path, dpi=120)
    plt.close(fig)


@click.command()
@robot_option
@click.option("--hold", type=click.Choice(["tensions", "joints", "motors"]), required=True)
@click.option("--q", "q_text", help='Joint variables "a1,b1;a2,b2;..." (joints hold).')
@click.option("--deg", is_flag=True, help="--q (and --motors) in degrees.")
@click.option(
    "--tensions", "t_text", help='Cable tensions in N, "T11,T12,T13;..." (tensions hold).'
)
@click.option("--motors", "m_text", help='Motor angles in rad, "θ11,θ12,θ13;..." (motors hold).')
@click.option(
    "--load",
    "load_texts",
    multiple=True,
    help='"unit=2,s=0.5,force=0,1.5,0[,moment=..][,frame=base|local]"',
)
@click.option("--steps", default=24, show_default=True, help="RK4 steps per unit.")
@click.option(
    "--tendon-path",
    type=click.Choice(["continuous", "disks"]),
    default="continuous",
    show_default=True,
    help="Cables along the backbone, or straight between the guide disks.",
)
@click.option(
    "--friction-mu",
    type=float,
    default=0.0,
    show_default=True,
    help="Capstan friction coefficient of the cables (motors hold; static = kinetic).",
)
@click.option(
    "--shaft-wrap",
    type=float,
    default=0.0,
    show_default=True,
    help="The catheter shaft's wrap angle in rad (degrees with --deg), added to every cable's.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option(
    "--plot", "plot_path", type=click.Path(dir_okay=False), help="Save a PNG of the shape."
)
def simulate(robot_name: str, hold: str, q_text: str | None, deg: bool, t_text: str | None,
             m_text: str | None, load_texts: tuple[str, ...], steps: int, tendon_path: str,
             friction_mu: float, shaft_wrap: float, as_json: bool,
             plot_path: str | None) -> None:  # fmt: skip
    """Cosserat-rod reference solve: shape, tensions and load ground truth."""
    from cathsense.sim import SimOptions, Simulator

    robot = get_robot(robot_name)
    N = robot.n_units
    if steps < 1:
        raise CLIError("--steps: must be >= 1")
    loads = tuple(parse_load(t, N) for t in load_texts)
    if not (math.isfinite(friction_mu) and friction_mu >= 0):
        raise CLIError("--friction-mu: must be a finite number >= 0")
    if not (math.isfinite(shaft_wrap) and shaft_wrap >= 0):
        raise CLIError("--shaft-wrap: must be a finite angle >= 0")
    opts = SimOptions(
        steps_per_unit=steps,
        tendon_path=tendon_path,  # type: ignore[arg-type]
        friction_mu_static=friction_mu,
        friction_mu_kinetic=friction_mu,
        shaft_wrap_rad=math.radians(shaft_wrap) if deg else shaft_wrap,
    )
    sim = Simulator(robot, opts)
    if hold == "tensions":
        if t_text is None:
            raise CLIError("--hold tensions needs --tensions")
        res = sim.solve_tensions(_rows(t_text, "--tensions", N), loads)
    elif hold == "joints":
        if q_text is None:
            raise CLIError("--hold joints needs --q")
        res = sim.solve_joints(parse_q(q_text, robot, deg), loads)
    else:
        if m_text is None:
            raise CLIError("--hold motors needs --motors")
        th = _rows(m_text, "--motors", N)
        res = sim.solve_motors(np.radians(th) if deg else th, loads)
    out = {
        "converged": True,
        "residual": res.residual,
        "iterations": res.iterations,
        "tensions_N": res.tensions_N.tolist(),
        "q": res.q.tolist(),
        "tip": {"position_m": res.tip_position_m.tolist(), "rotation": res.tip_rotation.tolist()},
        "backbone_m": res.positions_m.tolist(),
        "loads": [
            {
                "unit": ld.unit + 1,
                "s": ld.sigma,
                "point_m": ld.point_m.tolist(),
                "torque_about_unit_base_Nm": ld.torque_about_unit_base_Nm.tolist(),
                "torque_local_Nm": ld.torque_about_unit_base_local_Nm[ld.unit].tolist(),
            }
            for ld in res.loads
        ],
    }
    if res.friction is not None:
        out["tension_motor_N"] = res.friction.tension_motor_N.tolist()
    if plot_path:
        _plot(res, plot_path)
    if as_json:
        emit_json(out)
        return
    click.echo(f"{hold} hold converged: residual {res.residual:.2e}, {res.iterations} iterations")
    for i in range(N):
        a, b = np.degrees(res.q[i])
        t = ", ".join(f"{v:.4f}" for v in res.tensions_N[i])
        click.echo(f"unit {i + 1}: alpha {a:8.3f} deg  beta {b:7.3f} deg  tensions [{t}] N")
    click.echo("tip position (mm): " + ", ".join(f"{v * 1e3:.4f}" for v in res.tip_position_m))
    for n, ld in enumerate(res.loads):
        loc = ld.torque_about_unit_base_local_Nm[ld.unit] * 1e3
        click.echo(f"load {n + 1}: torque about o_{ld.unit} in {{{ld.unit}}} (N·mm): "
                   + ", ".join(f"{v:.4f}" for v in loc))  # fmt: skip


def _rows(text: str, what: str, n_units: int) -> np.ndarray:
    arr = parse_matrix(text, what, cols=3)
    if arr.shape[0] != n_units:
        raise CLIError(f"{what}: {arr.shape[0]} units given, the robot has {n_units}")
    return arr
