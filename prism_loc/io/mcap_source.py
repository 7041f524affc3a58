"""ROS 2 MCAP files read with the `mcap` library, decoded by mcap-ros2-support from the ros2msg schemas
stored in the file (no ROS installation, no type store).

The index comes from the summary section (Statistics + Channel records, MCAP spec "Summary Section"),
so opening a file reads a few kB at its end; reading from a time uses the chunk indexes to seek.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from prism_loc.errors import UserError
from prism_loc.io.log_base import LogIndex, LogReader, TopicInfo, seconds
from prism_loc.io.ros_convert import normalize_ros_type

MCAP_MAGIC = b"\x89MCAP0\r\n"  # MCAP spec "Magic": first and last 8 bytes of every complete file


def check_mcap_file(path: str) -> None:
    """UserError unless `path` starts and ends with the MCAP magic."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise UserError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        f.seek(max(0, size - len(MCAP_MAGIC)))
        tail = f.read(len(MCAP_MAGIC))
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise UserError(f"{path}: truncated MCAP file (no footer; the recording was probably interrupted)")


class McapLogReader(LogReader):
    """One ROS 2 `.mcap` file (plain, or the single file of a rosbag2 folder)."""

    def __init__(self, path: str, format: str = "mcap") -> None:
        self.path = str(path)
        check_mcap_file(self.path)
        self._file = open(self.path, "rb")  # kept open for seeking; closed by close()
        self._reader = make_reader(self._file, decoder_factories=[DecoderFactory()])
        try:
            self.index = self._index_from_summary(format)
        except McapError as exc:
            self.close()
            raise UserError(f"{self.path}: unreadable MCAP summary ({exc})") from exc
        super().__init__()

    def close(self) -> None:
        self._file.close()

    def _index_from_summary(self, format: str) -> LogIndex:
        summary = self._reader.get_summary()
        if summary is None or summary.statistics is None:
            return self._index_by_scanning(format)
        stats = summary.statistics
        topics: dict[str, TopicInfo] = {}
        for channel_id, channel in sorted(summary.channels.items()):
            count = stats.channel_message_counts.get(channel_id, 0)
            self._add_topic(topics, channel, summary.schemas.get(channel.schema_id), count)
        start, end = (seconds(stats.message_start_time), seconds(stats.message_end_time))
        if stats.message_count == 0:
            start = end = 0.0
        return LogIndex(self.path, format, topics, start, end, end - start)

    def _index_by_scanning(self, format: str) -> LogIndex:
        """No summary (or no statistics): count messages by reading every record once, without decoding."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        first, last = None, None
        with open(self.path, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Message):
                        counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                        first = record.log_time if first is None else min(first, record.log_time)
                        last = record.log_time if last is None else max(last, record.log_time)
                    elif isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
            except McapError as exc:
                raise UserError(f"{self.path}: truncated or corrupt MCAP file ({exc})") from exc
        topics: dict[str, TopicInfo] = {}
        for channel_id, channel in sorted(channels.items()):
            self._add_topic(topics, channel, schemas.get(channel.schema_id), counts.get(channel_id, 0))
        start, end = (seconds(first), seconds(last)) if first is not None else (0.0, 0.0)
        note = "the file has no summary section: topics and counts were found by scanning the whole file"
        return LogIndex(self.path, format, topics, start, end, end - start, notes=[note])

    @staticmethod
    def _add_topic(topics: dict[str, TopicInfo], channel: Channel, schema: Schema | None, count: int) -> None:
        # A channel whose messages are not CDR with a ros2msg schema cannot be decoded here: give it a
        # type name that no converter claims, so it is listed and counted as unsupported.
        if schema is None or channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
            described = f"{schema.name}, {schema.encoding} schema" if schema else "no schema"
            ros_type = f"{described}, {channel.message_encoding or 'unknown'} encoding"
        else:
            ros_type = normalize_ros_type(schema.name)
        if channel.topic in topics:
            topics[channel.topic].count += count
        else:
            topics[channel.topic] = TopicInfo(channel.topic, ros_type, count)

    def _decoded(self, topics: list[str], start_ns: int | None, end_ns: int | None) -> Iterator[tuple[str, int, Any]]:
        try:
            for _, channel, message, decoded in self._reader.iter_decoded_messages(
                topics=topics, starting_at=start_ns, ending_before=end_ns, log_time_order=True
            ):
                yield channel.topic, message.log_time, decoded
        except UserError:
            raise
        except Exception as exc:  # mcap, zstd and the CDR decoder each raise their own types
            raise UserError(f"{self.path}: corrupt MCAP data ({type(exc).__name__}: {exc})") from exc
