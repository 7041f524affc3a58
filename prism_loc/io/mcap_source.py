"""ROS 2 MCAP files read with the `mcap` library, decoded by mcap-ros2-support from the ros2msg schemas
stored in the file (no ROS installation, no type store).

The index comes from the summary section (Statistics + Channel records, MCAP spec "Summary Section"),
so opening a file reads a few kB at its end; reading from a time uses the chunk indexes to seek.

Messages are read raw (`iter_messages`) and each one is decoded here with its schema's decoder
(mcap_ros2's DecoderFactory parses the schema, `cdr_decode` compiles it into a faster decoder; one per schema), so one message with corrupt CDR, or a schema whose
fields differ from the type it names, is skipped and counted by `LogReader.messages` while the rest of
the log is read. A file the mcap library cannot read on (a chunk that does not decompress, a record cut
short) is one UserError naming the file.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import struct
from collections.abc import Callable, Iterator
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, MessageIndex, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from prism_loc.errors import BadMessage, UserError
from prism_loc.io.cdr_decode import Unsupported, compile_decoder
from prism_loc.io.log_base import Decode, LogIndex, LogReader, TopicInfo, one_line, seconds
from prism_loc.io.mcap_order import iter_log_time_order
from prism_loc.io.ros_convert import normalize_ros_type

MCAP_MAGIC = b"\x89MCAP0\r\n"  # MCAP spec "Magic": first and last 8 bytes of every complete file
# MCAP spec "Header" (opcode 1 + length 8 + two empty strings 4 + 4) and "Footer" (1 + 8 + 8 + 8 + 4):
# the smallest complete file is magic, header, footer, magic.
MIN_MCAP_SIZE = 8 + 17 + 29 + 8  # bytes


FOOTER_OPCODE, FOOTER_LENGTH = 0x02, 20  # MCAP spec "Footer": summary_start u64, summary_offset_start u64, crc u32


def _failure(exc: BaseException) -> str:
    name = "struct.error" if isinstance(exc, struct.error) else type(exc).__name__
    return one_line(f"{name}: {exc}")


def check_mcap_file(path: str) -> None:
    """UserError unless `path` starts and ends with the MCAP magic and can hold a header and a footer."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise UserError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        f.seek(max(0, size - len(MCAP_MAGIC)))
        tail = f.read(len(MCAP_MAGIC))
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise UserError(f"{path}: truncated MCAP file (no footer; the recording was probably interrupted)")
    if size < MIN_MCAP_SIZE:
        raise UserError(
            f"{path}: truncated MCAP file ({size} bytes between the magic strings and the end, "
            f"expected at least {MIN_MCAP_SIZE} for a header and a footer)"
        )
    with open(path, "rb") as f:
        footer_at = size - len(MCAP_MAGIC) - (1 + 8 + FOOTER_LENGTH)
        f.seek(footer_at)
        opcode, length, summary_start, summary_offset_start, _ = struct.unpack("<BQQQI", f.read(1 + 8 + FOOTER_LENGTH))
    if opcode != FOOTER_OPCODE or length != FOOTER_LENGTH:
        raise UserError(f"{path}: truncated or corrupt MCAP file (no Footer record before the closing magic bytes)")
    for name, offset in (("summary_start", summary_start), ("summary_offset_start", summary_offset_start)):
        if offset != 0 and not len(MCAP_MAGIC) <= offset < footer_at:
            raise UserError(
                f"{path}: corrupt MCAP footer ({name} is byte {offset}, expected 0 or a byte before the footer "
                f"at {footer_at})"
            )


def _fast(schema: Schema, decoder: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """The compiled decoder of `schema` (`cdr_decode`: numpy views, about 10x faster), else mcap_ros2's."""
    try:
        return compile_decoder(schema.name, schema.data.decode(), decoder)
    except Unsupported:
        return decoder


class McapLogReader(LogReader):
    """One ROS 2 `.mcap` file (plain, or the single file of a rosbag2 folder)."""

    def __init__(self, path: str, format: str = "mcap") -> None:
        self.path = str(path)
        check_mcap_file(self.path)
        self._size = os.path.getsize(self.path)
        self._file = open(self.path, "rb")  # kept open for seeking; closed by close()
        self._notes: list[str] = []
        self._channel_types: dict[int, str] = {}  # channel id -> the ROS type its schema names
        self._channel_topics: dict[int, str] = {}  # channel id -> its topic
        self._channel_times: dict[int, tuple[int, int]] | None = None  # from a scan: channel -> first, last ns
        self._factory = DecoderFactory()
        self._decoders: dict[int, Callable[[bytes], Any] | str] = {}  # schema id -> decoder, or why none
        try:
            # No record can be longer than the file: a corrupt length fails here instead of allocating it.
            self._reader = SeekingReader(self._file, record_size_limit=self._size)
            self.index = self._index_from_summary(format)
        except UserError:
            self.close()
            raise
        except Exception as exc:  # the summary is untrusted bytes: mcap, struct, UTF-8 and seek errors
            self.close()
            raise UserError(f"{self.path}: unreadable MCAP summary ({_failure(exc)})") from exc
        super().__init__()
        self.adopt_stamp_clock()

    def close(self) -> None:
        self._file.close()

    # -- index ------------------------------------------------------------------------------------
    def _summary(self) -> Summary | None:
        return self._reader.get_summary()

    def _index_from_summary(self, format: str) -> LogIndex:
        summary = self._summary()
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
        return LogIndex(self.path, format, topics, start, end, end - start, notes=self._notes)

    def _index_by_scanning(self, format: str) -> LogIndex:
        """No summary (or no statistics): count messages by reading every record once, without decoding."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        times: dict[int, tuple[int, int]] = {}
        with open(self.path, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False, record_size_limit=self._size).records:
                    if isinstance(record, McapMessage):
                        counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                        lo, hi = times.get(record.channel_id, (record.log_time, record.log_time))
                        times[record.channel_id] = (min(lo, record.log_time), max(hi, record.log_time))
                    elif isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
            except Exception as exc:  # mcap, zstd, struct and UTF-8 errors on a broken file
                raise UserError(f"{self.path}: truncated or corrupt MCAP file ({_failure(exc)})") from exc
        topics: dict[str, TopicInfo] = {}
        for channel_id, channel in sorted(channels.items()):
            self._add_topic(topics, channel, schemas.get(channel.schema_id), counts.get(channel_id, 0))
        self._channel_times = times
        first = min((lo for lo, _ in times.values()), default=None)
        last = max((hi for _, hi in times.values()), default=None)
        start, end = (seconds(first), seconds(last)) if first is not None and last is not None else (0.0, 0.0)
        note = "the file has no summary section: topics and counts were found by scanning the whole file"
        return LogIndex(self.path, format, topics, start, end, end - start, notes=[note, *self._notes])

    def _add_topic(self, topics: dict[str, TopicInfo], channel: Channel, schema: Schema | None, count: int) -> None:
        # A channel whose messages are not CDR with a ros2msg schema cannot be decoded here: give it a
        # type name that no converter claims, so it is listed and counted as unsupported.
        if schema is None or channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
            described = f"{schema.name}, {schema.encoding} schema" if schema else "no schema"
            ros_type = f"{described}, {channel.message_encoding or 'unknown'} encoding"
        else:
            ros_type = normalize_ros_type(schema.name)
        self._channel_types[channel.id] = ros_type
        self._channel_topics[channel.id] = channel.topic
        known = topics.get(channel.topic)
        if known is None:
            topics[channel.topic] = TopicInfo(channel.topic, ros_type, count)
            return
        known.count += count
        if ros_type != known.ros_type:
            self._notes.append(
                f"topic {channel.topic} is carried on channels of two types, {known.ros_type} and {ros_type} "
                f"(channel {channel.id}): read as {known.ros_type}; its {ros_type} messages are skipped and counted"
            )

    def _file_topic_times(self) -> dict[str, tuple[float, float]]:
        """Per-topic first and last log time from the MCAP message indexes (one record per chunk and channel
        holding each message's log time; spec "Message Index"), read only for the chunks that can hold a
        channel's first or last message. A file without them (no summary, unindexed chunks, a broken index)
        falls back to a scan of the log times (already made when the index was built by scanning)."""
        by_channel = self._channel_times
        if by_channel is None:
            try:
                by_channel = self._times_from_message_indexes()
            except Exception:  # a corrupt message index: the scan below reads the messages themselves
                by_channel = None
        if by_channel is None:
            return super()._file_topic_times()
        per_topic: dict[str, tuple[int, int]] = {}
        for channel_id, (lo, hi) in by_channel.items():
            topic = self._channel_topics.get(channel_id)
            if topic is None:
                continue
            old_lo, old_hi = per_topic.get(topic, (lo, hi))
            per_topic[topic] = (min(old_lo, lo), max(old_hi, hi))
        return {topic: (seconds(lo), seconds(hi)) for topic, (lo, hi) in per_topic.items()}

    def _times_from_message_indexes(self) -> dict[int, tuple[int, int]] | None:
        summary = self._summary()
        if summary is None or not summary.chunk_indexes:
            return None
        holding: dict[int, list[Any]] = {}  # channel id -> the chunk indexes whose chunk holds it
        for chunk in summary.chunk_indexes:
            if not chunk.message_index_offsets:
                return None  # a chunk without message indexes: which channels it holds is unknown
            for channel_id in chunk.message_index_offsets:
                holding.setdefault(channel_id, []).append(chunk)
        times: dict[int, tuple[int, int]] = {}
        for channel_id, chunks in holding.items():
            first = last = None
            # A chunk's message_start_time bounds every message in it: once it passes the best first time
            # found, no later chunk can hold an earlier message (and the same for the last time).
            for chunk in sorted(chunks, key=lambda c: c.message_start_time):
                if first is not None and chunk.message_start_time > first:
                    break
                stamps = self._message_index_times(chunk.message_index_offsets[channel_id], channel_id)
                if stamps:
                    first = min(stamps) if first is None else min(first, min(stamps))
            for chunk in sorted(chunks, key=lambda c: c.message_end_time, reverse=True):
                if last is not None and chunk.message_end_time < last:
                    break
                stamps = self._message_index_times(chunk.message_index_offsets[channel_id], channel_id)
                if stamps:
                    last = max(stamps) if last is None else max(last, max(stamps))
            if first is not None and last is not None:
                times[channel_id] = (first, last)
        return times

    def _message_index_times(self, offset: int, channel_id: int) -> list[int]:
        self._file.seek(offset)
        record = next(StreamReader(self._file, skip_magic=True, record_size_limit=self._size).records)
        if not isinstance(record, MessageIndex) or record.channel_id != channel_id:
            raise McapError(f"expected the message index of channel {channel_id} at byte {offset}")
        return [log_time for log_time, _ in record.records]

    # -- messages ---------------------------------------------------------------------------------
    def _decoded(
        self, topics: list[str], start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[str, int, Decode]]:
        last_ns = None
        try:
            # validate_crcs as the SeekingReader was made (mcap's default, False)
            for schema, channel, message in iter_log_time_order(self._reader, self._file, topics, start_ns, end_ns):
                last_ns = message.log_time
                yield channel.topic, message.log_time, functools.partial(self._decode, schema, channel, message)
        except UserError:
            raise
        except Exception as exc:  # mcap, zstd, lz4, struct and UTF-8 errors each have their own types
            where = "" if last_ns is None else f" after log time {seconds(last_ns):.9f} s"
            raise UserError(f"{self.path}: corrupt MCAP data{where} ({_failure(exc)})") from exc

    def _decode(self, schema: Schema | None, channel: Channel, message: McapMessage) -> Any:
        """One message's ROS object; BadMessage (skipped and counted) when its channel or schema is unusable."""
        topic_type = self.index.topics[channel.topic].ros_type
        channel_type = self._channel_types.get(channel.id, "an unknown type")
        if channel_type != topic_type:
            raise BadMessage(
                f"its channel {channel.id} carries {channel_type}, not the topic's {topic_type}; "
                f"not read as the other type"
            )
        if schema is None:
            raise BadMessage(f"channel {channel.id} has no schema")
        decoder = self._decoders.get(schema.id)
        if decoder is None:
            decoder = self._decoders[schema.id] = schema_decoder(self._factory, channel.message_encoding, schema)
        return decode_with(decoder, message.data)


def schema_decoder(factory: DecoderFactory, message_encoding: str, schema: Schema) -> Callable[[bytes], Any] | str:
    """The decoder of messages in `message_encoding` with `schema` (an MCAP Schema record: a log's, or a live
    channel's), or why there is none: the text of the BadMessage each such message is skipped with."""
    try:
        # The vendored rosidl parser prints each bad line to stderr before raising: the reason we
        # record says it once, in the skip summary, instead of lines of noise on the console.
        with contextlib.redirect_stderr(io.StringIO()):
            decoder = factory.decoder_for(message_encoding, schema)
        if decoder is None:
            return f"no decoder for {message_encoding} messages with a {schema.encoding} schema"
        return _fast(schema, decoder)
    except Exception as exc:  # the schema text is untrusted: the msg parser raises many types
        return f"schema {schema.name} (id {schema.id}) cannot be parsed ({_failure(exc)})"


def decode_with(decoder: Callable[[bytes], Any] | str, data: bytes) -> Any:
    """One message's ROS object by `schema_decoder`'s result; BadMessage when there is no decoder or bad CDR."""
    if isinstance(decoder, str):
        raise BadMessage(decoder)
    try:
        return decoder(data)
    except McapError as exc:
        raise BadMessage(f"undecodable CDR ({_failure(exc)})") from exc
