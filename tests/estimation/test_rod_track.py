"""The default estimator: rod-model hypotheses tracked sample to sample (issue 15).

The contact data come from the Cosserat reference simulator with the cable lengths held
(``solve_cables_held``), at a few load levels, interpolated in between to make a slow
1 kHz sequence; the baseline is the reference's own free moments (a perfect
calibration), so the estimator sees what a calibrated robot would.
"""

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from cathsense.estimation import ContactEstimator, EstimatorConfig
from cathsense.estimation.dm_noise import dM_cov
from cathsense.kinematics import arc_points
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot, load_robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.statics import PointLoad as StaticLoad
from cathsense.statics import QuasiStaticModel, driving_moments

Vec = NDArray[np.float64]
R3 = load_robot("article-3unit")
Q = np.radians([[0.0, 30.0], [90.0, 30.0], [0.0, 35.0]])
NMM = 1e-3


class Levels:
    """Reference tensions of a force on unit 3 at ``LEVELS`` of its magnitude."""

    def __init__(self, robot: Robot, sigma: float, force_N: float, levels: Vec) -> None:
        sim = Simulator(robot, SimOptions())
        E = arc_points(robot, Q, 2, [sigma])[0, :3, :2]
        d = E @ np.array([math.cos(1.0), math.sin(1.0)])  # out of the bending plane
        self.levels = levels
        self.free_M = driving_moments(robot, solve_cables_held(sim, Q).tensions_N)
        self.T = np.array(
            [
                solve_cables_held(sim, Q, (PointLoad(2, sigma, force=f * force_N * d),)).tensions_N
                for f in levels
            ]
        )

    def tensions(self, f: float) -> Vec:
        """Tensions (3, 3) at load fraction f, interpolated between the levels."""
        out = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                out[i, j] = np.interp(f, self.levels, self.T[:, i, j])
        return out

    def estimator(self, **kw: object) -> ContactEstimator:
        return ContactEstimator(
            R3,
            EstimatorConfig(),
            baseline="calibrated",
            calibration=lambda q: self.free_M,
            **kw,  # type: ignore[arg-type]
        )


@pytest.fixture(scope="module")
def press() -> Levels:
    """A 1.2 N force at σ = 0.6 of unit 3 (torque about o_2 ≈ 30 N·mm)."""
    return Levels(R3, 0.6, 1.2, np.linspace(0.0, 1.0, 5))


def _within(a: Vec, b: Vec) -> bool:
    """|a − b| within 1 % of |b| or 0.3 N·mm, whichever is larger (issue 15's bound)."""
    return float(np.linalg.norm(a - b)) <= max(0.01 * float(np.linalg.norm(b)), 0.3 * NMM)


RAMP = np.concatenate([np.zeros(5), np.linspace(0.0, 1.0, 200), np.linspace(1.0, 0.4, 60)])


def _follows_converged(press: Levels, live: ContactEstimator, same_status: bool) -> int:
    """Runs ``live`` (its ``background()`` after each update, as the loop) beside a fully
    converged rod solve of the same samples on RAMP; from 20 ticks after the contact is
    reported every tick within issue 15's bound, the point observable in both. Returns the
    ticks checked. ``same_status``: the two report the same model status at every tick."""
    conv = press.estimator(converge=True)
    first, checked = None, 0
    for k, f in enumerate(RAMP):
        T = press.tensions(float(f))
        a, b = live.update(Q, T, k * 1e-3), conv.update(Q, T, k * 1e-3)
        live.background()
        assert a.contact_unit == b.contact_unit
        assert not same_status or a.model_status == b.model_status
        if a.contact_unit != 3:
            assert first is None, "contact lost on a rising load"
            continue
        first = k if first is None else first
        if k < first + 20:
            continue
        assert a.model_status == "rod" and a.observable and b.observable
        assert a.torque_origin_base is not None and b.torque_origin_base is not None
        assert _within(a.torque_base, b.torque_base), k
        assert _within(a.torque_origin_base, b.torque_origin_base), k
        checked += 1
    return checked


def test_tracked_follows_converged_on_a_ramp(press: Levels) -> None:
    """Every tick's tracked estimate (Jacobians built in the tick), 20 ticks after the
    contact is reported, within issue 15's bound of a fully converged rod solve."""
    assert _follows_converged(press, press.estimator(rod_background=False), True) > 200


@pytest.mark.parametrize("defer", [False, True])
def test_builds_over_ticks_in_the_tick_or_deferred_follow_converged(
    press: Levels, defer: bool
) -> None:
    """The loop's path: Jacobians built in slices over ticks, in ``update`` or (deferred)
    in ``background`` after it; within the bound as above, and the deferred build is as
    fresh as the in-tick one (installs happen; no fallback)."""
    live = press.estimator()
    live.defer_background = defer
    assert live.defer_background == defer
    assert _follows_converged(press, live, False) > 200
    assert live._rod is not None and live._rod.stats["refreshes"] >= 2
    assert live._rod.failures == 0


# a rise, a hold, then the load 25 % higher from one sample to the next
STEP_AT = 105
STEP = np.concatenate([np.zeros(5), np.linspace(0.0, 0.6, 60), np.full(40, 0.6), np.full(40, 0.75)])


def test_a_step_in_the_data_is_followed_without_a_jacobian_built_in_the_tick(
    press: Levels,
) -> None:
    """A load that jumps by 25 % in one sample (as a plant's answer or a drive observer's
    estimate steps): the loop's tracker follows on its old Jacobian, with S brought to the
    new state and two more steps (no rescue: a Jacobian built in the tick costs ~1 ms), and
    is within issue 15's bound of a converged solve from the second tick after the step."""
    live = press.estimator()
    live.defer_background = True
    conv = press.estimator(converge=True)
    for k, f in enumerate(STEP):
        T = press.tensions(float(f))
        a, b = live.update(Q, T, k * 1e-3), conv.update(Q, T, k * 1e-3)
        live.background()
        if k >= STEP_AT + 1:
            assert a.contact_unit == b.contact_unit == 3 and a.model_status == "rod"
            assert a.torque_origin_base is not None and b.torque_origin_base is not None
            assert _within(a.torque_base, b.torque_base), k
            assert _within(a.torque_origin_base, b.torque_origin_base), k
    assert live._rod is not None
    assert live._rod.stats["rescues"] == 0 and live._rod.failures == 0


def _misfit(T: Vec) -> Vec:
    """Tensions no load of the hypothesis fits exactly (a misfit χ² of tens, as a moving
    robot's drive observer gives): where σ is weakly determined, a chord step's fixed point
    then depends on S being current at it."""
    out = T.copy()
    out[0, 0] += 0.25
    out[1, 1] -= 0.25
    return out


def test_converged_and_tracked_follow_sigma_jumping_between_samples(press: Levels) -> None:
    """A held contact, then the point jumping between σ = 0.6 and 0.9 from one sample to
    the next, on samples that no load fits exactly. The converged solve from the last
    sample's solution is the one from the linear start, and converging again moves
    nothing (it stopped up to 0.08 short in σ where a round's steps had left the point at
    which S was refined; and the pure-moment hypothesis, far from such data, oscillated
    for 60 rounds and fell back). The loop's tracker is within issue 15's bound of it on
    every jump."""
    far = Levels(R3, 0.9, 1.2, np.array([0.0, 1.0]))
    samples = [_misfit(press.tensions(1.0)), _misfit(far.tensions(1.0))]
    live, conv = press.estimator(), press.estimator(converge=True)
    live.defer_background = True
    for k in range(50):
        T = samples[0] if k < 30 else samples[k % 2]
        a, b = live.update(Q, T, k * 1e-3), conv.update(Q, T, k * 1e-3)
        live.background()
        if k < 20:
            continue
        assert b.contact_unit == 3 and b.model_status == "rod" and b.contact_s is not None
        assert a.model_status == "rod"
        assert a.torque_origin_base is not None and b.torque_origin_base is not None
        assert _within(a.torque_base, b.torque_base), k
        assert _within(a.torque_origin_base, b.torque_origin_base), k
        if k in (30, 31, 45):
            cold = press.estimator(converge=True)
            for _ in range(2):  # reported on the second sample: from the linear start
                c = cold.update(Q, T)
            again = conv.update(Q, T, k * 1e-3)
            assert c.contact_s is not None and again.contact_s is not None
            assert abs(b.contact_s - c.contact_s) < 1e-3, k
            assert abs(b.contact_s - again.contact_s) < 1e-3, k
            dt = float(np.linalg.norm(b.torque_base - again.torque_base))
            assert dt < 1e-3 * float(np.linalg.norm(b.torque_base)), k


def test_converged_estimate_matches_the_reference(press: Levels) -> None:
    """At a reference level itself: torque about o_2 within 1 % of the reference's, and
    the point within 0.01 of the unit; the linear estimate is far off (torsion)."""
    sim = Simulator(R3, SimOptions())
    E = arc_points(R3, Q, 2, [0.6])[0, :3, :2]
    load = PointLoad(2, 0.6, force=1.2 * E @ np.array([math.cos(1.0), math.sin(1.0)]))
    truth = solve_cables_held(sim, Q, (load,)).loads[0].torque_about_unit_base_Nm[2]
    T = press.tensions(1.0)
    est, est_lin = press.estimator(converge=True), press.estimator(model="linear")
    for _ in range(2):  # the debounce: reported on the second sample
        e, lin = est.update(Q, T), est_lin.update(Q, T)
    assert e.contact_unit == 3 and e.model_status == "rod"
    assert e.torque_origin_base is not None and e.contact_s is not None
    assert float(np.linalg.norm(e.torque_origin_base - truth)) < 0.01 * float(np.linalg.norm(truth))
    assert abs(e.contact_s - 0.6) < 0.01
    assert lin.torque_origin_base is not None and lin.model_status == "linear"
    assert float(np.linalg.norm(lin.torque_origin_base - truth)) > 0.03 * float(
        np.linalg.norm(truth)
    )


def test_fading_contact_keeps_its_unit_until_release() -> None:
    """A force near the base of unit 3 (σ = 0.25, out of plane, twisting) changes unit 2
    more than unit 3: as it fades, the linear test loses unit 3 first and reports unit 2
    for a while; the rod-model fit keeps unit 3 until the contact is released."""
    fade = Levels(R3, 0.25, 1.5, np.linspace(0.0, 1.0, 4))
    ramp = np.concatenate([np.linspace(1.0, 0.0, 400), np.zeros(5)])
    units: dict[str, list[int]] = {}
    for name, est in (
        ("rod", fade.estimator(rod_background=False)),
        ("linear", fade.estimator(model="linear")),
    ):
        units[name] = [est.update(Q, fade.tensions(float(f))).contact_unit for f in ramp]
    for name, seq in units.items():
        assert seq[1] == 3 and seq[-1] == 0, name
    assert 2 in units["linear"]  # the linear test's wrong unit while fading
    rod = units["rod"]
    last3 = max(k for k, u in enumerate(rod) if u == 3)
    assert set(rod[1 : last3 + 1]) == {3} and set(rod[last3 + 1 :]) == {0}


def test_failed_rod_solve_falls_back_and_says_so(robot1: Robot) -> None:
    """A load far outside the model's range (100 N·m on one unit): finite values, the
    linear estimate's, and model_status says so; tracking and converged alike."""
    q = np.radians([[45.0, 45.0]])
    N = 100.0 * np.array([math.cos(q[0, 0]), math.sin(q[0, 0]), 0.0])
    T = QuasiStaticModel(robot1).tensions(q, [StaticLoad(0, 1.0, moment=N)])
    lin = ContactEstimator(robot1, EstimatorConfig(debounce=1), model="linear").update(q, T)
    for kw in ({"rod_background": False}, {"converge": True}):
        est = ContactEstimator(robot1, EstimatorConfig(debounce=1), **kw)  # type: ignore[arg-type]
        for _ in range(3):
            e = est.update(q, T)
            assert e.contact_unit == 1 and e.valid
            assert e.model_status == "rod-fallback-linear"
            assert np.all(np.isfinite(e.torque_base)) and np.all(np.isfinite(e.torque_local))
            np.testing.assert_array_equal(e.torque_base, lin.torque_base)
    # the loop's default: the first sample steps on the zero-load Jacobian while the full
    # one is built over the next ticks; where neither gives a solution, the linear values
    # stand in (as the onset's while the build goes on), then as the fallback's
    est = ContactEstimator(robot1, EstimatorConfig(debounce=1))
    seen = []
    for _ in range(200):
        e = est.update(q, T)
        seen.append(e.model_status)
        np.testing.assert_array_equal(e.torque_base, lin.torque_base)
        if e.model_status == "rod-fallback-linear":
            break
    assert seen[-1] == "rod-fallback-linear"
    assert set(seen) <= {"rod-onset-linear", "rod-fallback-linear"}


def test_tension_std_replaces_the_configured_noise(robot3: Robot) -> None:
    """χ² scales as 1/σ²; equal per-cable std reproduces the configured test exactly; a
    wrong shape is an error naming the argument; a NaN std makes the sample invalid."""
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T = QuasiStaticModel(robot3).tensions(q, [StaticLoad(1, 1.0, moment=np.array([0, 0.01, 0]))])
    cfg = EstimatorConfig(tension_noise_N=0.05, debounce=1)
    base = ContactEstimator(robot3, cfg).update(q, T)
    same = ContactEstimator(robot3, cfg).update(q, T, tension_std_N=np.full((3, 3), 0.05))
    np.testing.assert_allclose(same.chi2, base.chi2, rtol=1e-12)
    wide = ContactEstimator(robot3, cfg).update(q, T, tension_std_N=np.full((3, 3), 0.2))
    np.testing.assert_allclose(wide.chi2, base.chi2 / 16.0, rtol=1e-12)
    # one noisy cable on unit 2 only: unit 2's ΔM covariance widens along that cable's
    # direction (its full 2 × 2, dm_noise), the others' χ² stay
    sd = np.full((3, 3), 0.05)
    sd[1, 0] = 1.0
    one = ContactEstimator(robot3, cfg).update(q, T, tension_std_N=sd)
    np.testing.assert_allclose(one.chi2[[0, 2]], base.chi2[[0, 2]], rtol=1e-12)
    C = dM_cov(robot3, sd)[1]
    d = one.dM[1]
    np.testing.assert_allclose(one.chi2[1], d @ np.linalg.solve(C, d), rtol=1e-9)
    assert one.chi2[1] < base.chi2[1]
    with pytest.raises(ValueError, match="tension_std_N"):
        ContactEstimator(robot3, cfg).update(q, T, tension_std_N=np.ones((3, 2)))
    est = ContactEstimator(robot3, cfg)
    est.update(q, T)
    bad = sd.copy()
    bad[0, 0] = np.nan
    assert not est.update(q, T, tension_std_N=bad).valid


def test_reset_forgets_the_tracked_contact(press: Levels) -> None:
    """After reset() the next sample starts again from the linear estimate (onset)."""
    est = press.estimator(rod_background=False)
    for f in np.linspace(0.3, 1.0, 30):
        e = est.update(Q, press.tensions(float(f)))
    est.reset()
    again = est.update(Q, press.tensions(1.0))
    assert again.contact_unit == 0  # debounce: the new contact needs a second sample
    e2 = est.update(Q, press.tensions(1.0))
    assert e2.contact_unit == 3 and e2.model_status == "rod"
    assert e.torque_origin_base is not None and e2.torque_origin_base is not None
    assert _within(e2.torque_origin_base, e.torque_origin_base)
