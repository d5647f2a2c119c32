"""Compliant obstacles: sphere and cylinder wall, force balance and penalty penetration;
Coulomb friction on a plane (slide, stick, hysteresis, force balance)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cathsense.robot import Robot
from cathsense.sim import CylinderWall, Plane, PointLoad, SimOptions, SimResult, Simulator, Sphere
from cathsense.sim.results import ContactReport, ContactState
from tests.tolerances import EXACT, SOLVER

K = 1e5  # N/m²
EPS = 1e-5  # m


def penetration(d: np.ndarray) -> np.ndarray:
    """The C¹ smoothed penetration the penalty law uses (rod.py _pen), d the signed gap."""
    x = np.maximum(-d, 0.0)
    return np.where(x < EPS, 0.5 * x * x / EPS, x - 0.5 * EPS)


def test_sphere_contact_balances_and_penetrates_as_its_stiffness(robot1: Robot) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=64))
    a = 0.5 * robot1.units[0].backbone_diameter
    L = robot1.lengths[0]
    radius = 5e-3
    ball = Sphere(centre=np.array([radius + a + 0.4e-3, 0.0, 0.8 * L]), radius=radius,
                  stiffness_N_m2=K, smoothing_m=EPS)  # fmt: skip
    push = (PointLoad(0, 1.0, force=np.array([0.3, 0.0, 0.0])),)
    res = sim.solve_tensions(np.zeros((1, 3)), push, obstacles=(ball,))
    c = res.contacts[0]
    assert c.in_contact and c.total_force_N[0] < 0
    # the base reaction balances the push and the sphere (trapezoid sum of the density)
    assert res.force_N[0, :2] == pytest.approx(np.array([0.3, 0.0]) + c.total_force_N[:2],
                                               abs=2e-3 * 0.3)  # fmt: skip
    # the density is stiffness × smoothed penetration of the centreline's offset surface
    gap = np.linalg.norm(res.positions_m - ball.centre, axis=1) - radius - a
    dens = np.linalg.norm(c.force_density_N_m, axis=1)
    assert np.allclose(dens, K * penetration(gap), rtol=0, atol=1e-9 * dens.max())
    # and it pushes away from the centre
    k = int(np.argmax(dens))
    away = (res.positions_m[k] - ball.centre) / np.linalg.norm(res.positions_m[k] - ball.centre)
    assert np.allclose(c.force_density_N_m[k] / dens[k], away, atol=1e-12)


def test_cylinder_wall_holds_a_bent_robot_inside(robot1: Robot) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=64))
    a = 0.5 * robot1.units[0].backbone_diameter
    T = np.array([[12.0, 0.5, 0.5]])  # bends towards +x
    free = sim.solve_tensions(T)
    radius = 0.6 * free.tip_position_m[0] + a
    wall = CylinderWall(point=np.zeros(3), axis=np.array([0.0, 0.0, 1.0]), radius=radius,
                        stiffness_N_m2=K, smoothing_m=EPS)  # fmt: skip
    res = sim.solve_tensions(T, obstacles=(wall,))
    c = res.contacts[0]
    assert c.in_contact and c.total_force_N[0] < 0
    rho = np.hypot(res.positions_m[:, 0], res.positions_m[:, 1])
    dens = np.linalg.norm(c.force_density_N_m, axis=1)
    assert np.allclose(dens, K * penetration(radius - a - rho), rtol=0, atol=1e-9 * dens.max())
    assert rho.max() < free.tip_position_m[0]  # held back, penetrating only a little
    assert (rho.max() - (radius - a)) == pytest.approx(dens.max() / K + 0.5 * EPS, rel=1e-6)
    # cables are internal: the base reaction's lateral part is the wall force alone (to the
    # trapezoid sum of a density that peaks at the tip node)
    total = np.linalg.norm(c.total_force_N)
    assert res.force_N[0, :2] == pytest.approx(c.total_force_N[:2], abs=5e-3 * float(total))


# --- Coulomb friction (lumped at the nodes, regularised elastic–plastic law) -------------------

MU = 0.3
SLIP = 1e-4  # m
PUSH = 0.2  # N, towards the wall (+x)


def wall_and_loads(robot: Robot, mu: float = MU) -> Plane:
    """A wall at x = 0.5 mm + a, facing −x: the tip of the pushed unit presses on it."""
    a = 0.5 * robot.units[0].backbone_diameter
    return Plane(point=np.array([0.5e-3 + a, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]),
                 stiffness_N_m2=K, smoothing_m=EPS, friction=mu, slip_m=SLIP)  # fmt: skip


def tip(fy: float) -> tuple[PointLoad, ...]:
    return (PointLoad(0, 1.0, force=np.array([PUSH, fy, 0.0])),)


@pytest.fixture(scope="module")
def pressed(robot1: Robot) -> tuple[Simulator, Plane, SimResult]:
    """The unit pressed against the wall, contact just made (no history: no friction yet)."""
    sim = Simulator(robot1, SimOptions(steps_per_unit=48))
    wall = wall_and_loads(robot1)
    res = sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(wall,))
    assert res.contacts[0].in_contact and res.contact_state is not None
    return sim, wall, res


def touching(c: ContactReport) -> np.ndarray:
    return np.linalg.norm(c.normal_force_density_N_m, axis=1) > 0


def test_zero_friction_is_the_frictionless_solve(robot1: Robot, pressed: tuple) -> None:
    sim, _, res0 = pressed
    bare = wall_and_loads(robot1, mu=0.0)
    plain = Plane(point=bare.point, normal=bare.normal, stiffness_N_m2=K, smoothing_m=EPS)
    cold = sim.solve_tensions(np.zeros((1, 3)), tip(0.05), obstacles=(plain,), warm=False)
    for warm in (False, True):
        ref = sim.solve_tensions(np.zeros((1, 3)), tip(0.05), obstacles=(plain,), warm=warm)
        res = sim.solve_tensions(np.zeros((1, 3)), tip(0.05), obstacles=(bare,), warm=warm,
                                 previous_contact=res0)  # fmt: skip
        assert np.array_equal(res.positions_m, ref.positions_m)
        assert np.array_equal(res.force_N, ref.force_N)
        c, cr = res.contacts[0], ref.contacts[0]
        assert np.array_equal(c.force_density_N_m, cr.force_density_N_m)
        assert np.array_equal(c.normal_force_N, c.total_force_N)
        assert not np.any(c.tangential_force_density_N_m) and res.contact_state is None
    # friction without history (contact just made) is frictionless too
    fresh = sim.solve_tensions(
        np.zeros((1, 3)), tip(0.05), obstacles=(wall_and_loads(robot1),), warm=False
    )
    assert np.array_equal(fresh.positions_m, cold.positions_m)
    assert not np.any(fresh.contacts[0].tangential_force_N)


def test_sliding_along_a_plane_feels_mu_times_the_normal_force(pressed: tuple) -> None:
    sim, wall, res0 = pressed
    fy = 0.1
    free = sim.solve_tensions(np.zeros((1, 3)), tip(fy), obstacles=(replace(wall, friction=0.0),))
    res = sim.solve_tensions(np.zeros((1, 3)), tip(fy), obstacles=(wall,), previous_contact=res0)
    c = res.contacts[0]
    on = touching(c)
    moved = res.positions_m - res0.positions_m
    assert on.sum() >= 3 and np.all(moved[on, 1] > SLIP)  # every contact node slides ...
    assert 0 < moved[-1, 1] < free.tip_position_m[1] - res0.tip_position_m[1]  # ... held back
    ft = c.tangential_force_density_N_m[on]
    fn = c.normal_force_density_N_m[on]
    # sliding: |f_t| = μ |f_n| per node, against the node's own tangential displacement
    assert np.linalg.norm(ft, axis=1) == pytest.approx(MU * np.linalg.norm(fn, axis=1), rel=SOLVER)
    d_t = moved[on] - np.outer(moved[on] @ wall.normal, wall.normal)
    cos = np.einsum("ka,ka->k", ft, d_t) / np.linalg.norm(ft, axis=1) / np.linalg.norm(d_t, axis=1)
    assert cos == pytest.approx(-np.ones(on.sum()), abs=SOLVER)
    assert c.tangential_force_N @ wall.normal == pytest.approx(0.0, abs=EXACT)
    assert np.linalg.norm(c.tangential_force_N) == pytest.approx(
        MU * np.linalg.norm(c.normal_force_N), rel=1e-3
    )
    # force balance with the base reaction: along the wall (y, z) the friction is the only
    # obstacle force and is lumped exactly (to the shooting tolerance); across it the normal
    # density's trapezoid sum
    assert res.force_N[0, 1:] == pytest.approx(np.array([fy, 0.0]) + c.tangential_force_N[1:],
                                               rel=0, abs=SOLVER * fy)  # fmt: skip
    assert res.force_N[0, 0] == pytest.approx(PUSH + c.total_force_N[0], rel=1e-2)
    assert np.array_equal(c.total_force_N, c.normal_force_N + c.tangential_force_N)


def test_small_displacement_sticks_with_a_proportional_force(pressed: tuple) -> None:
    sim, wall, res0 = pressed
    fy = 1e-3
    free = sim.solve_tensions(np.zeros((1, 3)), tip(fy), obstacles=(replace(wall, friction=0.0),))
    one, two = (
        sim.solve_tensions(np.zeros((1, 3)), tip(f), obstacles=(wall,), previous_contact=res0)
        for f in (fy, 2 * fy)
    )
    dy1 = one.tip_position_m[1] - res0.tip_position_m[1]
    dy2 = two.tip_position_m[1] - res0.tip_position_m[1]
    # stuck: far less motion than without friction, below the slip lag, and friction carries
    # most of the load; the force is ∝ the displacement (to the law's x(2 − x), x = δ/δ_s)
    assert 0 < dy1 < 0.5 * (free.tip_position_m[1] - res0.tip_position_m[1])
    assert dy2 < 0.1 * SLIP
    assert -one.contacts[0].tangential_force_N[1] > 0.5 * fy
    assert dy2 / dy1 == pytest.approx(2.0, rel=0.05)
    t1, t2 = (-r.contacts[0].tangential_force_N[1] for r in (one, two))
    assert t2 / t1 == pytest.approx(2.0, rel=0.05)
    # per node, the documented law on the reported lag and normal force
    c = one.contacts[0]
    on = touching(c)
    lag = np.linalg.norm((one.positions_m - res0.positions_m)[on][:, 1:], axis=1) / SLIP
    ratio = np.linalg.norm(c.tangential_force_density_N_m[on], axis=1) / (
        MU * np.linalg.norm(c.normal_force_density_N_m[on], axis=1)
    )
    assert np.all(ratio < 1.0) and ratio == pytest.approx(lag * (2.0 - lag), rel=SOLVER)


def test_slide_in_steps_saturates_repeats_and_keeps_a_hysteresis(pressed: tuple) -> None:
    sim, wall, res = pressed
    for fy in np.linspace(0.01, 0.1, 10):  # a slow push: each step moves a little
        res = sim.solve_tensions(np.zeros((1, 3)), tip(fy), obstacles=(wall,),
                                 previous_contact=res)  # fmt: skip
    c = res.contacts[0]
    on = touching(c)
    ratio = np.linalg.norm(c.tangential_force_density_N_m[on], axis=1) / (
        MU * np.linalg.norm(c.normal_force_density_N_m[on], axis=1)
    )
    assert ratio == pytest.approx(np.ones(on.sum()), rel=SOLVER)  # Coulomb, not step-size bound
    again = sim.solve_tensions(np.zeros((1, 3)), tip(0.1), obstacles=(wall,),
                               previous_contact=res)  # fmt: skip
    assert np.allclose(again.positions_m, res.positions_m, rtol=0, atol=1e-9 * SLIP)
    # unloaded, the rod springs back only until the (reversed) friction holds it
    back = sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(wall,),
                              previous_contact=res)  # fmt: skip
    assert 0 < back.tip_position_m[1] < res.tip_position_m[1]
    assert back.contacts[0].tangential_force_N[1] > 0
    assert back.force_N[0, 1] == pytest.approx(
        back.contacts[0].tangential_force_N[1], rel=0, abs=SOLVER * PUSH
    )


def test_previous_contact_on_another_grid_is_interpolated(pressed: tuple) -> None:
    sim, wall, res0 = pressed
    ref = sim.solve_tensions(np.zeros((1, 3)), tip(0.1), obstacles=(wall,), previous_contact=res0)
    extra = (*tip(0.1), PointLoad(0, 0.37))  # a zero load: one more node at σ = 0.37
    res = sim.solve_tensions(np.zeros((1, 3)), extra, obstacles=(wall,), previous_contact=res0)
    assert res.s_m.size == res0.s_m.size + 1
    assert res.tip_position_m == pytest.approx(ref.tip_position_m, abs=1e-6 * SLIP)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"friction": -0.1}, r"obstacle\[0\]\.friction"),
        ({"friction": float("nan")}, r"obstacle\[0\]\.friction"),
        ({"slip_m": 0.0}, r"obstacle\[0\]\.slip_m"),
    ],
)
def test_bad_friction_parameters_are_named(pressed: tuple, change: dict, match: str) -> None:
    sim, wall, _ = pressed
    with pytest.raises(ValueError, match=match):
        sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(replace(wall, **change),))


def test_bad_previous_contact_is_rejected(robot3: Robot, pressed: tuple) -> None:
    sim, wall, res0 = pressed
    with pytest.raises(ValueError, match="previous_contact: expected a SimResult"):
        sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(wall,),
                           previous_contact=res0.positions_m)  # fmt: skip
    bad = ContactState(res0.s_m, res0.positions_m[:-1])
    with pytest.raises(ValueError, match="previous_contact: anchors"):
        sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(wall,), previous_contact=bad)
    other = Simulator(robot3).solve_joints(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="previous_contact: a rod of length"):
        sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(wall,), previous_contact=other)


def test_friction_with_disk_tendon_paths_is_refused(robot1: Robot, pressed: tuple) -> None:
    _, wall, res0 = pressed
    sim = Simulator(robot1, SimOptions(tendon_path="disks"))
    with pytest.raises(ValueError, match="obstacle friction: supported with tendon_path"):
        sim.solve_tensions(np.zeros((1, 3)), tip(0.0), obstacles=(wall,), previous_contact=res0)


SCENE = """name = "t"
[start]
q_deg = [[0, 0]]
[[obstacles]]
type = "plane"
point_mm = [1.0, 0, 0]
normal = [-1, 0, 0]
"""


def test_scene_friction_key_reaches_the_obstacle(robot1: Robot) -> None:
    from cathsense.runtime.scene import parse_scene

    assert parse_scene(SCENE, robot1).obstacles[0].shape.friction == 0.0
    sc = parse_scene(SCENE + "friction = 0.25\n", robot1)
    assert sc.obstacles[0].shape.friction == 0.25 and sc.to_dict()["obstacles"][0]["friction"]


def test_scene_negative_friction_names_file_line_and_field(robot1: Robot) -> None:
    from cathsense.runtime.scene import SceneFileError, parse_scene

    with pytest.raises(SceneFileError, match=r"<s>:8: obstacles\[1\]\.friction: must be >= 0"):
        parse_scene(SCENE + "friction = -0.1\n", robot1, "<s>")
