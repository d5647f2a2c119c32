"""What a cathsense MCAP log holds: every channel, its schema, its encoding and its rate.

Three kinds of channel (the topic table is in ``docs/runtime.md``, "Recordings"):

- **Signals in blocks** (:data:`BLOCKS`, protobuf): the raw 1 kHz ``/robot/motor_state``,
  ``/robot/tensions``, ``/loop/timing`` in full, and the derived ``/estimate`` (at most
  ``rates_Hz["/estimate"]``, and on every change of the contacted unit) and
  ``/glove/command`` (on change). One message holds up to ``block_len`` consecutive
  samples as packed columns (``repeated double``, sample-major: position_rad of sample k,
  unit i, cable j at ``(k·N + i)·3 + j``). Float64, nothing dropped; a block costs one
  MCAP record instead of a hundred, and reads back into numpy at memory speed
  (:mod:`cathsense.io.blocks`). Keys outside a derived block's schema are kept as JSON
  text in its ``extra_json`` field.
- **Events as JSON** (:data:`CHANNELS`, ``jsonschema``): master input, set-points, master
  feedback (each on change), and any topic a caller writes (an open schema). Recordings
  made before the estimate and glove blocks hold ``/estimate`` and ``/glove/command`` as
  JSON; :class:`~cathsense.io.log_reader.LogReader` reads both.
- **For Foxglove and Lichtblick** (:data:`FOXGLOVE`): ``/tf`` (``foxglove.FrameTransforms``:
  the disk frames {0}…{N}), ``/scene`` (``foxglove.SceneUpdate``: backbone, disks, the
  contacted unit, torque and force arrows, contact point, obstacles) and the plottable
  JSON ``/plot/contact_torque`` and ``/plot/glove`` (N·mm, per motor), derived from the
  raw stream by the writer (:mod:`cathsense.io.foxglove_view`).

Times: a message's log time is its ``t_s`` (the loop's monotonic clock) in ns; a block's
is its first sample's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from cathsense.render.layout import MOTOR_NAMES

# -- JSON channels --------------------------------------------------------------------------


def num_array(desc: str, depth: int = 1) -> dict[str, Any]:
    """A JSON schema for nested number arrays (null stands for NaN)."""
    item: dict[str, Any] = {"type": ["number", "null"]}
    for _ in range(depth):
        item = {"type": "array", "items": item}
    item["description"] = desc
    return item


def json_schema(
    title: str, props: dict[str, Any], required: list[str], open_: bool = False
) -> dict[str, Any]:
    """An object schema with the common ``t_s`` field."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {"t_s": {"type": "number", "description": "loop clock, s"}, **props},
        "required": ["t_s", *required],
        "additionalProperties": open_,
    }


def _vec3(desc: str) -> dict[str, Any]:
    return {
        "type": "object",
        "description": desc,
        "properties": {k: {"type": "number"} for k in ("x", "y", "z", "norm")},
        "required": ["x", "y", "z", "norm"],
    }


MOTOR_KEYS = MOTOR_NAMES  # the glove channels, in order (cathsense.render.layout)

CHANNELS: dict[str, tuple[str, dict[str, Any]]] = {
    "/master/input": (
        "cathsense.MasterInput",
        json_schema(
            "cathsense.MasterInput",
            {
                "mode": {"enum": ["joint", "task"]},
                "selected_unit": {"type": "integer", "minimum": 1},
                "joint_target": {
                    "type": ["array", "null"],
                    "items": {"type": "number"},
                    "description": "[alpha, beta] rad",
                },
                "tip_target_m": {"type": ["array", "null"], "items": {"type": "number"}},
                "clutch": {"type": "boolean"},
                "estop": {"type": "boolean"},
            },
            ["mode", "selected_unit", "clutch", "estop"],
        ),
    ),
    "/robot/setpoint": (
        "cathsense.SetPoint",
        json_schema(
            "cathsense.SetPoint",
            {
                "motor_rad": num_array("(N, 3) motor set-points", 2),
                "q_rad": {
                    "type": ["array", "null"],
                    "items": {"type": "array", "items": {"type": "number"}},
                    "description": "(N, 2) target joint variables (alpha, beta)",
                },
            },
            ["motor_rad"],
        ),
    ),
    "/master/feedback": (
        "cathsense.MasterFeedback",
        json_schema(
            "cathsense.MasterFeedback",
            {"force_N": num_array("(3,)"), "torque_Nm": num_array("(3,)")},
            ["force_N", "torque_Nm"],
        ),
    ),
    "/plot/contact_torque": (
        "cathsense.ContactTorquePlot",
        json_schema(
            "cathsense.ContactTorquePlot",
            {
                "unit": {"type": "integer", "minimum": 0, "description": "0 = no contact"},
                "estimate_Nmm": _vec3("the estimator's torque, frame {0}, N·mm"),
                "rendered_Nmm": _vec3("the torque the feedback renders, frame {0}, N·mm"),
                "dM_Nmm": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {k: {"type": "number"} for k in ("x", "y", "norm")},
                        "required": ["x", "y", "norm"],
                    },
                    "description": "per unit (1…N from the base): ΔM, N·mm",
                },
                "chi2": {
                    "type": "array",
                    "items": {"type": "number"},
                    "description": "per unit: the ΔM test statistic",
                },
            },
            ["unit", "estimate_Nmm", "rendered_Nmm"],
        ),
    ),
    "/plot/glove": (
        "cathsense.GlovePlot",
        json_schema(
            "cathsense.GlovePlot",
            {
                k: {
                    "type": "object",
                    "properties": {
                        "amplitude": {"type": "number", "minimum": 0, "maximum": 1},
                        "frequency_Hz": {"type": "number", "minimum": 0},
                    },
                    "required": ["amplitude", "frequency_Hz"],
                }
                for k in MOTOR_KEYS
            },
            list(MOTOR_KEYS),
        ),
    ),
}


def open_schema(topic: str) -> tuple[str, dict[str, Any]]:
    """Name and schema of a topic outside :data:`CHANNELS` (any object with ``t_s``)."""
    name = "cathsense." + topic.strip("/").replace("/", ".")
    return name, json_schema(name, {}, [], open_=True)


# -- protobuf blocks ------------------------------------------------------------------------
# kind: "f64" packed doubles; "f32" packed floats; "u64" packed fixed64; "bool" packed
# bools; "count" a uint32 scalar; "sparse_str" (index, text) pairs for a rarely set string;
# "run_str" the same pairs where a string changes (each sample has the latest text).
# "i64" packed sfixed64. width: values per sample ((n, width)); per_unit: per unit per
# sample ((n, N, per_unit)); optional: NaN stands for "not set" (read back as None).
@dataclass(frozen=True)
class BlockField:
    name: str
    number: int
    kind: str
    per_unit: int = 0  # values per unit per sample (3: (N, 3); 1: (N,)); 0 = none
    width: int = 0  # values per sample (3 for (3,)); 0 = one
    optional: bool = False


EXTRA = "extra_json"  # a block field of this name holds the keys outside the schema


@dataclass(frozen=True)
class BlockSpec:
    """A block channel: protobuf message ``name`` with ``fields``; ``t_s`` is field 1,
    ``n_units`` field 2."""

    topic: str
    name: str
    fields: tuple[BlockField, ...]
    raw: bool = True  # a 1 kHz signal, recorded in full (else decimated per ``rates_Hz``)

    def field(self, name: str) -> BlockField:
        return next(f for f in self.fields if f.name == name)


_T = BlockField("t_s", 1, "f64")
_N = BlockField("n_units", 2, "count")

BLOCKS: dict[str, BlockSpec] = {
    "/robot/motor_state": BlockSpec(
        "/robot/motor_state",
        "cathsense.MotorStateBlock",
        (
            _T,
            _N,
            BlockField("position_rad", 3, "f64", 3),
            BlockField("torque_Nm", 4, "f64", 3),
            BlockField("held", 5, "bool"),
            BlockField("fault", 6, "sparse_str"),  # fault_index = 6, fault_text = 7
        ),
    ),
    "/robot/tensions": BlockSpec(
        "/robot/tensions",
        "cathsense.TensionsBlock",
        (_T, _N, BlockField("tensions_N", 3, "f64", 3)),
    ),
    "/loop/timing": BlockSpec(
        "/loop/timing",
        "cathsense.LoopTimingBlock",
        (
            _T,
            _N,
            BlockField("tick", 3, "u64"),
            # float32: 0.1 ns resolution at 1 ms, half the bytes of noise-like figures
            BlockField("period_s", 4, "f32"),
            BlockField("late", 5, "bool"),
            BlockField("compute_s", 6, "f32"),
            BlockField("lateness_s", 7, "f32"),
        ),
    ),
    # derived signals as blocks too (~10× cheaper to read back than JSON): every estimate
    # the recorder keeps (≤ 100 Hz in the runtime), every glove command; Foxglove plots
    # them through /plot/contact_torque and /plot/glove
    "/estimate": BlockSpec(
        "/estimate",
        "cathsense.EstimateBlock",
        (
            _T,
            _N,
            BlockField("contact_unit", 3, "i64"),  # 0 = none
            BlockField("valid", 4, "bool"),
            BlockField("torque_base_Nm", 5, "f64", width=3),
            BlockField("torque_local_Nm", 6, "f64", width=2),
            BlockField("dM_Nm", 7, "f64", 2),
            BlockField("observable", 8, "bool"),
            BlockField("force_base_N", 9, "f64", width=3, optional=True),
            BlockField("contact_s", 10, "f64", optional=True),
            BlockField("torque_origin_base_Nm", 11, "f64", width=3, optional=True),
            BlockField("rendered_torque_Nm", 12, "f64", width=3, optional=True),
            BlockField("motor_sample", 13, "i64", optional=True),  # -1: not set
            BlockField(EXTRA, 14, "sparse_str"),  # extra_json_index = 14, _text = 15
            BlockField("chi2", 16, "f64", 1),  # (N,)
            BlockField("significant", 17, "bool", 1),  # (N,)
            BlockField("model_status", 18, "run_str"),  # _index = 18, _text = 19
            BlockField("contact_s_std", 20, "f64", optional=True),
            BlockField("friction_uncertain", 21, "bool"),
        ),
        raw=False,
    ),
    "/glove/command": BlockSpec(
        "/glove/command",
        "cathsense.GloveCommandBlock",
        (
            _T,
            _N,
            BlockField("frequency_Hz", 3, "f64", width=len(MOTOR_NAMES)),
            BlockField("amplitude", 4, "f64", width=len(MOTOR_NAMES)),
            BlockField(EXTRA, 5, "sparse_str"),
        ),
        raw=False,
    ),
}


@cache
def block_descriptor_set() -> bytes:
    """The serialized ``FileDescriptorSet`` of every block message (schema data)."""
    try:
        from google.protobuf import descriptor_pb2 as d
    except ImportError:
        raise ImportError("recording needs protobuf: pip install cathsense[record]") from None
    fds = d.FileDescriptorSet()
    f = fds.file.add(name="cathsense/blocks.proto", package="cathsense", syntax="proto3")
    kinds = {
        "f64": d.FieldDescriptorProto.TYPE_DOUBLE,
        "f32": d.FieldDescriptorProto.TYPE_FLOAT,
        "u64": d.FieldDescriptorProto.TYPE_FIXED64,
        "i64": d.FieldDescriptorProto.TYPE_SFIXED64,
        "bool": d.FieldDescriptorProto.TYPE_BOOL,
    }
    rep, opt = d.FieldDescriptorProto.LABEL_REPEATED, d.FieldDescriptorProto.LABEL_OPTIONAL
    for spec in BLOCKS.values():
        m = f.message_type.add(name=spec.name.split(".", 1)[1])
        for fl in spec.fields:
            if fl.kind == "count":
                m.field.add(name=fl.name, number=fl.number, type=d.FieldDescriptorProto.TYPE_UINT32)
                m.field[-1].label = opt
            elif fl.kind in ("sparse_str", "run_str"):
                m.field.add(
                    name=f"{fl.name}_index",
                    number=fl.number,
                    type=d.FieldDescriptorProto.TYPE_UINT32,
                    label=rep,
                )
                m.field.add(
                    name=f"{fl.name}_text",
                    number=fl.number + 1,
                    type=d.FieldDescriptorProto.TYPE_STRING,
                    label=rep,
                )
            else:
                m.field.add(name=fl.name, number=fl.number, type=kinds[fl.kind], label=rep)
    return bytes(fds.SerializeToString())


# -- Foxglove's published schemas -----------------------------------------------------------
FOXGLOVE = {"/tf": "FrameTransforms", "/scene": "SceneUpdate"}


def foxglove_schema(kind: str) -> tuple[str, str, bytes]:
    """(name, encoding, data) of a published Foxglove schema (``foxglove-sdk``)."""
    try:
        import foxglove.messages as fm
    except ImportError:
        raise ImportError(
            "Foxglove channels need foxglove-sdk: pip install cathsense[record]"
        ) from None
    s = getattr(fm, kind).get_schema()
    return str(s.name), str(s.encoding), bytes(s.data)


# -- what the runtime records at what rate --------------------------------------------------
RUNTIME_RATES_Hz: dict[str, float] = {
    "/estimate": 100.0,  # and every change of contact_unit (see Recorder)
    "/plot/contact_torque": 100.0,
    "/scene": 20.0,
    "/tf": 20.0,
}
"""Per-topic maximum rates the runtime records at (``Recorder(rates_Hz=...)``); topics
not named are recorded in full (the raw 1 kHz blocks, events on change)."""


def to_jsonable(obj: Any) -> Any:
    """Numpy arrays/scalars, tuples and dataclasses → JSON types; non-finite → null."""
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "value"):  # enums
        return to_jsonable(obj.value)
    return str(obj)


__all__ = [
    "BLOCKS",
    "CHANNELS",
    "EXTRA",
    "FOXGLOVE",
    "MOTOR_KEYS",
    "BlockField",
    "BlockSpec",
    "RUNTIME_RATES_Hz",
    "block_descriptor_set",
    "foxglove_schema",
    "json_schema",
    "num_array",
    "open_schema",
    "to_jsonable",
]
