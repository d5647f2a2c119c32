"""Discrete-disk tendon paths: convergence to the continuous path, holds, round trips."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.sim.linearise import linearise
from cathsense.sim.results import SimulationError
from tests.tolerances import SOLVER


def with_disks(robot: Robot, n: int) -> Robot:
    return dataclasses.replace(
        robot, units=tuple(dataclasses.replace(u, disks=n) for u in robot.units)
    )


def test_many_disks_converge_to_the_continuous_path(robot1: Robot) -> None:
    """Chords approach the arc: the joints-hold tension error falls like 1/disks²."""
    q = np.radians([[0.0, 90.0]])
    cont = Simulator(robot1, SimOptions(steps_per_unit=160)).solve_joints(q)
    err = []
    for n in (20, 40, 160):
        opt = SimOptions(steps_per_unit=160, tendon_path="disks")
        res = Simulator(with_disks(robot1, n), opt).solve_joints(q)
        assert np.max(np.abs(res.q - q)) < SOLVER
        err.append(np.max(np.abs(res.tensions_N - cont.tensions_N)) / cont.tensions_N.max())
    assert err[0] / err[1] == pytest.approx(4.0, rel=0.05)
    assert err[2] < 1e-4 and err[2] < err[1] / 10


def test_disks_tensions_round_trip_and_chord_lengths(robot3: Robot) -> None:
    sim = Simulator(robot3, SimOptions(tendon_path="disks"))
    q = np.radians([[0.0, 30.0], [45.0, 20.0], [90.0, 40.0]])
    load = (PointLoad(2, 0.5, force=np.array([0.0, 0.2, 0.05])),)
    res = sim.solve_joints(q, load)
    back = Simulator(robot3, SimOptions(tendon_path="disks")).solve_tensions(res.tensions_N, load)
    assert np.max(np.abs(back.positions_m - res.positions_m)) < SOLVER * robot3.total_length
    # equal tensions keep the robot straight (compressed): chords and arcs then agree
    straight = sim.solve_tensions(np.full((3, 3), 0.5))
    cont = Simulator(robot3).solve_tensions(np.full((3, 3), 0.5))
    assert np.allclose(straight.cable_path_m, cont.cable_path_m, rtol=0, atol=1e-14)
    assert np.all(straight.cable_path_m < np.cumsum(robot3.lengths)[:, None])


def test_disks_free_body_balance(robot1: Robot) -> None:
    """Tip free body: the backbone force just proximal of the end disk equals the cable pull
    along the last chord (the disk's point force), no external load."""
    sim = Simulator(robot1, SimOptions(tendon_path="disks"))
    res = sim.solve_tensions(np.array([[6.0, 0.5, 0.5]]))
    nd = robot1.units[0].disks
    holes = res.positions_m[:, None, :] + np.einsum("kab,jb->kja", res.rotations, sim.kp.rm[0])
    k_last = res.s_m.size - 1 - (res.s_m.size - 1) // nd  # the disk before the end disk
    chord = holes[-1] - holes[k_last]
    pull = -(res.tensions_N[0, :, None] * chord / np.linalg.norm(chord, axis=1)[:, None]).sum(0)
    assert np.allclose(res.force_N[-2], pull, rtol=0, atol=1e-9)


def test_disks_linearisation_is_refused(robot1: Robot) -> None:
    with pytest.raises(SimulationError, match="continuous"):
        linearise(Simulator(robot1, SimOptions(tendon_path="disks")), np.zeros((1, 2)))


def test_bad_tendon_path_is_named() -> None:
    with pytest.raises(ValueError, match="tendon_path"):
        SimOptions(tendon_path="chords")  # type: ignore[arg-type]
