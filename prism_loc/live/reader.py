"""A live stream behind the `LogReader` interface, so a session wires and decodes it as it does a log.

The index is the server's advertised channels (topic -> ROS type from the ros2msg schema name), taken when
the session opens. Each message is decoded by its own channel's schema with the log path's decoders
(`mcap_source.schema_decoder`: the compiled CDR reader, mcap_ros2 behind it) and converted and checked by
`LogReader.convert`, so a schema that fails to parse, bytes of the wrong size or values out of range skip that
message and are counted with their reason (`skipped`, `skip_reasons`), never the end of the session. Messages the
stream dropped because the estimator was behind are counted there too.

`poll(timeout)` takes the next message off the stream (the session's thread); `messages()` (what a session reads
while it opens: /tf_static, /tf for the odometry frame) only looks at what waits in the stream, without taking it.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from typing import Any

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from prism_loc.io.log_base import Decode, LogIndex, LogMessage, LogReader, TopicInfo, seconds
from prism_loc.io.mcap_source import decode_with, schema_decoder
from prism_loc.io.ros_convert import normalize_ros_type
from prism_loc.live.protocol import ChannelInfo
from prism_loc.live.stream import LiveStream, RawMessage

FORMAT = "foxglove-websocket"


def channel_type(channel: ChannelInfo) -> str:
    """The ROS type of a channel's messages, or a description no converter claims (so the topic is unsupported)."""
    if channel.encoding != "cdr" or channel.schema_encoding != "ros2msg":
        return f"{channel.schema_name}, {channel.schema_encoding or 'no'} schema, {channel.encoding} encoding"
    return normalize_ros_type(channel.schema_name)


class LiveLogReader(LogReader):
    def __init__(self, url: str, channels: list[ChannelInfo], stream: LiveStream) -> None:
        self.path = url
        self.stream = stream
        topics: dict[str, TopicInfo] = {}
        for channel in channels:
            topics.setdefault(channel.topic, TopicInfo(channel.topic, channel_type(channel), 0))
        waiting = stream.waiting()
        start = seconds(waiting[0].log_ns) if waiting else 0.0
        self.index = LogIndex(url, FORMAT, topics, start, start, 0.0)
        self._factory = DecoderFactory()
        self._decoders: dict[tuple[str, str, bytes], Any] = {}  # (encoding, schema name, schema) -> decoder
        self._dropped_seen: dict[str, int] = {}
        self.closed = False
        super().__init__()

    # --- the session's thread -------------------------------------------------------------------------
    def poll(self, timeout: float) -> LogMessage | None:
        """The next usable message, waiting up to `timeout` s for one to arrive; None when none did (or it was
        unusable: skipped and counted)."""
        self._count_drops()
        raw = self.stream.get(timeout)
        if raw is None:
            return None
        return self._message(raw)

    def close(self) -> None:
        self.closed = True

    def _message(self, raw: RawMessage) -> LogMessage | None:
        info = self.index.topics.get(raw.topic)
        if info is None or raw.topic in self.unsupported_topics:
            return None  # not a topic the session asked for
        log_time = seconds(raw.log_ns)
        info.count += 1
        self.index.end = max(self.index.end, log_time)
        self.index.duration = self.index.end - self.index.start
        if channel_type(raw.channel) != info.ros_type:
            why = f"re-advertised as {channel_type(raw.channel)}, not the {info.ros_type} the session opened with"
            self._skip(raw.topic, raw.log_ns, 0, ValueError(why))
            return None
        return self.convert(raw.topic, raw.log_ns, 0, functools.partial(self._decode, raw))

    def _decode(self, raw: RawMessage) -> Any:
        channel = raw.channel
        key = (channel.encoding, channel.schema_name, channel.schema)
        decoder = self._decoders.get(key)
        if decoder is None:
            schema = Schema(
                id=channel.id, name=channel.schema_name, encoding=channel.schema_encoding, data=channel.schema
            )
            decoder = self._decoders[key] = schema_decoder(self._factory, channel.encoding, schema)
        return decode_with(decoder, raw.data)

    def _skip(self, topic: str, log_ns: int, k: int, exc: BaseException) -> None:
        super()._skip(topic, log_ns, k, exc)
        self._skipped_ids.clear()  # a live message is read once: no ids to keep for a second reading

    def _count_drops(self) -> None:
        for topic, dropped in self.stream.dropped().items():
            new = dropped - self._dropped_seen.get(topic, 0)
            if new > 0 and topic in self.index.topics:
                self._dropped_seen[topic] = dropped
                self.skipped[topic] = self.skipped.get(topic, 0) + new
                self.skip_reasons.setdefault(
                    topic,
                    f"{topic}: dropped from the live queue (the estimator fell behind; the newest messages are kept)",
                )

    # --- LogReader, while the session opens ----------------------------------------------------------
    def _decoded(
        self, topics: list[str], start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[str, int, Decode]]:
        wanted = set(topics)
        for raw in self.stream.waiting():
            if raw.topic in wanted and channel_type(raw.channel) == self.index.topics[raw.topic].ros_type:
                yield raw.topic, raw.log_ns, functools.partial(self._decode, raw)

    def topic_times(self) -> dict[str, tuple[float, float]]:
        return {}
