"""rosbag2 sqlite3 bags (folder or bare `.db3`) and ROS 1 `.bag` files, read with the `rosbags` library.

rosbag2's sqlite3 storage keeps no message definitions, so those bags are decoded with rosbags' ROS 2
Humble type store (the distribution the shared sample was recorded with). ROS 1 bags carry each
connection's full msgdef, which rosbags' AnyReader registers itself; rosbags names ROS 1 types the
ROS 2 way (sensor_msgs/msg/LaserScan) and gives every stamp as (sec, nanosec).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

from prism_loc.errors import UserError
from prism_loc.io.log_base import LogIndex, LogReader, TopicInfo, seconds
from prism_loc.io.ros_convert import normalize_ros_type

# rosbags reports problems with these; each becomes a one-line UserError naming the file.
try:
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError

    ROSBAGS_ERRORS: tuple[type[BaseException], ...] = (AnyReaderError, Ros1ReaderError, Ros2ReaderError)
except ImportError:  # pragma: no cover - older rosbags
    ROSBAGS_ERRORS = (AnyReaderError,)


class RosbagsLogReader(LogReader):
    """A log rosbags can open: `format` is "rosbag2-sqlite3", "sqlite3" or "ros1-bag"."""

    def __init__(self, path: str, format: str) -> None:
        self.path = str(path)
        self._open = False
        typestore = get_typestore(Stores.ROS2_HUMBLE)
        try:
            self._reader = AnyReader([Path(self.path)], default_typestore=typestore)
            self._reader.open()
            self._open = True
        except ROSBAGS_ERRORS as exc:
            raise UserError(f"{self.path}: cannot read this {format} log ({exc})") from exc
        self.index = self._build_index(format)
        super().__init__()

    def close(self) -> None:
        if self._open:
            self._reader.close()
            self._open = False

    def _build_index(self, format: str) -> LogIndex:
        topics: dict[str, TopicInfo] = {}
        for connection in self._reader.connections:
            ros_type = normalize_ros_type(connection.msgtype)
            if connection.topic in topics:
                topics[connection.topic].count += connection.msgcount
            else:
                topics[connection.topic] = TopicInfo(connection.topic, ros_type, connection.msgcount)
        if sum(info.count for info in topics.values()) == 0:
            start = end = 0.0
        else:
            # rosbags reports end_time one ns past the last message (an exclusive bound).
            start, end = seconds(self._reader.start_time), seconds(self._reader.end_time - 1)
        return LogIndex(self.path, format, topics, start, end, end - start)

    def _decoded(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, Any]]:
        connections = [c for c in self._reader.connections if c.topic in topics]
        if not connections:
            return  # AnyReader.messages(()) would mean every connection
        try:
            for connection, log_ns, raw in self._reader.messages(connections, start=start_ns, stop=end_ns):
                yield connection.topic, log_ns, self._reader.deserialize(raw, connection.msgtype)
        except Exception as exc:  # storage, sqlite and CDR errors each have their own types
            raise UserError(
                f"{self.path}: corrupt log data or a type that differs from ROS 2 Humble's ({exc})"
            ) from exc
