"""The schemas of a recording: Foxglove's for what people look at, ours for the raw inputs
(protobuf, defined here without generated code) and the tick's decision (JSON Schema).

Every channel names its schema and encoding as MCAP and Foxglove document them: protobuf
channels carry a ``protobuf`` schema (a FileDescriptorSet, written by mcap-protobuf-support),
JSON channels a ``jsonschema`` schema with message encoding ``json``.
"""

from __future__ import annotations

import json

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

# topics of the raw inputs (what replay feeds back through the drivers), by tap stream
RAW_TOPICS = {
    "lidar": "raw/lidar",  # every UDP datagram a poll read, with its source
    "gnss_rx": "raw/gnss/rx",  # the receiver's serial bytes as read
    "gnss_tx": "raw/gnss/tx",  # the RTCM bytes written to the receiver
    "imu_rx": "raw/imu/rx",
    "can_rx": "raw/can/rx",
    "can_tx": "raw/can/tx",
    "ntrip": "raw/ntrip",  # the checked corrections the NTRIP client handed to the tick
}
CAN_STREAMS = frozenset({"can_rx", "can_tx"})
TICK_TOPIC = "mower/tick"  # the clock, the operator link's verdict, decision, wheel targets
COMMANDS_TOPIC = "mower/commands"  # operators' commands as the tick took them
RECORDER_TOPIC = "mower/recorder"  # the recorder's own state: drops, replayable until
# derived, for people (Foxglove's schemas)
POINTS_TOPIC = "lidar/points"
FIX_TOPIC = "gnss/fix"
TF_TOPIC = "tf"
POSE_TOPIC = "pose"
SCENE_TOPIC = "scene"
LOG_TOPIC = "log"
WORLD_FRAME, BASE_FRAME, LIDAR_FRAME = "world", "base_link", "lidar"


def _raw_file() -> descriptor_pb2.FileDescriptorProto:
    f = descriptor_pb2.FileDescriptorProto(name="mower/raw.proto", package="mower", syntax="proto3")
    T = descriptor_pb2.FieldDescriptorProto

    def message(name: str, fields: list[tuple[str, int]]) -> None:
        m = f.message_type.add(name=name)
        for i, (fname, ftype) in enumerate(fields, start=1):
            m.field.add(name=fname, number=i, type=ftype, label=T.LABEL_OPTIONAL)

    message(
        "RawBytes",  # bytes as a transport read or wrote them
        [
            ("t_s", T.TYPE_DOUBLE),
            ("data", T.TYPE_BYTES),
            ("host", T.TYPE_STRING),
            ("port", T.TYPE_UINT32),
        ],
    )
    message(
        "CanFrame",
        [
            ("t_s", T.TYPE_DOUBLE),
            ("id", T.TYPE_UINT32),
            ("data", T.TYPE_BYTES),
            ("extended", T.TYPE_BOOL),
            ("remote", T.TYPE_BOOL),
            ("error", T.TYPE_BOOL),
        ],
    )
    return f


_pool = descriptor_pool.DescriptorPool()
_pool.Add(_raw_file())
RawBytes = message_factory.GetMessageClass(_pool.FindMessageTypeByName("mower.RawBytes"))
CanFrame = message_factory.GetMessageClass(_pool.FindMessageTypeByName("mower.CanFrame"))

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
TICK_SCHEMA = {
    "title": "mower.Tick",
    "description": "One tick of the loop: its clock, what the supervisor decided and why, and "
    "what went to the wheels",
    "type": "object",
    "properties": {
        "t_s": _NUM,
        "link_lost": {"type": "boolean"},
        "state": {"type": "string"},
        "reasons": {"type": "array", "items": {"type": "string"}},
        "degraded": {"type": "array", "items": {"type": "string"}},
        "speed_scale": _NUM,
        "blade_on": {"type": "boolean"},
        "wanted_mps": {"type": "array", "items": _NUM},
        "gated_mps": {"type": "array", "items": _NUM},
        "action": {"type": "string"},
        "sent_mps": {"type": "array", "items": _NUM},
        "blade_rpm": _NUM,
        "zone_points": {"type": ["array", "null"], "items": {"type": "integer"}},
        "obstacles": {"type": "integer"},
        "persons": {"type": "integer"},
        "pose": {"type": "array", "items": _NUM},
        "nearest_obstacle_m": _NUM_OR_NULL,
    },
    "required": ["t_s", "state", "reasons", "gated_mps", "action", "sent_mps"],
}
COMMAND_SCHEMA = {
    "title": "mower.Command",
    "type": "object",
    "properties": {
        "t_s": _NUM,
        "command": {"type": "string"},
        "id": {"type": "string"},
        "source": {"type": "string"},
        "received_s": _NUM,
    },
    "required": ["t_s", "command", "id"],
}
RECORDER_SCHEMA = {
    "title": "mower.RecorderState",
    "type": "object",
    "properties": {
        "t_s": _NUM,
        "frames": {"type": "integer"},
        "frames_dropped": {"type": "integer"},
        "derived_dropped": {"type": "integer"},
        "replayable": {"type": "boolean"},
        "replayable_until_s": _NUM_OR_NULL,
    },
    "required": ["t_s", "replayable"],
}
JSON_SCHEMAS = {
    TICK_TOPIC: TICK_SCHEMA,
    COMMANDS_TOPIC: COMMAND_SCHEMA,
    RECORDER_TOPIC: RECORDER_SCHEMA,
}


def json_schema_bytes(topic: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[topic], sort_keys=True).encode()
