"""Runner: rest enforcement, checklist, deterministic resume; plant and operator models."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cathsense.kinematics import arc_points, forward, uv_from_q
from cathsense.robot import load_robot
from cathsense.runtime.plants import QuasiStaticPlant as RuntimeQuasiStaticPlant
from cathsense.runtime.scene import contact_loads, penetration
from cathsense.statics import QuasiStaticModel
from cathsense.study.definition import Scene, parse_study
from cathsense.study.operator import Cue, OperatorParams, SimulatedOperator
from cathsense.study.plant import RuntimePlant, runtime_scene, truth_torque
from cathsense.study.runner import (
    ChecklistRefusedError,
    RestRefusedError,
    apply_master,
    run_subject,
    stage_plan,
)
from cathsense.study.store import StudyStore
from tests.study.conftest import small_text
from tests.tolerances import EXACT

ROBOT = load_robot("article-3unit")


class Exp:
    name = "test"

    def __init__(self, confirm: bool = True) -> None:
        self.answer = confirm

    def info(self, message: str) -> None:
        pass

    def confirm(self, message: str) -> bool:
        return self.answer

    def tlx(self, subject: str, condition: str) -> dict[str, float] | None:
        return {"mental": 40.0}


class WallClock:
    def __init__(self) -> None:
        self.now = 1_000_000.0

    def __call__(self) -> float:
        return self.now


def _setup(
    tmp_path: Path, count: int = 1, training: int = 0, timeout_s: float = 30.0
) -> tuple[Any, StudyStore]:
    text = small_text(count, training, timeout_s)
    st = parse_study(text, str(tmp_path / "s.toml"), lambda _: 3)
    store = StudyStore(tmp_path / "data")
    store.init(text, st.sha256)
    return st, store


def _op() -> SimulatedOperator:
    return SimulatedOperator(OperatorParams(), "S01")


def test_rest_is_enforced_then_overridable_and_recorded(tmp_path: Path) -> None:
    st, store = _setup(tmp_path, timeout_s=0.5)  # the stages matter here, not the trials
    clock = WallClock()
    assert run_subject(st, ROBOT, store, "S01", _op(), Exp(), clock) == "rest"
    clock.now += 30 * 60.0
    with pytest.raises(RestRefusedError, match=r"30\.0 min have passed, 30\.0 min to go"):
        run_subject(st, ROBOT, store, "S01", _op(), Exp(), clock)
    assert not store.of("stage_start", subject="S01", stage=2)
    assert run_subject(st, ROBOT, store, "S01", _op(), Exp(), clock, override_rest=True) == "done"
    (ov,) = store.of("rest_override", subject="S01")
    assert ov["stage"] == 2 and ov["rest_required_min"] == 60.0
    assert math.isclose(ov["rest_elapsed_min"], 30.0, abs_tol=0.01)


def test_after_the_rest_the_next_stage_starts_without_override(tmp_path: Path) -> None:
    st, store = _setup(tmp_path, timeout_s=0.5)  # the stages matter here, not the trials
    clock = WallClock()
    run_subject(st, ROBOT, store, "S02", _op(), Exp(), clock)
    clock.now += 61 * 60.0
    assert run_subject(st, ROBOT, store, "S02", _op(), Exp(), clock) == "done"
    assert not store.of("rest_override")
    conds = [r["condition"] for r in store.of("stage_start", subject="S02")]
    assert conds == ["vibrotactile", "torque"]  # S02's row of the Latin square
    assert [r["raw"] for r in store.of("tlx", subject="S02")] == [{"mental": 40.0}] * 2


def test_unconfirmed_masking_refuses_the_stage(tmp_path: Path) -> None:
    st, store = _setup(tmp_path)
    with pytest.raises(ChecklistRefusedError, match="white noise"):
        run_subject(st, ROBOT, store, "S01", _op(), Exp(confirm=False), WallClock())
    assert store.records() == []


def test_resume_after_interruption_gives_the_same_trials(tmp_path: Path) -> None:
    # 2 stages × (1 training + 1 recorded): the crash after the training trial lands mid
    # stage 1
    st, store = _setup(tmp_path / "a", count=1, training=1)
    run_subject(st, ROBOT, store, "S01", _op(), Exp(), WallClock(), override_rest=True)
    st2, store2 = _setup(tmp_path / "b", count=1, training=1)
    calls = {"n": 0}

    def crash(rec: dict[str, Any]) -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise KeyboardInterrupt  # the session dies after its first (training) trial

    with pytest.raises(KeyboardInterrupt):
        run_subject(st2, ROBOT, store2, "S01", _op(), Exp(), WallClock(), True, crash)
    assert len(store2.of("trial")) == 1 and store2.of("trial")[0]["training"]
    assert not store2.of("stage_end")
    run_subject(st2, ROBOT, StudyStore(store2.folder), "S01", _op(), Exp(), WallClock(), True)
    keys = ("stage", "trial", "scene", "seed", "completion_time_s", "max_torque_truth_Nmm")
    a = [tuple(r[k] for k in keys) for r in store.of("trial")]
    b = [tuple(r[k] for k in keys) for r in StudyStore(store2.folder).of("trial")]
    assert a == b and len(a) == 4
    for r in StudyStore(store2.folder).of("trial"):
        log = store2.folder / r["log"]
        assert hashlib.sha256(log.read_bytes()).hexdigest() == r["log_sha256"]


def test_stage_plan_is_training_then_each_scene_count_times(tmp_path: Path) -> None:
    st, _ = _setup(tmp_path, count=3, training=2)
    plan = stage_plan(st, "S01", "torque")
    assert [p.training for p in plan] == [True, True, False, False, False]
    assert [p.index for p in plan] == list(range(5))
    assert plan == stage_plan(st, "S01", "torque")


def _sphere_scene(q_deg: list[list[float]], depth_mm: float, normal_deg: float = 0.0) -> Any:
    sc = Scene("t", 3, tuple(map(tuple, q_deg)), 0.8, normal_deg, depth_mm, 0.5, 8.0, 1)
    return runtime_scene(sc, ROBOT)


def test_contact_search_and_truth_torque_on_a_straight_unit() -> None:
    """The one contact search (runtime.scene.contact_loads) against the closed form: a
    sphere d deep at σ of straight unit 3 pushes k·d along its normal; truth = σL·k·d."""
    q = np.zeros((3, 2))
    k, d, sigma = 500.0, 3e-3, 0.8
    rs = _sphere_scene([[0.0, 0.0]] * 3, d * 1e3)
    r_rod = 0.5 * max(u.backbone_diameter for u in ROBOT.units)
    loads = contact_loads(ROBOT, q, rs.obstacles, np.linspace(0.0, 1.0, 17), r_rod)
    (ld,) = loads
    # the deepest point from a parabola through a 17-sample grid: σ within 1e-3
    assert ld.unit == 2 and math.isclose(ld.sigma, sigma, abs_tol=1e-3)
    np.testing.assert_allclose(ld.force, [k * d, 0.0, 0.0], atol=1e-2)
    tq = truth_torque(ROBOT, q, loads)
    # force k·d along +x at height σL above o_2: moment (0, σL·k·d, 0)
    np.testing.assert_allclose(tq[2], [0.0, sigma * 0.04 * k * d, 0.0], rtol=2e-3, atol=1e-5)
    # the runtime's plant searches with the same function
    plant = RuntimeQuasiStaticPlant(ROBOT, rs)
    (same,) = plant.contacts(q)
    assert (same.unit, same.sigma) == (ld.unit, ld.sigma)
    np.testing.assert_array_equal(same.force, ld.force)


def test_runtime_plant_holds_the_set_point_in_free_space_and_yields_in_contact() -> None:
    q = np.radians([[0.0, 20.0], [0.0, 20.0], [90.0, 30.0]])
    free = RuntimePlant(ROBOT, _sphere_scene([[0.0, 0.0]] * 3, 3.0)).step(q)  # sphere elsewhere
    assert not free.in_contact
    np.testing.assert_allclose(free.q, q, atol=1e-5)
    np.testing.assert_allclose(
        free.tensions, QuasiStaticModel(ROBOT).tensions(free.q), rtol=1e-3, atol=1e-3
    )
    rs = _sphere_scene(np.degrees(q).tolist(), 4.0)
    out = RuntimePlant(ROBOT, rs).step(q)
    assert out.in_contact
    # the motors hold angles and the cables stretch: the contact pushes the robot back,
    # so the contact is shallower than the 4 mm at the set-point
    r_rod = 0.5 * max(u.backbone_diameter for u in ROBOT.units)
    (ob,) = rs.obstacles
    p = arc_points(ROBOT, out.q, 2, [0.8])[0, :3, 3][None]
    depth, _ = penetration(ob, p, r_rod)
    assert 0 < depth[0] < 4e-3
    np.testing.assert_allclose(
        out.tensions, QuasiStaticModel(ROBOT).tensions(out.q, out.truth_loads), atol=1e-3
    )


def test_master_rotation_maps_to_joint_variables() -> None:
    q = np.zeros((3, 2))
    frames = forward(ROBOT, q)
    q2 = apply_master(ROBOT, q, 2, np.array([0.0, 0.01, 0.0]), frames)
    np.testing.assert_allclose(uv_from_q(q2)[2], [0.01, 0.0], atol=EXACT)
    q3 = apply_master(ROBOT, q, 2, np.array([-0.01, 0.0, 0.3]), frames)  # z is dropped
    np.testing.assert_allclose(uv_from_q(q3)[2], [0.0, 0.01], atol=EXACT)
    big = apply_master(ROBOT, q, 0, np.array([0.0, 10.0, 0.0]), frames)
    assert math.isclose(big[0, 1], ROBOT.beta_max[0], rel_tol=EXACT)


def test_operator_reacts_late_and_ends_after_quiet_period() -> None:
    p = OperatorParams(reaction_s=0.3, confirm_s=1.0, tremor_rad_s=0.0)
    op = SimulatedOperator(p)
    op.begin_trial("torque", 1)
    dt = 0.02
    tau = np.array([0.0, -0.02, 0.0])  # the master renders −k·N with N = +y
    moved_at = ended_at = None
    for k in range(200):
        t = k * dt
        cue = Cue(t, master_torque_Nm=tau if t < 1.0 else np.zeros(3))
        a = op.step(cue, dt)
        intended = a.master_delta_rad[1] - 0.0
        if moved_at is None and intended > 0:
            moved_at = t
        if a.end:
            ended_at = t
            break
    assert moved_at is not None and moved_at >= 0.3 - 1e-9
    # feedback stops at 1.0 s; perceived 0.3 s later; end after a further confirm_s
    assert ended_at is not None and math.isclose(ended_at, 1.0 + 0.3 + 1.0, abs_tol=dt + 1e-9)


def test_rendered_torque_displaces_the_master_by_tau_over_hand_stiffness() -> None:
    p = OperatorParams(reaction_s=10.0, hand_stiffness_Nm_per_rad=2.0, tremor_rad_s=0.0)
    op = SimulatedOperator(p)
    op.begin_trial("torque", 2)
    tau = np.array([0.04, 0.0, 0.0])
    total = np.zeros(3)
    for k in range(100):  # 2 s ≫ hand_tau_s; reaction delay keeps intent at zero
        total += op.step(Cue(k * 0.02, master_torque_Nm=tau), 0.02).master_delta_rad
    np.testing.assert_allclose(total, tau / 2.0, rtol=1e-6)
    # the same torque never moves the master in the vibrotactile condition (no channel)
    op.begin_trial("vibrotactile", 2)
    assert np.all(op.step(Cue(0.0), 0.02).master_delta_rad == 0.0)
