"""The estimate and glove block channels: a block round-trips what was recorded (NaN and
unset fields as None, keys outside the schema kept); older recordings, whose estimates
and glove commands are JSON, still read and export the same columns."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from cathsense.cli.main import main
from cathsense.io.blocks import BlockBuffer, BlockError, decode_block, decode_blocks, rows
from cathsense.io.mcap_schema import BLOCKS, block_descriptor_set
from cathsense.io.recording import LogReader, Recorder

EST = BLOCKS["/estimate"]
_f = st.floats(allow_nan=False, allow_infinity=False, width=64)
_f_or_nan = _f | st.just(math.nan)


def _vec(n: int, elem: Any = _f_or_nan) -> Any:
    return st.lists(elem, min_size=n, max_size=n)


@st.composite
def _estimates(draw: Any) -> tuple[int, list[dict[str, Any]]]:
    """Samples as the runtime's ``estimate_payload`` gives them (optional parts left
    out or None), N units each, some with a key outside the schema."""
    n_units = draw(st.integers(1, 4))
    out = []
    for _ in range(draw(st.integers(1, 12))):
        observable = draw(st.booleans())
        p: dict[str, Any] = {
            "contact_unit": draw(st.integers(0, n_units)),
            "valid": draw(st.booleans()),
            "torque_base_Nm": draw(_vec(3)),
            "torque_local_Nm": draw(_vec(2)),
            "dM_Nm": draw(st.lists(_vec(2), min_size=n_units, max_size=n_units)),
            "observable": observable,
            "chi2": draw(_vec(n_units)),
            "significant": draw(_vec(n_units, st.booleans())),
            "model_status": draw(
                st.sampled_from(["linear", "rod", "rod-onset-linear"]) | st.none()
            ),
            "friction_uncertain": draw(st.booleans()),
        }
        if observable:  # optional vectors: finite (all NaN reads as "not set")
            p["force_base_N"] = draw(_vec(3, _f))
            p["contact_s"] = draw(_f | st.none())
            p["contact_s_std"] = draw(_f | st.none())
            p["torque_origin_base_Nm"] = draw(_vec(3, _f))
        if draw(st.booleans()):
            p["rendered_torque_Nm"] = draw(_vec(3, _f) | st.none())
        if draw(st.booleans()):
            p["motor_sample"] = draw(st.integers(0, 2**62))
        if draw(st.booleans()):
            p["note"] = draw(st.text(max_size=5) | st.integers(-5, 5) | st.lists(_f, max_size=2))
        out.append(p)
    return n_units, out


def _as_read(v: Any) -> Any:
    """What a JSON recording read back: NaN as None (nested)."""
    if isinstance(v, list):
        return [_as_read(x) for x in v]
    return None if isinstance(v, float) and math.isnan(v) else v


@seed(18)
@settings(max_examples=200, deadline=None)
@given(_estimates())
def test_an_estimate_block_round_trips(case: tuple[int, list[dict[str, Any]]]) -> None:
    _n_units, samples = case
    buf = BlockBuffer(EST)
    for k, p in enumerate(samples):
        buf.add(0.01 * k, p)
    cols = decode_block(EST, buf.take())
    assert len(cols["t_s"]) == len(samples)
    names = {f.name for f in EST.fields} - {"n_units", "extra_json"}
    for k, (t, got) in enumerate(rows(EST, cols)):
        want = samples[k]
        assert t == 0.01 * k
        assert set(got) == names | set(want)
        for key, v in got.items():
            if key == "t_s":
                continue
            expected = want.get(key)
            if key in ("valid", "observable", "friction_uncertain"):
                expected = bool(expected)
            assert v == _as_read(expected), (k, key, v, expected)
            assert type(v) is type(_as_read(expected)), (k, key)


@seed(18)
@settings(max_examples=100, deadline=None)
@given(st.lists(_estimates(), min_size=1, max_size=4))
def test_blocks_decoded_at_once_are_the_blocks_decoded_one_by_one(
    cases: list[tuple[int, list[dict[str, Any]]]],
) -> None:
    data = []
    for k, (_n, samples) in enumerate(cases):
        buf = BlockBuffer(EST)  # (a buffer keeps its unit count)
        for i, p in enumerate(samples):
            buf.add(k + 0.01 * i, p)
        data.append(buf.take())
    got = decode_blocks(EST, data)
    if len({n for n, _ in cases}) > 1:  # blocks of different unit counts: block by block
        assert got is None
        return
    assert got is not None
    parts = [decode_block(EST, d) for d in data]
    assert list(got) == list(parts[0])
    for name, first in parts[0].items():
        if isinstance(first, list):
            assert got[name] == [x for p in parts for x in p[name]], name
            continue
        want, g = np.concatenate([p[name] for p in parts]), got[name]
        assert g.dtype == want.dtype and g.shape == want.shape, name
        assert np.array_equal(g, want, equal_nan=want.dtype.kind == "f"), name
        for idx in np.ndindex(*g.shape[1:]):  # each column contiguous (no copy to write)
            assert g[(slice(None), *idx)].flags.c_contiguous, (name, idx)
    data[-1] = data[-1][:-3]  # a cut block: the error decoding it alone gives
    with pytest.raises(BlockError) as one:
        decode_block(EST, data[-1])
    with pytest.raises(BlockError, match=str(one.value)):
        decode_blocks(EST, data)


def test_a_glove_block_round_trips_and_checks_its_widths() -> None:
    spec = BLOCKS["/glove/command"]
    buf = BlockBuffer(spec)
    buf.add(0.0, {"frequency_Hz": [40.0] * 6, "amplitude": [0.0, 1.0, 0.5, 0.0, 0.0, 0.25]})
    cols = decode_block(spec, buf.take())
    assert cols["frequency_Hz"].shape == (1, 6) and cols["amplitude"][0, 2] == 0.5
    try:
        buf.add(0.1, {"frequency_Hz": [40.0] * 5, "amplitude": [0.0] * 6})
    except ValueError as exc:
        assert "/glove/command" in str(exc) and "frequency_Hz" in str(exc)
    else:
        raise AssertionError("a 5-motor command was accepted")


def _old_recording(path: Path, n: int = 300) -> list[dict[str, Any]]:
    """A recording as written before the estimate blocks: /estimate and /glove/command
    as JSON, the motor states as blocks."""
    from mcap.writer import Writer

    est = []
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="cathsense")
        js = w.register_schema("cathsense.Estimate", "jsonschema", b"{}")
        gs = w.register_schema("cathsense.GloveCommand", "jsonschema", b"{}")
        bs = w.register_schema("cathsense.MotorStateBlock", "protobuf", block_descriptor_set())
        ce = w.register_channel("/estimate", "json", js)
        cg = w.register_channel("/glove/command", "json", gs)
        cm = w.register_channel("/robot/motor_state", "protobuf", bs)
        ms = BlockBuffer(BLOCKS["/robot/motor_state"])
        for k in range(n):
            t = k * 1e-3
            ms.add(t, {"position_rad": np.full((3, 3), 0.1 * k), "torque_Nm": np.zeros((3, 3))})
            if k % 10 == 0:
                e = {"t_s": t, "contact_unit": k // 100, "valid": True, "dM_Nm": [[0.5, k]] * 3}
                if k > 150:
                    e["force_base_N"] = [0.1, None, 0.3]
                est.append(e)
                w.add_message(ce, round(t * 1e9), json.dumps(e).encode(), round(t * 1e9))
                g = {"t_s": t, "frequency_Hz": [40.0] * 6, "amplitude": [k / n] * 6}
                w.add_message(cg, round(t * 1e9), json.dumps(g).encode(), round(t * 1e9))
        w.add_message(cm, 0, ms.take(), 0)
        w.finish()
    return est


def test_an_older_recording_with_json_estimates_reads_and_exports(tmp_path: Path) -> None:
    path = tmp_path / "old.mcap"
    est = _old_recording(path)
    log = LogReader(path)
    assert "/estimate" not in log.block_topics and "/robot/motor_state" in log.block_topics
    assert [m for _, _, m in log.messages(["/estimate"])] == est
    assert main(["log", "export", str(path), "--parquet", str(tmp_path / "out")]) is None
    table = pq.read_table(tmp_path / "out" / "estimate.parquet").to_pydict()
    assert table["dM_Nm_2_1"] == [float(e["dM_Nm"][2][1]) for e in est]
    assert table["force_base_N_1"] == [None] * len(est)
    glove = pq.read_table(tmp_path / "out" / "glove_command.parquet")
    assert glove.num_rows == len(est) and "amplitude_5" in glove.column_names


def test_the_recorder_keeps_estimates_as_blocks_with_what_the_caller_gave(
    tmp_path: Path,
) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path, threaded=False, rates_Hz={"/estimate": 100.0}) as rec:
        for k in range(100):
            payload = {"contact_unit": 2, "dM_Nm": np.full((3, 2), k), "residual": k}
            rec.estimate(k * 1e-3, payload)
    log = LogReader(path)
    assert log.channels["/estimate"].schema_name == "cathsense.EstimateBlock"
    msgs = [m for _, _, m in log.messages(["/estimate"])]
    assert len(msgs) == 10  # 100 Hz of 1 kHz
    assert [m["residual"] for m in msgs] == [round(m["t_s"] * 1e3) for m in msgs]
    r = float(msgs[1]["residual"])
    assert msgs[1]["dM_Nm"] == [[r, r]] * 3 and msgs[1]["force_base_N"] is None


def test_blocks_where_no_estimate_had_the_per_unit_fields_join_the_others(
    tmp_path: Path,
) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path, threaded=False) as rec:
        rec.estimate(0.0, {"contact_unit": 0})  # a block without dM, chi2, significant
        rec.flush()
        rec.estimate(
            0.01,
            {"contact_unit": 1, "dM_Nm": np.ones((3, 2)), "chi2": [1.0, 2.0, 3.0],
             "significant": [True, False, True]},
        )  # fmt: skip
    log = LogReader(path)
    assert log.channels["/estimate"].message_count == 2
    cols = log.columns("/estimate")
    assert cols["dM_Nm"].shape == (2, 3, 2) and np.isnan(cols["dM_Nm"][0]).all()
    assert cols["significant"].tolist() == [[False] * 3, [True, False, True]]
    first, second = (m for _, _, m in log.messages(["/estimate"]))
    assert first["dM_Nm"] is None and first["chi2"] is None
    assert second["chi2"] == [1.0, 2.0, 3.0]
