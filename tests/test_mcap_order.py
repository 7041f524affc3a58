"""iter_log_time_order yields what mcap's own log-time-ordered reader yields, in the same order, on chunks that
overlap in time with many equal log times (where only the tie-break by chunk offset and index decides)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from mcap.reader import SeekingReader
from mcap.writer import Writer

from prism_loc.io.mcap_order import iter_log_time_order

ROOT = Path(__file__).resolve().parents[1]


def _overlapping_mcap() -> io.BytesIO:
    """3 channels, 3000 messages with log times drawn from 40 values in random order, ~60-message chunks: every
    chunk spans most of the time range, and a time occurs ~75 times across the chunks."""
    rng = np.random.default_rng(3)
    out = io.BytesIO()
    writer = Writer(out, chunk_size=2048)
    writer.start()
    schema = writer.register_schema("s", "ros2msg", b"")
    channels = [writer.register_channel(f"/t{k}", "cdr", schema) for k in range(3)]
    for i, (t, c) in enumerate(zip(rng.integers(0, 40, 3000), rng.integers(0, 3, 3000), strict=True)):
        writer.add_message(channels[c], log_time=int(t) * 1000, data=i.to_bytes(4, "little") * 4, publish_time=0)
    writer.finish()
    out.seek(0)
    return out


def _keys(items) -> list[tuple[str, int, bytes]]:
    return [(channel.topic, message.log_time, message.data) for _, channel, message in items]


def test_the_order_of_mcaps_own_reader_on_overlapping_chunks_with_ties():
    stream = _overlapping_mcap()
    reader = SeekingReader(stream)
    assert len(reader.get_summary().chunk_indexes) > 20
    windows = [(None, None, None), (["/t0", "/t2"], None, None), (["/t1"], 7000, 31000), (None, 39000, None)]
    for topics, start, end in windows:
        expected = _keys(reader.iter_messages(topics=topics, starting_at=start, ending_before=end))
        got = _keys(iter_log_time_order(reader, stream, topics, start, end))
        assert len(expected) > 50
        assert got == expected  # also among the ~75 messages of each log time


def test_the_order_of_mcaps_own_reader_on_the_2d_sample():
    with open(ROOT / "maps/sample/drive.mcap", "rb") as stream:
        reader = SeekingReader(stream)
        expected = _keys(reader.iter_messages(topics=["/scan", "/odom", "/tf"]))
        got = _keys(iter_log_time_order(reader, stream, ["/scan", "/odom", "/tf"]))
    assert len(expected) > 1000
    assert got == expected
