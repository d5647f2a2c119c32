"""The estimator's nonlinear rod model and its solves: closed forms, the reference, round trips."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from cathsense._kernels.mean import point_pose
from cathsense.estimation import ContactEstimate, ContactEstimator, EstimatorConfig, dM_noise_std
from cathsense.estimation.rod_model import RodModel, RodSolveError
from cathsense.estimation.rod_solve import refine_estimate, solve_force, solve_moment
from cathsense.kinematics import forward, uv_from_q
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot
from cathsense.sim import PointLoad as SimLoad
from cathsense.sim import SimOptions, Simulator
from cathsense.statics import QuasiStaticModel, driving_moments
from cathsense.statics.loads import PointLoad
from tests.tolerances import SOLVER

FloatArray = NDArray[np.float64]
NMM = 1e-3  # N·m per N·mm

# A 1e-3 N force on a straight 40 mm unit bends it by ~5e-4 rad; the mean form's σ/2 is
# exact for the undeformed rod, and the geometric nonlinearity enters at second order in
# the deflection (measured 1.2e-9 relative at σ = 1). 1e-6 leaves three decades of margin.
SMALL_FORCE_REL = 1e-6
# Piecewise-constant strain with 2-point Gauss averaging converges at second order in the
# element length: 8 vs 32 elements per unit differ by 5.0e-4 of |ΔM| on the
# (45°, 45°), 30 N·mm bending-plane moment case.
MESH_REL = 1e-3
# Rod model against the Cosserat reference (extensible, shear, continuous cables): measured
# 3.9e-4 (cables hold) and 5.8e-4 (end-disk hold) of |ΔM| at 8 elements per unit.
REFERENCE_REL = 5e-3
# The LM round trip is noise-free and stops on a 1e-9 relative step or where its progress
# falls below 1e-4 of χ² (with the 1 mN noise below: ~0.01 of a standard error): 1e-6 is
# ample.
ROUND_TRIP_REL = 1e-6


def _own_free(model: RodModel, q: FloatArray) -> FloatArray:
    """Every unit's own free-space driving moment M_i = λ_i − λ_(i+1) (N, 2)."""
    lam = model.free_carried(q)
    own = lam.copy()
    own[:-1] -= lam[1:]
    return own


def _random_q(rng: np.random.Generator, robot: Robot) -> FloatArray:
    n = robot.n_units
    q = np.empty((n, 2))
    q[:, 0] = rng.uniform(-math.pi, math.pi, n)
    q[:, 1] = rng.uniform(0.05, 0.9 * robot.beta_max)
    return q


def _free_tensions(robot: Robot, q: FloatArray) -> FloatArray:
    return QuasiStaticModel(robot).tensions(q, [])


def _rel(a: FloatArray, b: FloatArray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@settings(derandomize=True, max_examples=6, deadline=None)
@given(st.integers(0, 2**31), st.booleans())
def test_free_space_is_exactly_constant_curvature(
    robot1: Robot, robot3: Robot, seed: int, three: bool
) -> None:
    """No loads: λ = K b / L, the disk poses are forward(q), and nothing twists."""
    robot = robot3 if three else robot1
    q = _random_q(np.random.default_rng(seed), robot)
    model = RodModel(robot)
    state = model.solve(q, _free_tensions(robot, q), [])
    free = model.free_carried(q)
    np.testing.assert_allclose(
        state.carried_Nm, free, rtol=SOLVER, atol=SOLVER * float(np.abs(free).max())
    )
    np.testing.assert_allclose(state.T_0_i, forward(robot, q), rtol=0.0, atol=SOLVER)
    np.testing.assert_allclose(state.twist_rad, 0.0, rtol=0.0, atol=SOLVER)


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_pure_moment_about_bending_axis_keeps_the_arc_circular(robot1: Robot, alpha: float) -> None:
    """Planar single unit, end-disk moment about the bending axis: ΔM = −[N]_⊥ exactly.

    K κ = λ + mean(Rᵀ m_ext) (eq. 17 in the code's convention), and Rᵀ N = N for N along
    the bending axis, so every element keeps κ = β/L and λ drops by exactly N.
    """
    q = np.array([[alpha, math.radians(30.0)]])
    n_local = 20 * NMM * np.array([-math.sin(alpha), math.cos(alpha)])
    N = np.array([n_local[0], n_local[1], 0.0])  # the base frame {0} is the identity
    model = RodModel(robot1)
    state = model.solve(q, _free_tensions(robot1, q), [PointLoad(0, 1.0, moment=N)])
    dM = state.moments_Nm - _own_free(model, q)
    np.testing.assert_allclose(dM[0], -n_local, rtol=SOLVER, atol=SOLVER * 20 * NMM)
    # still the circular arc: the end disk where constant curvature puts it, no twist,
    # every element at the unit's curvature (z = [u_0 … u_(ne−1), λ], 3 per element)
    np.testing.assert_allclose(state.T_0_i, forward(robot1, q), rtol=0.0, atol=SOLVER)
    np.testing.assert_allclose(state.twist_rad, 0.0, rtol=0.0, atol=SOLVER)
    ne = model.n
    u = state.z[: 3 * ne].reshape(ne, 3)
    kappa = q[0, 1] / robot1.lengths[0]
    expect = kappa * np.array([-math.sin(alpha), math.cos(alpha), 0.0])
    np.testing.assert_allclose(u, np.tile(expect, (ne, 1)), rtol=0.0, atol=SOLVER * kappa)


@pytest.mark.parametrize("tension_N", [0.0, 10.0])
def test_pure_torsion_on_straight_unit_is_closed_form(robot1: Robot, tension_N: float) -> None:
    """Straight unit, moment M_z at the end disk: twist = M_z L / (G J + Σ_j T_j r²)."""
    q = np.zeros((1, 2))
    Mz = 10 * NMM
    unit = robot1.units[0]
    tensions = np.full((1, 3), tension_N)
    model = RodModel(robot1)
    state = model.solve(q, tensions, [PointLoad(0, 1.0, moment=[0.0, 0.0, Mz])])
    stiff = unit.torsional_stiffness + 3 * tension_N * unit.hole_radius**2
    expect = Mz * unit.length / stiff
    assert state.twist_rad[0] == pytest.approx(expect, rel=SOLVER)
    # torsion is the backbone's alone: the cables carry no bending moment
    np.testing.assert_allclose(state.moments_Nm, 0.0, rtol=0.0, atol=SOLVER * Mz)
    if tension_N > 0:  # the cable term is large enough to matter at this tolerance
        assert abs(expect - Mz * unit.length / unit.torsional_stiffness) > 1e-3 * expect


@pytest.mark.parametrize("sigma", [0.25, 0.5, 1.0])
def test_small_point_force_reads_sigma_half_of_base_torque(robot1: Robot, sigma: float) -> None:
    """Straight unit, small perpendicular force at σ: ΔM = −(σ/2)·(torque about o_0)_⊥."""
    q = np.zeros((1, 2))
    f = 1e-3
    L = float(robot1.lengths[0])
    F = np.array([f, 0.0, 0.0])
    torque = np.cross([0.0, 0.0, sigma * L], F)  # about o_0
    model = RodModel(robot1)
    state = model.solve(q, _free_tensions(robot1, q), [PointLoad(0, sigma, force=F)])
    dM = state.moments_Nm[0] - _own_free(model, q)[0]
    assert np.linalg.norm(dM) / np.linalg.norm(torque) == pytest.approx(
        sigma / 2, rel=SMALL_FORCE_REL
    )
    np.testing.assert_allclose(
        dM, -sigma / 2 * torque[:2], rtol=0.0, atol=SMALL_FORCE_REL * float(np.linalg.norm(dM))
    )


def test_mesh_convergence_out_of_plane_moment(robot1: Robot) -> None:
    """(45°, 45°), 30 N·mm in the bending plane: 8 and 32 elements per unit agree, h² rate."""
    q = np.radians([[45.0, 45.0]])
    a = q[0, 0]
    N = 30 * NMM * np.array([math.cos(a), math.sin(a), 0.0])
    T = _free_tensions(robot1, q)
    dM = {}
    for n in (8, 16, 32):
        model = RodModel(robot1, elements_per_unit=n)
        dM[n] = model.solve(q, T, [PointLoad(0, 1.0, moment=N)]).moments_Nm - _own_free(model, q)
    assert _rel(dM[8], dM[32]) < MESH_REL
    # second order: halving the element length quarters the change
    ratio = np.linalg.norm(dM[8] - dM[16]) / np.linalg.norm(dM[16] - dM[32])
    assert 3.5 < ratio < 4.5


def test_holds_agree_without_torsion_and_differ_with_it(robot1: Robot) -> None:
    """In-plane force on a planar unit: both holds give the same ΔM; with twist they do not."""
    cables, disk = RodModel(robot1, hold="cables"), RodModel(robot1, hold="end-disk")
    q = np.array([[0.0, math.radians(30.0)]])
    T = _free_tensions(robot1, q)
    load = PointLoad(0, 0.7, force=[0.3, 0.0, 0.1])  # in the x–z bending plane
    a, b = cables.solve(q, T, [load]), disk.solve(q, T, [load])
    scale = float(np.abs(a.moments_Nm).max())
    np.testing.assert_allclose(b.moments_Nm, a.moments_Nm, rtol=SOLVER, atol=SOLVER * scale)
    np.testing.assert_allclose([a.twist_rad, b.twist_rad], 0.0, rtol=0.0, atol=SOLVER)

    q = np.radians([[45.0, 45.0]])
    T = _free_tensions(robot1, q)
    N = 30 * NMM * np.array([math.cos(q[0, 0]), math.sin(q[0, 0]), 0.0])
    load = PointLoad(0, 1.0, moment=N)
    a, b = cables.solve(q, T, [load]), disk.solve(q, T, [load])
    assert abs(a.twist_rad[0]) > 0.1  # a real twist
    dMa = a.moments_Nm - _own_free(cables, q)
    dMb = b.moments_Nm - _own_free(disk, q)
    assert _rel(dMb, dMa) > 0.01


@pytest.mark.parametrize("hold", ["cables", "end-disk"])
def test_rod_model_matches_reference(robot1: Robot, hold: str) -> None:
    """(45°, 45°), 35 N·mm between bending axis and plane: ΔM within 0.5 % of the reference.

    The reference (Cosserat rod) holds the cables (solve_cables_held) or the end disks
    (solve_joints); the rod model is told the same hold and the reference's tensions.
    """
    q = np.radians([[45.0, 45.0]])
    a = q[0, 0]
    axis = np.array([-math.sin(a), math.cos(a), 0.0])
    plane = np.array([math.cos(a), math.sin(a), 0.0])
    N = 35 * NMM * (axis + plane) / math.sqrt(2.0)  # frame {0} is the base: R = I
    sim = Simulator(robot1, SimOptions())
    ref_load = (SimLoad(0, 1.0, moment=N),)
    if hold == "cables":
        free, loaded = solve_cables_held(sim, q), solve_cables_held(sim, q, ref_load)
    else:
        free, loaded = sim.solve_joints(q), sim.solve_joints(q, loads=ref_load)
    dM_ref = driving_moments(robot1, loaded.tensions_N) - driving_moments(robot1, free.tensions_N)
    model = RodModel(robot1, hold=hold)
    state = model.solve(q, loaded.tensions_N, [PointLoad(0, 1.0, moment=N)])
    dM = state.moments_Nm - _own_free(model, q)
    assert _rel(dM, dM_ref) < REFERENCE_REL


@settings(derandomize=True, max_examples=5, deadline=None)
@given(st.integers(0, 2), st.floats(0.0, 2 * math.pi), st.floats(0.0, 2 * math.pi))
def test_solve_moment_and_force_round_trip(
    robot3: Robot, c: int, moment_angle: float, force_angle: float
) -> None:
    """ΔM generated by the rod model itself: solve_moment and solve_force recover the load.

    Moment ⊥ z_(c−1) at unit c's end disk; force normal to the unloaded arc at σ = 0.6 of
    unit 3 (c = 2), started from σ0 = 0.5 and a rotated, shrunk force.
    """
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])  # curved out of one plane
    T = _free_tensions(robot3, q)
    model = RodModel(robot3)
    std = dM_noise_std(robot3, 1e-3)
    free = _own_free(model, q)
    frames = forward(robot3, q)
    turn = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])

    n = 20 * NMM * np.array([math.cos(moment_angle), math.sin(moment_angle)])
    R = frames[c, :3, :2]
    N = R @ n
    dM = model.solve(q, T, [PointLoad(c, 1.0, moment=N)]).moments_Nm - free
    mom = solve_moment(model, q, T, dM, c, std, R @ (0.8 * turn @ n))
    assert mom.converged
    np.testing.assert_allclose(mom.torque_base, N, rtol=0.0, atol=ROUND_TRIP_REL * 20 * NMM)
    np.testing.assert_allclose(mom.force_base, 0.0)

    cf, sigma = 2, 0.6
    pose = np.empty((4, 4))
    point_pose(frames, np.ascontiguousarray(uv_from_q(q)), robot3.lengths, cf, sigma, pose)
    f = 0.3 * np.array([math.cos(force_angle), math.sin(force_angle)])
    F = pose[:3, :2] @ f
    dM = model.solve(q, T, [PointLoad(cf, sigma, force=F)]).moments_Nm - free
    point_pose(frames, np.ascontiguousarray(uv_from_q(q)), robot3.lengths, cf, 0.5, pose)
    fo = solve_force(model, q, T, dM, cf, std, pose[:3, :2] @ (0.8 * turn @ f), 0.5)
    assert fo.converged
    np.testing.assert_allclose(fo.force_base, F, rtol=0.0, atol=ROUND_TRIP_REL * 0.3)
    assert fo.sigma == pytest.approx(sigma, abs=ROUND_TRIP_REL)


def _assert_same_estimate(a: ContactEstimate, b: ContactEstimate) -> None:
    for fld in dataclasses.fields(ContactEstimate):
        x, y = getattr(a, fld.name), getattr(b, fld.name)
        if isinstance(y, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=fld.name)
        else:
            assert x == y, fld.name


def test_bad_input_and_absurd_load(robot1: Robot) -> None:
    """Bad hold / mesh are ValueErrors; a 100 N·m moment fails the rod solve and
    refine_estimate then returns the linear estimate unchanged, with no NaN."""
    with pytest.raises(ValueError, match="hold"):
        RodModel(robot1, hold="nope")
    with pytest.raises(ValueError, match="elements_per_unit"):
        RodModel(robot1, elements_per_unit=1)

    q = np.radians([[45.0, 45.0]])
    N = 100.0 * np.array([math.cos(q[0, 0]), math.sin(q[0, 0]), 0.0])
    load = PointLoad(0, 1.0, moment=N)
    model = RodModel(robot1)
    T = QuasiStaticModel(robot1).tensions(q, [load])  # synthetic, linear model
    with pytest.raises(RodSolveError):
        model.solve(q, T, [load])
    lin = ContactEstimator(robot1, EstimatorConfig(debounce=1), model="linear").update(q, T)
    assert lin.contact_unit == 1 and lin.valid
    out = refine_estimate(model, lin, q, T, dM_noise_std(robot1, 0.05))
    _assert_same_estimate(out, lin)
    assert np.all(np.isfinite(out.torque_base)) and np.all(np.isfinite(out.torque_local))


def test_refine_without_contact_is_unchanged(robot3: Robot) -> None:
    """A no-contact estimate (contact_unit 0) comes back from refine_estimate as it went in."""
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T = _free_tensions(robot3, q)
    est = ContactEstimator(robot3, EstimatorConfig(debounce=1), model="linear").update(q, T)
    assert est.contact_unit == 0
    out = refine_estimate(RodModel(robot3), est, q, T, dM_noise_std(robot3, 0.05))
    _assert_same_estimate(out, est)


def test_a_hypothesis_that_cannot_fit_stops_on_its_progress(robot3: Robot) -> None:
    """A point force solved as a pure moment (cost ≫ dof): the LM stops at its best fit on
    its progress, converged. Its parameters are then known to ~1 % of their standard error
    scaled by √(cost/dof), which for a misfit this large is wide (the torque moved 3 %
    against the 26-iteration solve)."""
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T = _free_tensions(robot3, q)
    model = RodModel(robot3)
    frames = forward(robot3, q)
    F = 1.2 * frames[2, :3, 0] + 0.4 * frames[2, :3, 2]  # with a component along the arc
    dM = model.solve(q, T, [PointLoad(2, 0.4, force=F)]).moments_Nm - _own_free(model, q)
    std = dM_noise_std(robot3, 1e-3)
    mom = solve_moment(model, q, T, dM, 2, std, np.cross(frames[2, :3, 2], F) * 0.02)
    assert mom.cost > 1e3 * 4  # 2(c+1) − 2 = 4 dof: it does not fit
    # 26 iterations with the step and relative-cost rules alone
    assert mom.converged and mom.iterations <= 15
    # it stopped at the hypothesis' minimum to its χ² tolerance (1e-4 of the reduced χ²):
    # solves started a little off it find none lower by more than that
    R = frames[2, :3, :2]
    for d in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        n = R.T @ mom.torque_base + 1e-3 * np.linalg.norm(mom.torque_base) * np.array(d)
        worse = solve_moment(model, q, T, dM, 2, std, R @ n)
        assert worse.cost >= mom.cost * (1 - 1e-4)
