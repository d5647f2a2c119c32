"""Study definitions: the built-in file, counterbalancing, and one test per bad-input class."""

from __future__ import annotations

import itertools
import re
from importlib import resources

import pytest

from cathsense.study.definition import (
    StudyFileError,
    balanced_latin_square,
    check_subject_id,
    load_study,
    parse_study,
)
from tests.study.conftest import small_text


def _units(_: str) -> int:
    return 3


def test_builtin_study_loads_with_24_subjects_and_3_recorded_trials() -> None:
    path = resources.files("cathsense.study") / "builtin" / "disengage.toml"
    st = load_study(str(path))
    assert st.subjects == tuple(f"S{k:02d}" for k in range(1, 25))
    assert st.conditions == ("torque", "vibrotactile")
    assert st.recorded_trials == 3
    assert st.rest_min == 60.0
    assert st.release_debounce == 10
    assert st.balanced


def test_release_debounce_is_read_and_checked() -> None:
    text = small_text().replace("[[scenes]]", "[estimator]\nrelease_debounce = 4\n[[scenes]]", 1)
    assert parse_study(text, "s.toml").release_debounce == 4
    bad = text.replace("release_debounce = 4", "release_debounce = 0")
    line = bad.splitlines().index("release_debounce = 0") + 1
    with pytest.raises(StudyFileError, match=rf"s\.toml:{line}: estimator\.release_debounce"):
        parse_study(bad, "s.toml")


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_latin_square_is_balanced(n: int) -> None:
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for pos in range(n):  # every condition equally often in every position
        counts = [sum(r[pos] == c for r in rows) for c in range(n)]
        assert len(set(counts)) == 1
    # first-order carryover: every ordered pair adjacent equally often
    pairs = [(r[k], r[k + 1]) for r in rows for k in range(n - 1)]
    counts = [pairs.count(p) for p in itertools.permutations(range(n), 2)]
    assert len(set(counts)) <= 1


def test_orders_alternate_over_subjects() -> None:
    st = parse_study(small_text(), "s.toml", _units)
    assert st.order("S01") == ("torque", "vibrotactile")
    assert st.order("S02") == ("vibrotactile", "torque")
    with pytest.raises(ValueError, match="S99"):
        st.order("S99")


def test_count_generates_pseudonymous_ids() -> None:
    text = small_text().replace('ids = ["S01", "S02"]', "count = 3")
    assert parse_study(text, "s.toml").subjects == ("S01", "S02", "S03")


@pytest.mark.parametrize(
    "sid, fragment",
    [("Anna Meier", "pseudonymous"), ("a.meier@uni.de", "e-mail"), ("s01", "pseudonymous")],
)
def test_subject_ids_that_look_like_names_are_rejected(sid: str, fragment: str) -> None:
    problem = check_subject_id(sid)
    assert problem is not None and fragment in problem
    text = small_text().replace('"S02"', f'"{sid}"')
    with pytest.raises(StudyFileError, match=r"s\.toml:5: subjects\.ids: entry 2"):
        parse_study(text, "s.toml")


def test_unknown_key_names_file_line_and_field() -> None:
    text = small_text().replace("depth_mm = 4.0", "depth_mm = 4.0\ndepht_mm = 3.0")
    with pytest.raises(StudyFileError) as exc:
        parse_study(text, "s.toml")
    line = text.splitlines().index("depht_mm = 3.0") + 1
    assert str(exc.value).startswith(f"s.toml:{line}: scenes[1].depht_mm: unknown key")


def test_out_of_range_value_names_its_line() -> None:
    text = small_text().replace("depth_mm = 4.0", "depth_mm = -1.0")
    line = text.splitlines().index("depth_mm = -1.0") + 1
    with pytest.raises(
        StudyFileError, match=rf"^s\.toml:{line}: scenes\[1\]\.depth_mm: must be > 0"
    ):
        parse_study(text, "s.toml")


def test_wrong_number_of_units_is_rejected() -> None:
    text = small_text().replace("[[0.0, 20.0], [0.0, 20.0], [90.0, 30.0]]", "[[0.0, 20.0]]")
    with pytest.raises(StudyFileError, match="1 units given, the robot has 3"):
        parse_study(text, "s.toml", _units)


def test_unknown_condition_is_rejected() -> None:
    text = small_text().replace("rest_min", 'conditions = ["torque", "audio"]\nrest_min')
    with pytest.raises(StudyFileError, match="unknown condition 'audio'"):
        parse_study(text, "s.toml")


def test_missing_scenes_and_subjects_are_rejected() -> None:
    with pytest.raises(StudyFileError, match="subjects"):
        parse_study('name = "x"\n', "s.toml")
    with pytest.raises(StudyFileError, match="scenes"):
        parse_study('name = "x"\n[subjects]\ncount = 2\n', "s.toml")


def test_depth_beyond_obstacle_radius_is_rejected() -> None:
    text = small_text().replace("depth_mm = 4.0", "depth_mm = 9.0")
    with pytest.raises(StudyFileError, match="smaller than obstacle_radius_mm"):
        parse_study(text, "s.toml")


def test_invalid_toml_names_the_line() -> None:
    with pytest.raises(StudyFileError, match=r"^s\.toml:2: invalid TOML"):
        parse_study('name = "x"\nseed = = 3\n', "s.toml")


def test_bool_where_number_expected() -> None:
    text = small_text().replace("rest_min = 60.0", "rest_min = true")
    with pytest.raises(StudyFileError, match=re.escape("protocol.rest_min: expected a number")):
        parse_study(text, "s.toml")
