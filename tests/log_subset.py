"""A copy of an MCAP log with some of its topics only: the same schemas, channels and message bytes, so a test can
ask what a command does with a log that lacks IMU, odometry or /initialpose without generating a world."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer


def subset_log(source: Path, out: Path, topics: Iterable[str], seconds: float | None = None) -> Path:
    """`out`: the messages of `topics` in `source`, in log order (a topic the log lacks is left out), the first
    `seconds` of the log only when given (a latched /tf_static at the start stays)."""
    wanted = set(topics)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    with open(source, "rb") as fin, open(out, "wb") as fout:
        writer = Writer(fout)
        writer.start(profile="ros2", library="tests/log_subset.py")
        reader = make_reader(fin)
        start = reader.get_summary().statistics.message_start_time
        end = None if seconds is None else start + round(seconds * 1e9)
        for schema, channel, message in reader.iter_messages(topics=sorted(wanted), log_time_order=True):
            if end is not None and message.log_time > end:
                break
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return out
