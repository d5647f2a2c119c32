"""`log export`: every channel's table equals what LogReader reads, in CSV and Parquet;
the Arrow JSON path equals the per-message one; cut and damaged files."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.cli.main import main
from cathsense.devices.master import MasterInput
from cathsense.devices.robot import MotorState
from cathsense.io import mcap_scan
from cathsense.io.export import arrow_json_table, json_messages_table, json_table, write_table
from cathsense.io.mcap_scan import OP_CHANNEL, Messages, collect, records
from cathsense.io.mcap_schema import BLOCKS, EXTRA, RUNTIME_RATES_Hz
from cathsense.io.recording import LogReader, Recorder
from cathsense.robot import load_robot

ROBOT = load_robot("article-3unit")
EXPORTED_JSON = ("/master/input", "/robot/setpoint")


def _record(path: Path, n: int = 2500, **kw: Any) -> None:
    """n ticks at 1 kHz as the runtime records them (decimated estimates, Foxglove
    channels), with the shapes a real run has: faults, holds, null and missing fields."""
    rng = np.random.default_rng(7)
    with Recorder(
        path, robot=ROBOT, threaded=False, rates_Hz=RUNTIME_RATES_Hz, flush_period_s=3600, **kw
    ) as rec:
        rec.master_input(MasterInput(0.0, "joint", 2, (0.1, 0.2), None, True, False))
        rec.master_input(MasterInput(0.5, "task", 1, None, (0.01, 0.0, 0.05), False, True))
        rec.setpoint(0.0, np.full((3, 3), 0.2), np.full((3, 2), 0.3))
        for k in range(n):
            t = k * 1e-3
            pos = np.full((3, 3), 0.1) + 1e-4 * np.round(rng.normal(size=(3, 3)) * 50)
            fault = "overcurrent on unit 2" if 1200 <= k < 1300 else None
            rec.motor_state(MotorState(t, pos, rng.normal(0, 0.01, (3, 3)), fault, k > 2000))
            rec.tensions(t, rng.uniform(0, 9, (3, 3)))
            rec.loop_timing(
                t, tick=k, period_s=1e-3 + rng.normal(0, 1e-5), late=k % 97 == 0,
                compute_s=2e-4, lateness_s=float(abs(rng.normal(0, 1e-5))),
            )  # fmt: skip
            contact = 3 if 600 <= k < 1800 else None
            est: dict[str, Any] = {
                "contact_unit": contact,
                "valid": contact is not None,
                "torque_base_Nm": [*rng.normal(0, 1e-3, 2), math.nan if k % 7 else 0.5],
                "dM_Nm": rng.normal(0, 1e-2, (3, 2)),
                "contact_s": None if contact is None else float(rng.uniform(0, 1)),
            }
            if contact is not None:
                est["force_base_N"] = rng.normal(0, 0.2, 3)
            if k % 400 == 0:  # a key outside the block's schema (kept as JSON text)
                est["note"] = f"tick {k}"
            rec.estimate(t, est)
            if k % 250 == 249:
                rec.flush()  # a chunk every 250 ticks (not on the wall clock)
            if k % 11 == 0:
                rec.glove_command(
                    t, {"frequency_Hz": [0.0] * 5 + [40.0 + k % 3], "amplitude": [k % 2] * 6}
                )


def _export(log: Path, out: Path, fmt: str, *flags: str) -> None:
    assert main(["log", "export", str(log), f"--{fmt}", str(out), *flags]) is None


def _read_csv(path: Path) -> dict[str, list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: [r[c] for r in rows[1:]] for c, name in enumerate(rows[0])}


def _csv_value(s: str, like: Any) -> Any:
    """A CSV cell as the value it was written from (the kind taken from ``like``)."""
    if s == "":
        return None
    if isinstance(like, bool):
        return s == "1"
    if isinstance(like, int):
        return int(s)
    if isinstance(like, float):
        return float(s)
    return s


def _expected_block(log: LogReader, topic: str) -> dict[str, list[Any]]:
    """(n, N, 3) → ``name_i_j``, (n, 3) → ``name_i``; ``extra_json``'s keys as columns."""
    cols = log.columns(topic)
    out: dict[str, list[Any]] = {}
    for name, v in cols.items():
        if name == EXTRA:
            extra = [json.loads(x) if x else {} for x in v]
            for key in dict.fromkeys(k for m in extra for k in m):
                out[key] = [m.get(key) for m in extra]
        elif isinstance(v, np.ndarray) and v.ndim >= 2:
            for idx in np.ndindex(*v.shape[1:]):
                out[name + "".join(f"_{i}" for i in idx)] = v[(slice(None), *idx)].tolist()
        else:
            out[name] = v if isinstance(v, list) else v.tolist()
    return out


def _expected_json(log: LogReader, topic: str) -> dict[str, list[Any]]:
    """One column per key (first appearance), numeric lists spread over ``key_i_j``."""
    msgs = [m for _, _, m in log.messages([topic])]
    out: dict[str, list[Any]] = {}
    for key in dict.fromkeys(k for m in msgs for k in m):
        vals = [m.get(key) for m in msgs]
        sample = next(v for v in vals if v is not None)
        if not isinstance(sample, list):
            out[key] = vals
            continue
        shape = np.shape(sample)
        for idx in np.ndindex(*shape):
            name = key + "".join(f"_{i}" for i in idx)
            out[name] = [None if v is None else _at(v, idx) for v in vals]
    return out


def _at(v: Any, idx: tuple[int, ...]) -> Any:
    for i in idx:
        v = v[i]
    return None if v is None else float(v)


def _same(got: list[Any], want: list[Any], name: str) -> None:
    assert len(got) == len(want), name
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        b = None if isinstance(b, float) and math.isnan(b) else b
        a = None if isinstance(a, float) and math.isnan(a) else a
        assert a == b and type(a) is type(b), f"{name}[{k}]: {a!r} != {b!r}"


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_every_channel_table_equals_what_the_reader_reads(tmp_path: Path, fmt: str) -> None:
    log_path = tmp_path / "run.mcap"
    _record(log_path)
    log = LogReader(log_path)
    _export(log_path, tmp_path / "out", fmt)
    expected = {tp: _expected_block(log, tp) for tp in BLOCKS}
    expected |= {tp: _expected_json(log, tp) for tp in EXPORTED_JSON}
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    names = {tp: tp.strip("/").replace("/", "_") + f".{fmt}" for tp in expected}
    assert written == sorted([*names.values(), f"estimator_input.{fmt}"])
    for tp, want in expected.items():
        path = tmp_path / "out" / names[tp]
        if fmt == "parquet":
            got: dict[str, list[Any]] = pq.read_table(path).to_pydict()
        else:
            raw = _read_csv(path)
            got = {
                k: [_csv_value(s, next((x for x in want[k] if x is not None), "")) for s in v]
                for k, v in raw.items()
            }
        assert list(got) == list(want), tp
        for name in want:
            _same(got[name], want[name], f"{tp}:{name}")
    assert len(expected["/robot/motor_state"]["t_s"]) == 2500
    assert log.channels["/estimate"].message_count == len(expected["/estimate"]["t_s"])
    assert "force_base_N_2" in expected["/estimate"]  # a key missing in some messages
    assert 0 < sum(v is not None for v in expected["/estimate"]["note"]) < 10
    assert None in expected["/robot/motor_state"]["fault"]


def test_an_export_does_not_import_the_estimator(tmp_path: Path) -> None:
    """(The estimator's kernels import numba: ~1 s of a CLI run that only names columns.)"""
    log_path = tmp_path / "run.mcap"
    _record(log_path, 300)
    code = (
        "import sys\n"
        "from cathsense.cli.main import main\n"
        f"main(['log', 'export', {str(log_path)!r}, '--parquet', {str(tmp_path / 'o')!r}])\n"
        "print(sorted(m for m in ('numba', 'cathsense.estimation') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith("[]"), out.stdout


@pytest.mark.parametrize("codec", ["zstd", "none"])
def test_every_parquet_codec_writes_the_same_tables(tmp_path: Path, codec: str) -> None:
    log_path = tmp_path / "run.mcap"
    _record(log_path, 600)
    _export(log_path, tmp_path / "snappy", "parquet")
    _export(log_path, tmp_path / codec, "parquet", "--compression", codec)
    names = sorted(p.name for p in (tmp_path / "snappy").iterdir())
    assert names == sorted(p.name for p in (tmp_path / codec).iterdir())
    for name in names:
        a, b = pq.read_table(tmp_path / "snappy" / name), pq.read_table(tmp_path / codec / name)
        assert a.schema == b.schema and a.equals(b), name
        meta = pq.read_metadata(tmp_path / codec / name)
        assert meta.row_group(0).column(0).compression == codec.upper().replace(
            "NONE", "UNCOMPRESSED"
        )
    meta = pq.read_metadata(tmp_path / "snappy" / "robot_motor_state.parquet")
    assert meta.row_group(0).column(0).compression == "SNAPPY"
    with pytest.raises(SystemExit) as exc:
        main(
            ["log", "export", str(log_path), "--csv", str(tmp_path / "c"), "--compression", "zstd"]
        )
    assert exc.value.code == 2


def test_the_arrow_json_path_is_taken_for_the_runtime_channels(tmp_path: Path) -> None:
    log_path = tmp_path / "run.mcap"
    _record(log_path, 400)
    msgs = LogReader(log_path).collect(EXPORTED_JSON)
    for tp in EXPORTED_JSON:
        datas = [d for _, d in msgs[tp]]
        assert arrow_json_table(datas) is not None, tp
        _same_tables(json_messages_table(datas), json_table([json.loads(bytes(d)) for d in datas]))


def _same_tables(a: dict[str, Any], b: dict[str, Any], tmp: Path | None = None) -> None:
    """The same bytes from write_table in both formats (tmp: where to write)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        base = Path(d) if tmp is None else tmp
        for fmt in ("csv", "parquet"):
            write_table(a, base / f"a.{fmt}", fmt)
            write_table(b, base / f"b.{fmt}", fmt)
        assert (base / "a.csv").read_bytes() == (base / "b.csv").read_bytes()
        ta, tb = pq.read_table(base / "a.parquet"), pq.read_table(base / "b.parquet")
        assert ta.schema == tb.schema and ta.equals(tb)


# integers a float holds exactly: json_table writes a column of floats and larger integers
# as text, the Arrow path as floats (cathsense records no such column)
_int = st.integers(-(2**53), 2**53)
_scalars = (
    st.floats(allow_nan=False, allow_infinity=False)
    | _int
    | st.booleans()
    | st.none()
    | st.sampled_from(["", "a", "b,c", 'q"x', "2026-12-17", "é"])
)
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=3), max_leaves=6)
_values = _values | st.dictionaries(st.sampled_from(["x", "y"]), _scalars, max_size=2)
_messages = st.lists(
    st.dictionaries(st.sampled_from(["t_s", "a", "b", "c"]), _values, max_size=4),
    min_size=1,
    max_size=6,
)


@settings(max_examples=300, deadline=None)
@given(_messages)
def test_json_tables_are_the_same_through_arrow_or_per_message(msgs: list[dict[str, Any]]) -> None:
    datas = [json.dumps(m, separators=(",", ":")).encode() for m in msgs]
    _same_tables(json_messages_table(datas), json_table([json.loads(d) for d in datas]))


_number = st.floats(allow_nan=False, allow_infinity=False) | _int
_KINDS: dict[str, Any] = {
    "float": st.floats(allow_nan=False, allow_infinity=False),
    "int": st.integers(-(2**62), 2**62),
    "number": _number,
    "bool": st.booleans(),
    "str": st.text(max_size=4),
    "list3": st.lists(_number | st.none() | st.booleans(), min_size=3, max_size=3),
    "2x2": st.lists(st.lists(_number, min_size=2, max_size=2), min_size=2, max_size=2),
    "empty": st.just([]),
}


@st.composite
def _uniform_messages(draw: Any) -> list[dict[str, Any]]:
    """Messages whose keys keep one kind each (or are null or missing): mostly what the
    Arrow path takes."""
    kinds = draw(st.dictionaries(st.sampled_from("abcd"), st.sampled_from(sorted(_KINDS))))
    n = draw(st.integers(1, 8))
    msgs = []
    for _ in range(n):
        m = {}
        for key, kind in kinds.items():
            v = draw(st.none() | _KINDS[kind] | st.just("missing"))
            if v != "missing" or kind == "str":
                m[key] = v
        msgs.append(m)
    return msgs


@settings(max_examples=300, deadline=None)
@given(_uniform_messages())
def test_uniform_messages_are_the_same_through_arrow(msgs: list[dict[str, Any]]) -> None:
    datas = [json.dumps(m, separators=(",", ":")).encode() for m in msgs]
    _same_tables(json_messages_table(datas), json_table([json.loads(d) for d in datas]))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.lists(st.floats(allow_nan=False), min_size=3, max_size=3), min_size=1))
def test_numeric_lists_take_the_arrow_path(rows: list[list[float]]) -> None:
    datas = [json.dumps({"t_s": 0.5 * k, "v": r}).encode() for k, r in enumerate(rows)]
    if any(math.isinf(x) for r in rows for x in r):  # written as Infinity: the slow path
        assert arrow_json_table(datas) is None
        return
    table = arrow_json_table(datas)
    assert table is not None and list(table) == ["t_s", "v_0", "v_1", "v_2"]
    np.testing.assert_array_equal(np.stack([table[f"v_{i}"] for i in range(3)], 1), rows)


def test_a_cut_file_exports_what_is_readable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = tmp_path / "full.mcap"
    _record(full, 2500, compression="none")
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    log = LogReader(cut)
    assert log.truncated is not None
    n = len(log.columns("/robot/motor_state")["t_s"])
    assert 0 < n < 2500
    capsys.readouterr()
    _export(cut, tmp_path / "out", "parquet")
    err = capsys.readouterr().err
    assert "warning" in err and "cut.mcap" in err and "ends early" in err
    table = pq.read_table(tmp_path / "out" / "robot_motor_state.parquet")
    assert table.num_rows == n
    np.testing.assert_array_equal(table["t_s"].to_numpy(), log.columns("/robot/motor_state")["t_s"])
    est = pq.read_table(tmp_path / "out" / "estimate.parquet")
    assert est.num_rows == sum(1 for _ in log.messages(["/estimate"]))


@pytest.mark.parametrize("arena", [False, True])
def test_a_damaged_chunk_or_a_file_that_is_not_mcap(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, arena: bool
) -> None:
    if arena:  # the chunks decompressed into one buffer (else only above 1 MB)
        monkeypatch.setattr(mcap_scan, "_ARENA_MIN", 0)
    full = tmp_path / "full.mcap"
    _record(full, 2500)
    data = bytearray(full.read_bytes())
    zstd = data.index(b"\x28\xb5\x2f\xfd", len(data) // 2)  # a chunk's zstd frame
    data[zstd : zstd + 4] = b"JUNK"
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = LogReader(bad)
    n = len(log.columns("/robot/motor_state")["t_s"])
    capsys.readouterr()
    _export(bad, tmp_path / "out", "csv")
    assert "bad.mcap" in capsys.readouterr().err
    assert len(_read_csv(tmp_path / "out" / "robot_motor_state.csv")["t_s"]) == n < 2500
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAX not a recording")
    with pytest.raises(SystemExit) as exc:
        main(["log", "export", str(junk), "--csv", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "junk.mcap" in err and err.count("\n") == 1


@pytest.mark.parametrize("arena", [False, True])
def test_the_indexed_scan_reads_what_the_walk_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, arena: bool
) -> None:
    if arena:
        monkeypatch.setattr(mcap_scan, "_ARENA_MIN", 0)
    full = tmp_path / "full.mcap"
    _record(full, 1500)
    data = full.read_bytes()
    ids = {r.fields[0]: r.fields[2] for r in records(data) if r.op == OP_CHANNEL}
    every = sorted(set(ids.values()))
    for cut in (len(data), len(data) // 2, len(data) - 300):
        for topics in (["/robot/motor_state"], ["/robot/tensions", "/estimate"], every):
            walked: Messages = {t: [] for t in topics}
            indexed: Messages = {t: [] for t in topics}
            ends = []
            for out, channels in ((walked, None), (indexed, ids)):
                try:
                    ends.append(collect(data[:cut], out, channels))
                except EOFError as exc:
                    ends.append(str(exc))
            assert ends[0] == ends[1], (cut, topics)
            assert {t: [(s, bytes(m)) for s, m in v] for t, v in walked.items()} == {
                t: [(s, bytes(m)) for s, m in v] for t, v in indexed.items()
            }, (cut, topics)
            assert walked[topics[0]], (cut, topics)


_floats = st.floats(allow_nan=True, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(_floats, min_size=1, max_size=6),
    st.integers(1, 3000),
    st.integers(0, 2**32 - 1),
    st.sampled_from([None, "plain", "a,b", ""]),
)
def test_csv_text_gives_the_bytes_arrow_formats(
    values: list[float], n: int, seed_: int, text: str | None
) -> None:
    """Columns of few distinct values (the dictionary path), of many (cast), a column
    repeated in two tables (the cache), nulls, -0.0, tiny and huge values: the same CSV
    bytes as Arrow's writer formatting every float."""
    import tempfile

    import pyarrow as pa
    import pyarrow.csv as pc

    from cathsense.io.csv_text import TextCache

    rng = np.random.default_rng(seed_)
    few = rng.choice(np.array(values), n)
    many = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n)
    table = {"few": few, "many": many, "again": few.copy(), "s": [text] * n}
    cache = TextCache()
    with_cache = []
    for _ in range(2):  # the second table's columns come from the cache
        with tempfile.TemporaryDirectory() as d:
            write_table(table, Path(d) / "t.csv", "csv", cache)
            with_cache.append((Path(d) / "t.csv").read_bytes())
    arrow = pa.table(
        {k: pa.array(v, from_pandas=True) if k != "s" else pa.array(v) for k, v in table.items()}
    )
    buf = pa.BufferOutputStream()
    quoting = "needed" if text in ("a,b", "") else "none"
    pc.write_csv(arrow, buf, pc.WriteOptions(include_header=False, quoting_style=quoting))
    want = (",".join(table) + "\n").encode() + buf.getvalue().to_pybytes()
    assert with_cache[0] == want and with_cache[1] == want
