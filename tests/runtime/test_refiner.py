"""The runtime's rod-model refiner: the correction, the worker process, the loop plumbing."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.estimation import ContactEstimator, EstimatorConfig, dM_noise_std
from cathsense.estimation.rod_model import RodModel
from cathsense.estimation.rod_solve import refine_estimate
from cathsense.io.recording import LogReader
from cathsense.kinematics import forward
from cathsense.render.policy import BOUND_FACTOR
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import load_robot
from cathsense.runtime.loop import LoopConfig
from cathsense.runtime.refiner import Refiner, render_torque, similarity
from cathsense.runtime.system import build_sim_system
from cathsense.sim import PointLoad, SimOptions, Simulator
from tests.tolerances import EXACT, SOLVER

READY_S = 60.0  # a spawned worker imports numpy, numba and loads its kernels


def _wait(cond, timeout_s: float = READY_S) -> None:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout_s, "timed out"
        time.sleep(0.01)


vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
    lambda v: float(np.linalg.norm(v)) > 1e-3
)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(vec, vec)
def test_similarity_maps_src_onto_dst(src: list[float], dst: list[float]) -> None:
    a, b = np.array(src), np.array(dst)
    R, s = similarity(a, b)
    np.testing.assert_allclose(s * R @ a, b, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert math.isclose(float(np.linalg.det(R)), 1.0, abs_tol=1e-12)


def test_similarity_of_opposite_and_zero_vectors() -> None:
    a = np.array([0.3, -0.2, 0.1])
    R, s = similarity(a, -2.0 * a)
    np.testing.assert_allclose(s * R @ a, -2.0 * a, atol=EXACT)
    R0, s0 = similarity(np.zeros(3), a)
    assert s0 == 1.0 and np.array_equal(R0, np.eye(3))


def _twisting_sample():  # type: ignore[no-untyped-def]
    """A bending-plane end moment on one unit at (45°, 45°), the cables held: the linear
    estimate errs by several per cent, the rod refinement does not."""
    robot = load_robot("article-1unit")
    sim = Simulator(robot, SimOptions())
    q = np.radians(np.array([[45.0, 45.0]]))
    R = forward(robot, q)[0, :3, :3]
    a = q[0, 0]
    N = 0.035 * (R @ np.array([math.cos(a), math.sin(a), 0.0]))
    free = solve_cables_held(sim, q)
    res = solve_cables_held(sim, q, (PointLoad(0, 1.0, moment=N),))
    est = ContactEstimator(
        robot, EstimatorConfig(debounce=1, tension_noise_N=1e-3), baseline="tare"
    )
    est.tare(free.tensions_N)
    return robot, q, res.tensions_N, est.update(q, res.tensions_N), N


def test_worker_refines_like_refine_estimate_and_the_correction_applies() -> None:
    robot, q, T, e, N = _twisting_sample()
    direct = refine_estimate(RodModel(robot), e, q, T, dM_noise_std(robot, 1e-3))
    assert np.linalg.norm(e.torque_base - N) > 0.03 * np.linalg.norm(N)  # the linear miss
    ref = Refiner("article-1unit", 1e-3, max_age_s=0.5)
    try:
        _wait(lambda: (ref.poll(), ref.ready)[1])
        assert ref.submit(1.0, q, T, e)
        assert not ref.submit(1.0, q, T, e)  # busy: one request at a time
        _wait(lambda: (ref.poll(), ref.latest is not None)[1])
        lat = ref.latest
        assert lat is not None and lat.unit == 1 and lat.compute_s > 0
        np.testing.assert_allclose(lat.refined_Nm, render_torque(direct), rtol=SOLVER)
        # the live linear torque is carried onto the refined one
        corr = ref.correct(1.1, 1, render_torque(e))
        assert corr is not None
        # (c = 1: the rendering policy gives the bound, BOUND_FACTOR × the moment)
        assert np.linalg.norm(corr - BOUND_FACTOR * N) < 0.01 * BOUND_FACTOR * np.linalg.norm(N)
        # another unit, or a refinement older than max_age_s: no correction
        assert ref.correct(1.1, 2, render_torque(e)) is None
        assert ref.correct(1.6, 1, render_torque(e)) is None
        assert ref.correct(0.9, 1, render_torque(e)) is None  # from the future
    finally:
        ref.close()
    assert not ref._proc.is_alive()


def test_refine_setting_is_validated() -> None:
    with pytest.raises(ValueError, match="refine"):
        LoopConfig(refine="cosserat")
    with pytest.raises(ValueError, match="refine_max_age_s"):
        LoopConfig(refine="rod", refine_max_age_s=0.0)


def test_loop_with_refiner_renders_and_records_the_corrected_torque(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    s = build_sim_system(
        scene="disengage",
        master="web",
        realtime=False,
        record=log,
        # the loop's clock is virtual and runs ahead of the worker's wall time: a long
        # max age, so a refinement that comes back late still applies
        config=LoopConfig(refine="rod", solve_point=True, refine_max_age_s=60.0),
    )
    try:
        ref = s.runtime.refiner
        assert ref is not None
        _wait(lambda: (ref.poll(), ref.ready)[1])
        t0 = time.monotonic()
        while s.runtime.refined_ticks <= 50 and time.monotonic() - t0 < READY_S:
            s.runtime.run_for(0.02)
            time.sleep(0.02)  # wall time for the worker
        summary = s.runtime.summary()
    finally:
        s.close()
    assert summary["refine"]["refinements"] >= 1
    assert summary["refine"]["corrected_ticks"] > 0
    assert summary["fault"] is None
    assert not ref._proc.is_alive()  # closed with the system
    rendered = [
        m for _, _, m in LogReader(log).messages(["/estimate"]) if "rendered_torque_Nm" in m
    ]
    assert rendered and all(np.all(np.isfinite(m["rendered_torque_Nm"])) for m in rendered)
