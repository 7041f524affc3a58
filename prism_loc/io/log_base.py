"""What every log reader offers, whatever the file format: an index, converted messages, topic lookup.

A concrete reader (MCAP, rosbags) supplies the index and an iterator of decoded ROS objects in log-time
order; this base converts them to `prism_loc.messages` dataclasses, refuses unsupported topics by name,
and finds topics by type.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from prism_loc.errors import UserError
from prism_loc.io.ros_convert import from_ros, is_supported, normalize_ros_type
from prism_loc.messages import Transform

# Topic names a ROS 2 system uses by convention (REP-105 / nav2 / robot_localization defaults):
# find_topic prefers them when several topics carry the asked type.
CONVENTIONAL_TOPICS = ("/scan", "/odom", "/tf", "/tf_static", "/map", "/initialpose", "/ground_truth")


@dataclass
class TopicInfo:
    name: str
    ros_type: str  # ROS 2 spelling, e.g. sensor_msgs/msg/LaserScan (ROS 1 names are normalised)
    count: int


@dataclass
class LogIndex:
    path: str
    format: str  # "mcap", "rosbag2-mcap", "rosbag2-sqlite3", "sqlite3", "ros1-bag"
    topics: dict[str, TopicInfo]
    start: float  # s, log time of the first message
    end: float  # s, log time of the last message
    duration: float  # s
    notes: list[str] = field(default_factory=list)  # e.g. "no summary: indexed by scanning the file"


@dataclass
class LogMessage:
    topic: str
    ros_type: str
    log_time: float  # s
    msg: Any  # a prism_loc.messages dataclass


def seconds(ns: int) -> float:
    """Integer ns -> s, computed as sec + nanosec * 1e-9 like a header stamp (ns * 1e-9 rounds differently)."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return sec + nanosec * 1e-9


# ns; float64 seconds near 1.7e9 s (epoch stamps) resolve 238 ns, so many integer ns map to one float.
# Index bounds are widened by this much and the exact decision is made on the float seconds.
BOUND_MARGIN_NS = 10_000


def ns_bound(t: float, side: int) -> int:
    """An integer ns bound around `t` s, BOUND_MARGIN_NS outside it (side -1: below, +1: above)."""
    sec = math.floor(t)
    return sec * 1_000_000_000 + round((t - sec) * 1e9) + side * BOUND_MARGIN_NS


class LogReader:
    """Base of the format readers. Subclasses set `path`, `index` and implement `_decoded(...)`."""

    path: str
    index: LogIndex

    def __init__(self) -> None:
        # Topics whose type has no prism_loc dataclass -> their message count; never converted.
        self.unsupported_topics: dict[str, int] = {
            name: info.count for name, info in self.index.topics.items() if not is_supported(info.ros_type)
        }

    # -- to implement -------------------------------------------------------------------------
    def _decoded(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log_time ns, decoded ROS object) in log-time order, log_time >= start_ns, < end_ns."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    # -- shared ---------------------------------------------------------------------------------
    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def messages(
        self, topics: list[str] | None = None, start: float | None = None, end: float | None = None
    ) -> Iterator[LogMessage]:
        """Converted messages in log-time order with start <= log_time < end (s).

        topics=None yields every supported topic; naming an unsupported or missing topic is a UserError.
        """
        if isinstance(topics, str):
            topics = [topics]
        if topics is None:
            wanted = [t for t in self.index.topics if t not in self.unsupported_topics]
        else:
            for topic in topics:
                info = self._topic(topic)
                if topic in self.unsupported_topics:
                    raise UserError(f"{self.path}: topic {topic} has type {info.ros_type}, which prism_loc cannot read")
            wanted = list(dict.fromkeys(topics))
        if not wanted:
            return
        start_ns = None if start is None else ns_bound(start, -1)
        end_ns = None if end is None else ns_bound(end, +1)
        for topic, log_ns, obj in self._decoded(wanted, start_ns, end_ns):
            log_time = seconds(log_ns)
            if (start is not None and log_time < start) or (end is not None and log_time >= end):
                continue  # the ns bounds are wider than the float bounds; decide in seconds
            ros_type = self.index.topics[topic].ros_type
            yield LogMessage(topic, ros_type, log_time, from_ros(ros_type, obj, topic=topic, log_time=log_time))

    def _topic(self, name: str) -> TopicInfo:
        info = self.index.topics.get(name)
        if info is None:
            have = ", ".join(sorted(self.index.topics)) or "none"
            raise UserError(f"{self.path}: no topic {name} in this log (topics: {have})")
        return info

    def find_topic(self, ros_type: str, name: str | None = None) -> str | None:
        """The topic to read `ros_type` from: `name` if given (checked), else the conventional or first one."""
        ros_type = normalize_ros_type(ros_type)
        if name is not None:
            info = self._topic(name)
            if info.ros_type != ros_type:
                raise UserError(f"{self.path}: topic {name} is {info.ros_type}, expected {ros_type}")
            return name
        candidates = [t for t, info in self.index.topics.items() if info.ros_type == ros_type]
        for conventional in CONVENTIONAL_TOPICS:
            if conventional in candidates:
                return conventional
        return candidates[0] if candidates else None

    def static_transforms(self) -> list[Transform]:
        """Every transform on /tf_static, in log order: the latched TF a consumer starting mid-log needs."""
        info = self.index.topics.get("/tf_static")
        if info is None or info.ros_type != "tf2_msgs/msg/TFMessage":
            return []
        return [t for message in self.messages(["/tf_static"]) for t in message.msg.transforms]
