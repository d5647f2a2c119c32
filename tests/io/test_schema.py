"""Every channel of a recording against its schema, read with the ``mcap`` reader (not ours):
JSON channels with jsonschema, protobuf channels decoded from the file's own descriptors;
our block codec and fast scan agree with them; a killed parent leaves a complete file."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cathsense.devices.master import MasterInput
from cathsense.devices.robot import MotorState
from cathsense.io.blocks import BlockBuffer, decode_block
from cathsense.io.mcap_schema import BLOCKS, CHANNELS, FOXGLOVE
from cathsense.io.recording import LogReader, Recorder, estimate_payload
from cathsense.robot import load_robot
from cathsense.runtime.scene import load_scene

ROBOT = load_robot("article-3unit")


def _record(path: Path, n: int = 250) -> None:
    rng = np.random.default_rng(7)
    scene = load_scene("disengage", ROBOT).to_dict()
    with Recorder(path, robot=ROBOT, scene=scene, threaded=False, block_len=64) as rec:
        for k in range(n):
            t = 0.5 + 1e-3 * k
            theta = rng.normal(scale=0.3, size=(3, 3))
            tau = rng.uniform(0.01, 0.2, (3, 3))
            rec.master_input(MasterInput(t, "joint", 2, (0.1, 0.2), None, True, False))
            rec.setpoint(t, np.zeros((3, 3)), np.full((3, 2), 0.3) if k % 2 else None)
            rec.motor_state(MotorState(t, theta, tau, "stall" if k == 7 else None, k > 200))
            rec.tensions(t, tau * 50.0)
            contact = 3 if 50 <= k < 180 else 0
            est: dict[str, Any] = {
                "contact_unit": contact,
                "valid": True,
                "torque_base_Nm": [0.0, -6e-3, 1e-4] if contact else [0.0, 0.0, 0.0],
                "dM_Nm": rng.normal(size=(3, 2)) * 1e-3,
                "observable": bool(contact),
                "chi2": rng.uniform(0, 9, 3),
                "significant": [False, False, bool(contact)],
                "model_status": "rod" if contact else "linear",
                "motor_sample": k,
            }
            if contact:
                est.update(force_base_N=[0.0, 0.3, 0.0], contact_s=0.8)
                est["torque_origin_base_Nm"] = [0.0, -5e-3, 0.0]
            rec.estimate(t, est)
            amp = [0.0, 0.0, 0.0, 0.8 if contact else 0.0, 0.0, 0.0]
            rec.glove_command(t, {"frequency_Hz": [120.0] * 6, "amplitude": amp})
            rec.master_feedback(t, np.zeros(3), np.array([0.0, 0.01, math.nan]))
            rec.loop_timing(
                t, tick=k, period_s=1e-3, late=k % 9 == 0, compute_s=2e-4, lateness_s=1e-5
            )


def test_every_channel_validates_against_its_schema(tmp_path: Path) -> None:
    import jsonschema
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = tmp_path / "run.mcap"
    _record(path)
    seen: dict[str, int] = {}
    blocks: dict[str, list[Any]] = {}
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {*CHANNELS, *BLOCKS, *FOXGLOVE}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
                continue
            assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
            dec = decoders.get(schema.id)
            if dec is None:
                dec = decoders[schema.id] = factory.decoder_for("protobuf", schema)
            msg = dec(message.data)  # raises on a message that does not match
            if channel.topic in BLOCKS:
                blocks.setdefault(channel.topic, []).append((msg, message.data))
            elif channel.topic == "/tf":
                assert schema.name == "foxglove.FrameTransforms"
                assert [t.child_frame_id for t in msg.transforms] == [f"disk{i}" for i in range(4)]
                q = msg.transforms[3].rotation
                assert math.isclose(q.w**2 + q.x**2 + q.y**2 + q.z**2, 1.0, rel_tol=1e-9)
            elif channel.topic == "/scene":
                assert schema.name == "foxglove.SceneUpdate"
                ids = {e.id for e in msg.entities}
                assert ids == {"robot", "obstacles"}
    assert set(seen) == topics
    # our block decoder reads what protobuf reads
    for topic, items in blocks.items():
        spec = BLOCKS[topic]
        for msg, data in items:
            cols = decode_block(spec, data)
            np.testing.assert_array_equal(cols["t_s"], list(msg.t_s))
            for f in spec.fields:
                if f.kind in ("f64", "f32", "u64", "i64", "bool") and f.name != "t_s":
                    np.testing.assert_array_equal(
                        np.asarray(cols[f.name]).ravel(),
                        np.asarray(list(getattr(msg, f.name)), dtype=float).ravel(),
                    )
                elif f.kind in ("sparse_str", "run_str"):
                    at = list(getattr(msg, f"{f.name}_index"))
                    texts = list(getattr(msg, f"{f.name}_text"))
                    assert [cols[f.name][k] for k in at] == texts
                    if f.kind == "sparse_str":
                        assert sum(v is not None for v in cols[f.name]) == len(at)
                    else:  # the latest text at every sample
                        latest = [
                            texts[np.searchsorted(at, k, "right") - 1]
                            for k in range(len(cols["t_s"]))
                        ]
                        assert cols[f.name] == latest
    # the scene shows the contact: the torque arrow and its label while in contact
    log = LogReader(path)
    assert log.channels["/robot/motor_state"].message_count == 250
    assert log.channels["/scene"].message_count >= 4  # 20 Hz over 0.25 s
    plot = [m for _, _, m in log.messages(["/plot/contact_torque"])]
    assert {m["unit"] for m in plot} == {0, 3}
    lit = [m for m in plot if m["unit"] == 3]
    assert all(math.isclose(m["rendered_Nmm"]["norm"], 5.0) for m in lit)  # about o_(c-1)
    assert all(math.isclose(m["estimate_Nmm"]["y"], -6.0) for m in lit)
    # ΔM and χ² per unit for Foxglove's plots, from the estimate they were derived from
    est = {round(m["t_s"], 6): m for _, _, m in log.messages(["/estimate"])}
    for m in plot:
        e = est[round(m["t_s"], 6)]
        assert [d["x"] for d in m["dM_Nmm"]] == [1e3 * v[0] for v in e["dM_Nm"]]
        assert math.isclose(m["dM_Nmm"][2]["norm"], 1e3 * math.hypot(*e["dM_Nm"][2]))
        assert m["chi2"] == e["chi2"]


def test_fast_scan_reads_what_the_mcap_reader_reads(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    _record(path, 120)
    with open(path, "rb") as f:
        theirs = [
            (c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()
        ]
    ours = [(t, n, bytes(d)) for t, n, d in LogReader(path).raw()]
    assert sorted(ours) == sorted(theirs)


def test_block_codec_round_trips_every_kind() -> None:
    rng = np.random.default_rng(11)
    spec = BLOCKS["/robot/motor_state"]
    buf = BlockBuffer(spec)
    rows = []
    for k in range(37):
        pos, tau = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
        fault = "lost sync" if k in (3, 30) else None
        buf.add(
            k * 1e-3, {"position_rad": pos, "torque_Nm": tau, "held": k % 2 == 0, "fault": fault}
        )
        rows.append((pos, tau, fault))
    cols = decode_block(spec, buf.take())
    assert len(buf) == 0
    np.testing.assert_array_equal(cols["position_rad"], [r[0] for r in rows])
    np.testing.assert_array_equal(cols["torque_Nm"], [r[1] for r in rows])
    assert cols["fault"] == [r[2] for r in rows]
    np.testing.assert_array_equal(cols["held"], [k % 2 == 0 for k in range(37)])
    timing = BLOCKS["/loop/timing"]
    tb = BlockBuffer(timing)
    tb.add(1.0, {"tick": 2**40, "period_s": 1e-3, "late": True, "compute_s": 3e-4})
    t = decode_block(timing, tb.take())
    assert int(t["tick"][0]) == 2**40 and bool(t["late"][0])
    assert t["compute_s"][0] == pytest.approx(3e-4, rel=1e-7)  # float32
    assert math.isnan(t["lateness_s"][0])  # not given


def test_estimates_are_decimated_but_every_contact_change_is_kept(tmp_path: Path) -> None:
    from cathsense.estimation import ContactEstimate

    path = tmp_path / "d.mcap"
    with Recorder(path, threaded=False, rates_Hz={"/estimate": 100.0}) as rec:
        for k in range(1000):
            unit = 2 if 333 <= k < 337 else 0  # a 4 ms contact
            est = ContactEstimate(
                k * 1e-3, True, np.zeros((3, 2)), np.zeros(3), np.zeros(3, bool), unit
            )
            rec.motor_state(MotorState(k * 1e-3, np.zeros((3, 3)), np.zeros((3, 3)), None, False))
            rec.estimate(k * 1e-3, estimate_payload(est))
    msgs = [m for _, _, m in LogReader(path).messages(["/estimate"])]
    assert 100 <= len(msgs) <= 103
    units = [m["contact_unit"] for m in msgs]
    assert 2 in units and units[-1] == 0
    start = next(m for m in msgs if m["contact_unit"] == 2)
    assert start["motor_sample"] == 333  # the raw sample it was made from


_KILLED_PARENT = """
import os, signal, sys
import numpy as np
from cathsense.devices.robot import MotorState
from cathsense.io.recording import Recorder
rec = Recorder(sys.argv[1], writer="process", flush_period_s=3600.0)
for k in range(300):
    rec.motor_state(MotorState(k * 1e-3, np.full((3, 3), k * 1.0), np.zeros((3, 3)), None, False))
rec.flush()
print(rec._sink._worker.process.pid, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_parent_leaves_a_complete_file(tmp_path: Path) -> None:
    import os

    path = tmp_path / "k.mcap"
    res = subprocess.run(
        [sys.executable, "-c", _KILLED_PARENT, str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == -9, res.stderr
    worker = int(res.stdout.split()[0])
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    log = LogReader(path)
    assert log.truncated is None  # the worker closed the file: summary and footer written
    assert log.channels["/robot/motor_state"].message_count == 300
    pos = log.columns("/robot/motor_state")["position_rad"]
    np.testing.assert_array_equal(pos[:, 0, 0], np.arange(300.0))
