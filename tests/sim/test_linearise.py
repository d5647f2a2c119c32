"""The linearised rod as observation model: FD of full solves, the §4 reference numbers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.estimation.observation import ObservationModel
from cathsense.robot import Robot, load_robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.sim.linearise import CosseratObservationModel, linearise
from tests.tolerances import FD_REL

ROBOT3 = load_robot("article-3unit")
SIM3 = Simulator(ROBOT3, SimOptions(tol=1e-13))


@settings(max_examples=4, deadline=None, derandomize=True)
@given(
    q=st.lists(st.tuples(st.floats(0.0, 6.28), st.floats(0.0, 0.8)), min_size=3, max_size=3),
    unit=st.integers(0, 2),
    sigma=st.floats(0.05, 1.0),
)
def test_sensitivity_matches_finite_differences(
    q: list[tuple[float, float]], unit: int, sigma: float
) -> None:
    q_arr = np.array(q)
    lin = linearise(SIM3, q_arr)
    S = lin.sensitivity(unit, sigma)
    eps, lever = 1e-4, 0.04  # moments scaled by a lever arm so all columns are comparable
    fd = np.empty((3, 2, 6))
    for c in range(6):
        e = np.zeros(6)
        e[c] = eps

        def solve(sgn: float, e: np.ndarray = e) -> np.ndarray:
            load = PointLoad(unit, sigma, force=sgn * e[:3], moment=sgn * lever * e[3:])
            return SIM3.solve_joints(q_arr, (load,)).M_Nm

        fd[:, :, c] = (solve(1.0) - solve(-1.0)) / (2 * eps)
    an = np.concatenate([S.dM_dF, lever * S.dM_dN], axis=2)
    # relative to the sensitivity's scale (a column that is zero by symmetry reads FD noise)
    assert np.max(np.abs(an - fd)) <= FD_REL * np.max(np.abs(fd))


def test_observation_model_interface() -> None:
    model = CosseratObservationModel(ROBOT3)
    assert isinstance(model, ObservationModel)
    S = model.sensitivity(np.radians([[0, 20], [90, 10], [0, 30]]), 1, 0.5)
    assert S.dM_dF.shape == (3, 2, 3) and S.dM_dN.shape == (3, 2, 3)
    assert np.allclose(S.dM_dF[2], 0.0) and np.allclose(S.dM_dN[2], 0.0)  # distal unit blind


@pytest.mark.parametrize("sigma", [1.0, 0.5])
def test_point_force_reads_half_sigma_of_base_torque(robot1: Robot, sigma: float) -> None:
    """PHYSICS.md §4: straight unit, ⊥ force at σ, joints held → |ΔM| = σ/2 |τ_base|."""
    sim = Simulator(robot1, SimOptions(steps_per_unit=48))
    base = sim.solve_joints(np.zeros((1, 2)))
    res = sim.solve_joints(
        np.zeros((1, 2)), (PointLoad(0, sigma, force=np.array([0.0, 0.05, 0.0])),)
    )
    ratio = np.linalg.norm(res.M_Nm - base.M_Nm) / np.linalg.norm(
        res.loads[0].torque_about_unit_base_Nm[0]
    )
    assert ratio == pytest.approx(sigma / 2, rel=1e-4)


def test_out_of_plane_moment_reads_torsion_aware_ratio(robot1: Robot) -> None:
    """PHYSICS.md §4b: moment ⊥ z in the bending plane at β = 30°: the reference rod read
    0.896, the non-twisting mean form sin β/β = 0.955; torsion lowers the reading."""
    lin = linearise(Simulator(robot1, SimOptions(steps_per_unit=48)), np.radians([[0.0, 30.0]]))
    read = -lin.sensitivity(0, 1.0).dM_dN[0] @ np.array([1.0, 0.0, 0.0])
    assert read[0] == pytest.approx(0.896, abs=0.005)
    assert read[0] < np.sin(np.pi / 6) / (np.pi / 6) - 0.05
