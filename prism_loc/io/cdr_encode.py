"""ROS 2 messages -> CDR bytes and their ros2msg definitions, as rosbag2 Humble writes them: for the MCAP writer
and for what the live client publishes to a robot (`prism_loc.live`).

The type store is rosbags' Humble one, plus the types it lacks registered from their packages' .msg text
(EXTRA_MSG_DEFINITIONS). Values are nested dicts with the ROS 2 field names (`ros_dicts.to_ros_dict`'s form).
A message whose last field is a sequence of float64-only messages (nav2_msgs/Particle: 8 float64) may give that
field as an (N, width) float64 array: it is written as one block after the sequence length, the bytes rosbags
would write element by element (2000 particles: 0.1 ms instead of 30 ms).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

# .msg files as the packages ship them, for the types rosbags' Humble store does not hold.
# nav2_msgs (ros-navigation/navigation2, nav2_msgs/msg/): what nav2_amcl publishes on /particle_cloud.
EXTRA_MSG_DEFINITIONS = {
    "nav2_msgs/msg/Particle": (
        "# This represents an individual particle with weight produced by a particle filter\n\n"
        "geometry_msgs/Pose pose\n\nfloat64 weight\n"
    ),
    "nav2_msgs/msg/ParticleCloud": (
        "# This represents a particle cloud containing particle poses and weights\n\n"
        "std_msgs/Header header\n\n# Array of particles in the cloud\nParticle[] particles\n"
    ),
}

NUMPY_TYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


class _MessageBuilder:
    """Nested dicts from `to_ros_dict` -> rosbags message objects, field by field from the type store."""

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore

    def build(self, typename: str, value: dict[str, Any]) -> Any:
        kwargs = {}
        for name, (nodetype, detail) in self.typestore.fielddefs[typename][1]:
            kwargs[name] = self._field(nodetype, detail, value[name])
        return self.typestore.types[typename](**kwargs)

    def _field(self, nodetype: int, detail: Any, value: Any) -> Any:
        if nodetype == Nodetype.NAME:
            return self.build(detail, value)
        if nodetype == Nodetype.BASE:
            kind = detail[0]
            if kind == "string":
                return str(value)
            if kind == "bool":
                return bool(value)
            return float(value) if kind.startswith("float") else int(value)
        (sub_type, sub_detail), _ = detail  # ARRAY or SEQUENCE of sub_type
        if sub_type == Nodetype.BASE and sub_detail[0] in NUMPY_TYPES:
            return np.ascontiguousarray(value, dtype=NUMPY_TYPES[sub_detail[0]]).reshape(-1)
        return [self._field(sub_type, sub_detail, v) for v in value]


class Ros2Encoder:
    """`serialize(ros_type, value) -> bytes` (little-endian CDR with its encapsulation header), `msgdef(ros_type)`."""

    def __init__(self) -> None:
        self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        extra: dict[str, Any] = {}
        for name, text in EXTRA_MSG_DEFINITIONS.items():
            extra.update(get_types_from_msg(text, name))
        self._typestore.register(extra)
        self._float64_widths: dict[str, int | None] = {}
        self._builder = _MessageBuilder(self._typestore)

    def knows(self, ros_type: str) -> bool:
        return ros_type in self._typestore.fielddefs

    def msgdef(self, ros_type: str) -> str:
        """The full concatenated definition (the .msg text, then each dependency after "=" * 80, "MSG: pkg/Type")."""
        return self._typestore.generate_msgdef(ros_type, ros_version=2)[0]

    def serialize(self, ros_type: str, value: dict[str, Any]) -> bytes:
        name, (nodetype, detail) = self._typestore.fielddefs[ros_type][1][-1]
        block = value.get(name)
        if not (isinstance(block, np.ndarray) and nodetype == Nodetype.SEQUENCE and detail[0][0] == Nodetype.NAME):
            return bytes(self._typestore.serialize_cdr(self._builder.build(ros_type, value), ros_type))
        width = self._float64_width(detail[0][1])
        if width is None:
            raise TypeError(f"{ros_type}.{name}: an array is only accepted for messages of float64 fields")
        block = np.ascontiguousarray(block, dtype="<f8").reshape(-1, width)
        head = bytes(self._typestore.serialize_cdr(self._builder.build(ros_type, {**value, name: []}), ros_type))
        # CDR (XTypes 1.3 sec. 7.4.1): the sequence length is the last 4 bytes of the empty message; the first
        # element is aligned to 8 bytes, counted from after the 4-byte encapsulation header.
        padding = b"\0" * (-(len(head) - 4) % 8) if len(block) else b""
        return head[:-4] + struct.pack("<I", len(block)) + padding + block.tobytes()

    def _float64_width(self, typename: str) -> int | None:
        """How many float64 a message of only float64 fields (nested) holds, e.g. nav2_msgs/Particle 8; else None."""
        if typename not in self._float64_widths:
            width: int | None = 0
            for _, (nodetype, detail) in self._typestore.fielddefs[typename][1]:
                inner = self._float64_width(detail) if nodetype == Nodetype.NAME else None
                if nodetype == Nodetype.BASE and detail[0] == "float64":
                    inner = 1
                width = None if width is None or inner is None else width + inner
            self._float64_widths[typename] = width
        return self._float64_widths[typename]
