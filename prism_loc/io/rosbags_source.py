"""rosbag2 sqlite3 bags (folder or bare `.db3`) and ROS 1 `.bag` files, read with the `rosbags` library.

rosbag2's sqlite3 storage keeps no message definitions, so those bags are decoded with rosbags' ROS 2
Humble type store (the distribution the shared sample was recorded with). ROS 1 bags carry each
connection's full msgdef, which rosbags' AnyReader registers itself; rosbags names ROS 1 types the
ROS 2 way (sensor_msgs/msg/LaserScan) and gives every stamp as (sec, nanosec).

Messages are read raw and deserialised one by one as `LogReader.messages` asks, so one message that does
not deserialise (corrupt bytes, a type that differs from Humble's) is skipped and counted; a file that
cannot be read on (a damaged chunk or database page) is one UserError naming the file.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from prism_loc.errors import BadMessage, UserError
from prism_loc.io.log_base import Decode, LogIndex, LogReader, TopicInfo, one_line, seconds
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
            raise UserError(f"{self.path}: cannot read this {format} log ({one_line(str(exc))})") from exc
        except Exception as exc:  # sqlite, struct, UTF-8 and decompression errors on a damaged file
            raise UserError(
                f"{self.path}: cannot read this {format} log ({type(exc).__name__}: {one_line(str(exc))})"
            ) from exc
        self.index = self._build_index(format)
        super().__init__()
        self.adopt_stamp_clock()

    def close(self) -> None:
        if self._open:
            self._reader.close()
            self._open = False

    def _build_index(self, format: str) -> LogIndex:
        topics: dict[str, TopicInfo] = {}
        notes: list[str] = []
        for connection in self._reader.connections:
            ros_type = normalize_ros_type(connection.msgtype)
            known = topics.get(connection.topic)
            if known is None:
                topics[connection.topic] = TopicInfo(connection.topic, ros_type, connection.msgcount)
                continue
            known.count += connection.msgcount
            if ros_type != known.ros_type:
                notes.append(
                    f"topic {connection.topic} is carried on connections of two types, {known.ros_type} and "
                    f"{ros_type}: read as {known.ros_type}; its {ros_type} messages are skipped and counted"
                )
        if sum(info.count for info in topics.values()) == 0:
            start = end = 0.0
        else:
            # rosbags reports end_time one ns past the last message (an exclusive bound).
            start, end = seconds(self._reader.start_time), seconds(self._reader.end_time - 1)
        return LogIndex(self.path, format, topics, start, end, end - start, notes=notes)

    def _decoded(
        self, topics: list[str], start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[str, int, Decode]]:
        connections = [c for c in self._reader.connections if c.topic in topics]
        if not connections:
            return  # AnyReader.messages(()) would mean every connection
        last_ns = None
        try:
            for connection, log_ns, raw in self._reader.messages(connections, start=start_ns, stop=end_ns):
                last_ns = log_ns
                yield connection.topic, log_ns, functools.partial(self._deserialize, connection, raw)
        except UserError:
            raise
        except Exception as exc:  # storage, sqlite and decompression errors each have their own types
            where = "" if last_ns is None else f" after log time {seconds(last_ns):.9f} s"
            raise UserError(
                f"{self.path}: corrupt log data{where} ({type(exc).__name__}: {one_line(str(exc))})"
            ) from exc

    def _deserialize(self, connection: Any, raw: bytes) -> Any:
        topic_type = self.index.topics[connection.topic].ros_type
        if normalize_ros_type(connection.msgtype) != topic_type:
            raise BadMessage(
                f"its connection carries {normalize_ros_type(connection.msgtype)}, not the topic's {topic_type}; "
                f"not read as the other type"
            )
        try:
            return self._reader.deserialize(raw, connection.msgtype)
        except (SerdeError, TypesysError, *ROSBAGS_ERRORS) as exc:
            raise BadMessage(f"does not deserialise ({one_line(str(exc))})") from exc
        except KeyError as exc:  # the type store lacks a type this connection names
            raise BadMessage(f"type {exc} is not in the ROS 2 Humble type store") from exc
