"""Shared helpers: a small study definition for fast runner tests."""

from __future__ import annotations

import pytest

SMALL = """\
name = "small"
robot = "article-3unit"
seed = 3
[subjects]
ids = ["S01", "S02"]
[protocol]
rest_min = 60.0
training_trials = {training}
tlx = true
trial_timeout_s = {timeout_s!r}
[[scenes]]
name = "unit3-lateral"
contact_unit = 3
q_deg = [[0.0, 20.0], [0.0, 20.0], [90.0, 30.0]]
contact_sigma = 0.8
depth_mm = 4.0
count = {count}
"""


def small_text(count: int = 1, training: int = 0, timeout_s: float = 30.0) -> str:
    """``timeout_s``: the trials' time limit; a short one (the trials end by timeout, in a
    few dozen steps) where a test is about the session around the trials, not in them."""
    return SMALL.format(count=count, training=training, timeout_s=timeout_s)


@pytest.fixture()
def small_study_file(tmp_path):  # type: ignore[no-untyped-def]
    p = tmp_path / "small.toml"
    p.write_text(small_text(), encoding="utf-8")
    return p
