"""Sweep-file validation: the minimal file, defaults, and one test per bad-input class."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cathsense.sweep.spec import DEFAULTS, SweepFileError, load_sweep, parse_sweep
from tests.sweep.conftest import MINIMAL


def test_three_line_file_is_valid_with_documented_defaults(tmp_path: Path) -> None:
    path = tmp_path / "min.toml"
    path.write_text(MINIMAL)
    spec = load_sweep(path)
    assert (spec.cases, spec.seed, spec.robot.n_units) == (12, 7, 3)
    assert spec.contact_unit.values == (1.0, 2.0, 3.0)
    d = DEFAULTS[("model_error", "youngs_modulus_rel")]
    assert (spec.youngs_modulus_rel.a, spec.youngs_modulus_rel.b) == (d["low"], d["high"])
    assert spec.estimator_baseline == DEFAULTS[("estimator", "baseline")]
    assert (spec.reference_hold, spec.estimator_observation) == ("cables", "rod")
    assert spec.friction_mu.kind == "constant"
    # the joint range is capped by the robot's limit
    assert spec.beta_deg.hi == pytest.approx(math.degrees(spec.robot.beta_max.min()))


def test_every_documented_default_is_in_docs() -> None:
    doc = (Path(__file__).parents[2] / "docs" / "sweep.md").read_text()
    for table, key in DEFAULTS:
        assert key in doc, f"{table}.{key} undocumented"


@pytest.mark.parametrize("hold", ["cables", "end-disk"])
@pytest.mark.parametrize("observation", ["cc", "cosserat", "rod"])
def test_reference_hold_and_observation_are_parsed(hold: str, observation: str) -> None:
    text = MINIMAL + f"[reference]\nhold = '{hold}'\n[estimator]\nobservation = '{observation}'\n"
    spec = parse_sweep(text)
    assert (spec.reference_hold, spec.estimator_observation) == (hold, observation)


def test_issue_17_fields_are_parsed() -> None:
    text = MINIMAL + (
        "[estimator]\nbaseline = 'calibrated'\nuncertainty = 'residual'\n"
        "[contact]\nfree_fraction = 0.3\nhold_ms = 50\napproach_deg = 20.0\n"
        "approach_samples = 4\n[calibration]\nduration_s = 30.0\nrate_Hz = 4.0\nlegs = 6\n"
        "beta_min_deg = 10.0\nbeta_max_deg = 40.0\n[run]\ncases_per_robot = 5\n"
    )
    s = parse_sweep(text)
    assert (s.estimator_baseline, s.estimator_uncertainty) == ("calibrated", "residual")
    assert (s.contact_free_fraction, s.contact_hold_ms) == (0.3, 50)
    assert (s.contact_approach_deg, s.contact_approach_samples) == (20.0, 4)
    assert (s.calibration_duration_s, s.calibration_rate_Hz, s.calibration_legs) == (30.0, 4.0, 6)
    assert (s.calibration_beta_deg, s.cases_per_robot) == ((10.0, 40.0), 5)


def test_distributions_sample_within_their_bounds() -> None:
    text = MINIMAL + (
        "[contact]\nsigma = {dist = 'normal', mean = 0.9, std = 0.5}\n"
        "torque_Nmm = {dist = 'loguniform', low = 1.0, high = 100.0}\n"
        "unit = {dist = 'choice', values = [2, 3]}\n"
    )
    spec = parse_sweep(text)
    rng = np.random.default_rng(0)
    s = spec.contact_sigma.sample(rng, 2000)
    assert s.min() >= 0.05 and s.max() <= 1.0 and np.any(s == 1.0)  # clipped, not rejected
    t = spec.contact_torque_Nmm.sample(rng, 2000)
    assert t.min() >= 1.0 and t.max() <= 100.0 and np.median(t) < 30  # log-spread
    assert set(spec.contact_unit.sample(rng, 200)) == {2.0, 3.0}


@pytest.mark.parametrize(
    ("text", "where", "field"),
    [
        ("cases = 5\n", "f.toml", "robot"),  # missing robot
        ('robot = "article-3unit"\n', "f.toml", "cases"),  # missing cases
        ('robot = "no-such-robot"\ncases = 5\n', "f.toml:1", "robot"),
        ('robot = "article-3unit"\ncases = 0\n', "f.toml:2", "cases"),
        ('robot = "article-3unit"\ncases = 5\nseed = -1\n', "f.toml:3", "seed"),
        ('robot = "article-3unit"\ncases = 5\ncolour = 1\n', "f.toml:3", "colour"),
        ('robot = "article-3unit"\ncases = 5\n[noise]\nsensor = 1\n', "f.toml:4", "noise.sensor"),
        ('robot = "article-3unit"\ncases = 5\nnoise = 3\n', "f.toml:3", "noise"),
        (
            MINIMAL + "[noise]\ntension_N = {dist = 'gamma', k = 1}\n",
            "f.toml:5",
            "noise.tension_N.dist",
        ),
        (
            MINIMAL + "[noise]\ntension_N = {dist = 'uniform', low = 0.1}\n",
            "f.toml:5",
            "noise.tension_N",
        ),
        (MINIMAL + "[noise]\ntension_N = 'loud'\n", "f.toml:5", "noise.tension_N"),
        (MINIMAL + "[noise]\ntension_N = -0.1\n", "f.toml:5", "noise.tension_N"),
        (
            MINIMAL + "[joints]\nbeta_deg = {dist = 'uniform', low = 0, high = 120}\n",
            "f.toml:5",
            "joints.beta_deg.high",
        ),
        (
            MINIMAL + "[contact]\nsigma = {dist = 'uniform', low = 0.9, high = 0.5}\n",
            "f.toml:5",
            "contact.sigma.high",
        ),
        (MINIMAL + "[contact]\nunit = 4\n", "f.toml:5", "contact.unit"),
        (
            MINIMAL + "[contact]\nunit = {dist = 'uniform', low = 1, high = 3}\n",
            "f.toml:5",
            "contact.unit",
        ),
        (MINIMAL + "[contact]\nkind = 'pinch'\n", "f.toml:5", "contact.kind"),
        (MINIMAL + "[estimator]\nbaseline = 'calibrate'\n", "f.toml:5", "estimator.baseline"),
        (MINIMAL + "[estimator]\nuncertainty = 'some'\n", "f.toml:5", "estimator.uncertainty"),
        (MINIMAL + "[contact]\nfree_fraction = 1.5\n", "f.toml:5", "contact.free_fraction"),
        (MINIMAL + "[contact]\nhold_ms = 0\n", "f.toml:5", "contact.hold_ms"),
        (MINIMAL + "[run]\ncases_per_robot = 0\n", "f.toml:5", "run.cases_per_robot"),
        (
            MINIMAL + "[calibration]\nbeta_min_deg = 30.0\nbeta_max_deg = 20.0\n",
            "f.toml:6",
            "calibration.beta_max_deg",
        ),
        (MINIMAL + "[calibration]\nrate_Hz = 0.05\n", "f.toml:5", "calibration.rate_Hz"),
        (MINIMAL + "[estimator]\ntension_noise_N = 0\n", "f.toml:5", "estimator.tension_noise_N"),
        (MINIMAL + "[estimator]\nobservation = 'rods'\n", "f.toml:5", "estimator.observation"),
        (MINIMAL + "[reference]\nhold = 'joints'\n", "f.toml:5", "reference.hold"),
        (MINIMAL + "[reference]\nhold = 1\n", "f.toml:5", "reference.hold"),
        (MINIMAL + "[reference]\nholds = 'cables'\n", "f.toml:5", "reference.holds"),
        (MINIMAL + "reference = 'cables'\n", "f.toml:4", "reference"),
        (MINIMAL + "[run]\nchunk = 0\n", "f.toml:5", "run.chunk"),
        (MINIMAL + "[contact\n", "f.toml:4", "invalid TOML"),
    ],
    ids=[
        "missing-robot",
        "missing-cases",
        "unknown-robot",
        "cases-range",
        "seed-negative",
        "unknown-top-key",
        "unknown-table-key",
        "table-not-table",
        "unknown-dist",
        "dist-missing-param",
        "not-a-number",
        "constant-out-of-range",
        "beyond-joint-limit",
        "high-below-low",
        "unit-beyond-robot",
        "unit-not-discrete",
        "bad-kind",
        "bad-baseline",
        "bad-uncertainty",
        "free-fraction-range",
        "hold-zero",
        "per-robot-zero",
        "calibration-beta-order",
        "calibration-too-sparse",
        "estimator-noise-zero",
        "bad-observation",
        "bad-hold",
        "hold-not-a-string",
        "unknown-reference-key",
        "reference-not-a-table",
        "chunk-zero",
        "toml-syntax",
    ],
)
def test_bad_input_names_file_line_and_field(text: str, where: str, field: str) -> None:
    with pytest.raises(SweepFileError) as exc:
        parse_sweep(text, source="f.toml")
    msg = str(exc.value)
    assert msg.startswith(where + ":"), msg
    assert field in msg, msg


def test_unreadable_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SweepFileError, match="cannot read"):
        load_sweep(tmp_path / "absent.toml")


def test_relative_robot_path_is_taken_from_the_sweep_file(tmp_path: Path) -> None:
    from importlib import resources

    text = (resources.files("cathsense.robot") / "builtin" / "article-1unit.toml").read_text()
    (tmp_path / "mine.toml").write_text(text)
    (tmp_path / "s.toml").write_text('robot = "mine.toml"\ncases = 3\n')
    assert load_sweep(tmp_path / "s.toml").robot.n_units == 1
