"""The one rendering policy (render.policy) and the glove's presence floor."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.estimation import ContactEstimate, ContactEstimator, EstimatorConfig
from cathsense.kinematics import arc_points, forward
from cathsense.render import ALL_OFF, RenderSettings, RenderState, UnitTorque, step
from cathsense.render.layout import motor_channel
from cathsense.render.policy import (
    BLEND_REL_STD,
    BOUND_FACTOR,
    render_torque,
    render_torques,
    with_presence_floor,
)
from cathsense.render.vibrotactile import presence_channel, presence_level_Nmm
from cathsense.robot import load_robot
from cathsense.statics import PointLoad, QuasiStaticModel, driving_moments
from tests.tolerances import EXACT

R3 = load_robot("article-3unit")
DT = 0.001


def _est(unit: int, art: list[float], origin: list[float] | None) -> ContactEstimate:
    n = R3.n_units
    return ContactEstimate(
        0.0,
        True,
        np.zeros((n, 2)),
        np.zeros(n),
        np.zeros(n, dtype=bool),
        contact_unit=unit,
        torque_base=np.array(art),
        observable=origin is not None,
        torque_origin_base=None if origin is None else np.array(origin),
    )


def test_policy_kinds() -> None:
    obs = render_torque(_est(3, [0.01, 0, 0], [0.03, 0.01, 0]))
    assert obs.kind == "observable" and obs.unit == 3
    np.testing.assert_array_equal(obs.torque_base_Nm, [0.03, 0.01, 0])
    b = render_torque(_est(1, [0.01, -0.02, 0], None))
    assert b.kind == "bound" and b.is_bound
    np.testing.assert_allclose(b.torque_base_Nm, [0.02, -0.04, 0], atol=EXACT)
    art = render_torque(_est(1, [0.01, -0.02, 0], None), conservative=False)
    assert art.kind == "article"
    np.testing.assert_array_equal(art.torque_base_Nm, [0.01, -0.02, 0])
    none = render_torque(_est(0, [0, 0, 0], None))
    assert none.kind == "none" and not none.torque_base_Nm.any()
    bad = render_torque(_est(2, [math.nan, 0, 0], None))  # never passes a NaN on
    assert bad.kind == "none" and np.all(np.isfinite(bad.torque_base_Nm))


@pytest.mark.parametrize("sigma", [0.3, 0.6, 1.0])
def test_bound_on_unit_1_never_exceeds_a_point_contact_and_is_exact_at_the_tip(
    sigma: float,
) -> None:
    """A point force on straight unit 1 (quasi-static model, independent closed-form
    torque F·σL about o_0): the rendered bound is (σ)·truth, i.e. exact at σ = 1."""
    q = np.zeros((3, 2))
    F = np.array([2.0, 0.0, 0.0])
    T = QuasiStaticModel(R3).tensions(q, [PointLoad(0, sigma, force=F)])
    est = ContactEstimator(R3, EstimatorConfig(debounce=1))
    e = est.update(q, T)
    r = render_torque(e)
    assert e.contact_unit == 1 and r.kind == "bound"
    truth = np.cross([0.0, 0.0, sigma * R3.lengths[0]], F)
    np.testing.assert_allclose(r.torque_base_Nm, sigma * truth, rtol=1e-6, atol=1e-9)


def test_bound_of_a_pure_end_moment_is_twice_it() -> None:
    q = np.zeros((3, 2))
    N = np.array([0.0, 0.02, 0.0])
    T = QuasiStaticModel(R3).tensions(q, [PointLoad(0, 1.0, moment=N)])
    r = render_torque(ContactEstimator(R3, EstimatorConfig(debounce=1)).update(q, T))
    np.testing.assert_allclose(r.torque_base_Nm, BOUND_FACTOR * N, rtol=1e-6, atol=1e-9)


def test_batch_kinds_match_the_streaming_policy() -> None:
    class B:
        t_s = np.zeros(4)
        contact_unit = np.array([0, 1, 3, 3])
        observable = np.array([False, False, True, False])
        torque_base = np.array([[0, 0, 0], [0.01, 0, 0], [0.0, 0.01, 0], [0.0, 0.01, 0]])
        torque_origin_base = np.array([[np.nan] * 3, [np.nan] * 3, [0.0, 0.03, 0], [0.0, 0.03, 0]])
        contact_s = np.array([np.nan, np.nan, 0.5, 0.5])
        contact_s_std = np.array([np.nan, np.nan, 0.01, 0.075])  # the last: halfway

    tq, kinds = render_torques(B())
    assert kinds == ["none", "bound", "observable", "blend"]
    np.testing.assert_allclose(
        tq, [[0, 0, 0], [0.02, 0, 0], [0, 0.03, 0], [0, 0.025, 0]], atol=EXACT
    )


@pytest.mark.parametrize("conservative", [True, False])
def test_undetermined_point_blends_continuously_into_the_bound(conservative: bool) -> None:
    """σ's relative std across the blend band: the observable torque at its start, the
    bound (or the article's torque) at its end, linear and continuous in between."""
    lo, hi = BLEND_REL_STD
    art, origin = np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.04, 0.0])
    other = (BOUND_FACTOR if conservative else 1.0) * art
    rels = np.linspace(lo - 0.05, hi + 0.05, 41)
    got = []
    for rel in rels:
        e = replace(
            _est(3, list(art), list(origin)), observable=False, contact_s=0.5,
            contact_s_std=0.5 * rel,
        )  # fmt: skip
        r = render_torque(e, conservative)
        w = min(max((hi - rel) / (hi - lo), 0.0), 1.0)
        assert r.kind == ("blend" if rel < hi else "bound" if conservative else "article")
        np.testing.assert_allclose(r.torque_base_Nm, w * origin + (1 - w) * other, atol=EXACT)
        got.append(r.torque_base_Nm)
    steps = np.linalg.norm(np.diff(got, axis=0), axis=1)
    assert steps.max() <= 1.01 * np.linalg.norm(origin - other) * (rels[1] - rels[0]) / (hi - lo)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(
    st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3),
    st.floats(0.0, 0.05),
)
def test_master_presence_floor_keeps_direction_and_never_lowers(
    v: list[float], floor: float
) -> None:
    tq, u = with_presence_floor(np.array(v), floor)
    n0, n1 = float(np.linalg.norm(v)), float(np.linalg.norm(tq))
    assert n1 >= min(floor, n0) - EXACT and n1 >= floor - 1e-12
    assert math.isclose(float(np.linalg.norm(u)), 1.0, rel_tol=1e-9)
    if n0 >= 1e-9:
        np.testing.assert_allclose(tq / n1, np.array(v) / n0, atol=1e-9)
    if n0 >= floor:
        np.testing.assert_array_equal(tq, v)


def test_master_presence_floor_of_a_tiny_torque_keeps_the_last_direction() -> None:
    tq, _ = with_presence_floor(np.zeros(3), 0.01, np.array([0.0, -1.0, 0.0]))
    np.testing.assert_allclose(tq, [0.0, -0.01, 0.0], atol=EXACT)


# --- the glove's presence floor ---------------------------------------------------------


def _presence_ok(cmd: object, settings: RenderSettings, ch: int) -> bool:
    from cathsense.render.vibrotactile import _code_motor

    f, a = _code_motor(presence_level_Nmm(settings, ch), ch, settings, False)
    return cmd.amplitude[ch] >= a and cmd.frequency_Hz[ch] >= f  # type: ignore[attr-defined]


@pytest.mark.parametrize("profile", ["voice-coil", "ERM", "LRA"])
def test_a_sub_threshold_contact_is_rendered_at_the_presence_level(profile: str) -> None:
    from cathsense.render import get_profile

    s = RenderSettings(profile=get_profile(profile), unit_cue=False)
    # 1 N·mm along −y: below the 5 N·mm threshold, rendered at 7.5 N·mm on thumb_root
    state, cmd = step(s, RenderState(), [UnitTorque(2, np.array([0.0002, -0.001, 0.0]))], 0.0)
    ch = motor_channel(1, False)
    assert cmd.active == tuple(c == ch for c in range(6))
    assert _presence_ok(cmd, s, ch)
    # without the floor the same contact is not felt
    off = RenderSettings(profile=get_profile(profile), unit_cue=False, presence=False)
    weak = [UnitTorque(2, np.array([0.0, -0.001, 0.0]))]
    assert step(off, RenderState(), weak, 0.0)[1] == ALL_OFF
    # a torque above the level is rendered as the mapping says
    big = np.array([0.0, -0.04, 0.0])
    from cathsense.render import render_torque as glove_map

    assert step(s, RenderState(), [UnitTorque(2, big)], 0.0)[1] == glove_map(big, s)
    # a zero torque (the solve failed) keeps the last direction shown
    state, cmd0 = step(s, state, [UnitTorque(2, np.zeros(3))], DT)
    assert cmd0.active == tuple(c == ch for c in range(6))


def test_presence_channel_default_and_dominant_axis() -> None:
    assert presence_channel(np.zeros(3), None) == 0
    assert presence_channel(np.zeros(3), 5) == 5
    assert presence_channel(np.array([0.001, 0.0, -0.003]), None) == motor_channel(2, False)


def test_presence_margin_must_be_positive() -> None:
    with pytest.raises(ValueError, match="presence_margin_Nmm"):
        RenderSettings(presence_margin_Nmm=0.0)


def _fading_run(unit_cue: bool) -> dict[str, object]:
    """A point force on unit 3 (σ = 0.8) fading linearly to zero over 3 s at 1 kHz, then
    0.5 s without load: quasi-static-model tensions with 0.05 N reading noise, streaming
    estimator, the one policy, the glove's renderer."""
    rng = np.random.default_rng(4)
    q = np.radians([[0.0, 20.0], [0.0, 20.0], [90.0, 30.0]])
    model = QuasiStaticModel(R3)
    frames = forward(R3, q)
    pose = arc_points(R3, q, 2, [0.8], frames)[0]
    n = pose[:3, :3] @ np.array([1.0, 0.0, 0.0])  # normal to the backbone there
    cfg = EstimatorConfig(tension_noise_N=0.05)
    est = ContactEstimator(R3, cfg)
    s = RenderSettings(unit_cue=unit_cue)
    state = RenderState()
    t_fade, t_end = 3.0, 3.5
    F0 = 1.0
    sig_std = R3.hole_radii * 0.05 * math.sqrt(1.5)
    M_free = driving_moments(R3, model.tensions(q))
    rows = []
    for k in range(int(t_end / DT)):
        t = k * DT
        F = F0 * max(0.0, 1.0 - t / t_fade)
        loads = [PointLoad(2, 0.8, force=F * n)] if F > 0 else []
        T_true = model.tensions(q, loads)
        dM_true = driving_moments(R3, T_true) - M_free
        chi2_true = float(np.max(np.sum((dM_true / sig_std[:, None]) ** 2, axis=1)))
        T = np.maximum(T_true + rng.normal(0.0, 0.05, T_true.shape), 0.0)
        e = est.update(q, T, t)
        r = render_torque(e)
        units = [UnitTorque(e.contact_unit, r.torque_base_Nm)] if e.contact_unit else []
        state, cmd = step(s, state, units, t)
        rows.append((t, F, chi2_true, e.contact_unit, cmd, state))
    return {"rows": rows, "cfg": cfg, "settings": s}


def test_a_slowly_fading_contact_is_felt_until_the_estimator_releases_it() -> None:
    run = _fading_run(unit_cue=False)
    rows, cfg, s = run["rows"], run["cfg"], run["settings"]
    assert isinstance(cfg, EstimatorConfig) and isinstance(s, RenderSettings)
    in_contact = [r for r in rows if r[3]]  # type: ignore[index]
    assert in_contact
    for t, _, _, _, cmd, state in in_contact:  # type: ignore[misc]
        ch = state.presence_channel
        assert ch is not None and _presence_ok(cmd, s, ch), t
    # the release: the first sample without a contact after the contact phase
    first = rows.index(in_contact[0])  # type: ignore[arg-type]
    k_rel = next(k for k in range(first, len(rows)) if not rows[k][3])  # type: ignore[index]
    t_rel = rows[k_rel][0]  # type: ignore[index]
    for t, _, _, unit, cmd, _ in rows[k_rel:]:  # type: ignore[misc]
        if t >= t_rel + 0.020:
            assert unit == 0 and cmd == ALL_OFF, t  # off, and no contact comes back
    assert rows[k_rel][4] == ALL_OFF  # type: ignore[index]
    # the estimator's release is right: a clearly detectable contact (noise-free χ² above
    # twice the entry level) is never dropped, and one below the release level is let go
    # within 50 ms
    chi2 = np.array([r[2] for r in rows])  # type: ignore[index]
    k_clear = int(np.max(np.nonzero(chi2 > 2.0 * cfg.chi2_on)[0]))
    assert all(rows[k][3] for k in range(first, k_clear + 1))  # type: ignore[index]
    k_low = int(np.min(np.nonzero(chi2 < cfg.chi2_on * cfg.release_ratio)[0]))
    assert k_rel <= k_low + int(0.050 / DT)
    # and the torque it still carried then is small against the start (< 5 %)
    assert rows[k_rel][1] < 0.05  # type: ignore[index]


def test_with_the_unit_cue_the_only_gaps_in_contact_are_the_cue_pauses() -> None:
    run = _fading_run(unit_cue=True)
    rows, s = run["rows"], run["settings"]
    assert isinstance(s, RenderSettings)
    longest = gap = 0.0
    for _, _, _, unit, cmd, _ in rows:  # type: ignore[misc]
        if unit and cmd == ALL_OFF:
            gap += DT
            longest = max(longest, gap)
        else:
            gap = 0.0
    assert 0 < longest <= s.cue_off_s + s.cue_gap_s + 1.5 * DT


def test_a_reported_unit_that_flickers_between_neighbours_is_not_cued_again() -> None:
    """The estimator's unit flips 2 ↔ 3 every 10 ms (a contact near the joint): after the
    first cue the glove stays on; without contact for longer than cue_memory_s, a unit
    is cued again."""
    s = RenderSettings()
    state = RenderState()
    off_after_cue = 0
    t_cue = s.cue_duration_s(3) + s.cue_duration_s(2)
    for k in range(1500):
        t = k * DT
        unit = 2 if (k // 10) % 2 == 0 else 3
        state, cmd = step(s, state, [UnitTorque(unit, np.array([0.02, 0.0, 0.0]))], t)
        if t > t_cue and cmd == ALL_OFF:
            off_after_cue += 1
    assert off_after_cue == 0
    # contact gone for longer than the memory, then back: cued again (pauses appear)
    state, _ = step(s, state, [], 1.5)
    pauses = 0
    for k in range(int(s.cue_duration_s(2) / DT)):
        t = 1.5 + s.cue_memory_s + 0.01 + k * DT
        state, cmd = step(s, state, [UnitTorque(2, np.array([0.02, 0.0, 0.0]))], t)
        pauses += cmd == ALL_OFF
    assert pauses > 0
