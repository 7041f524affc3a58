"""iter_log_time_order yields what mcap's own log-time-ordered reader yields, in the same order, on chunks that
overlap in time with many equal log times (where only the tie-break by chunk offset and index decides)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import SeekingReader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from prism_loc.io import mcap_order
from prism_loc.io.mcap_order import chunk_messages, iter_log_time_order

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


def _chunks(path: Path) -> list[Chunk]:
    with open(path, "rb") as stream:
        reader = SeekingReader(stream)
        out = []
        for index in reader.get_summary().chunk_indexes:
            stream.seek(index.chunk_start_offset + 1 + 8)
            out.append(Chunk.read(mcap_order.ReadDataStream(stream)))
    return out


def _mcaps_messages(chunk: Chunk, skip: set[int]) -> list[tuple[int, Message]]:
    records = enumerate(breakup_chunk(chunk))
    return [(i, r) for i, r in records if isinstance(r, Message) and r.channel_id not in skip]


def _raw_chunk(records: bytes) -> Chunk:
    return Chunk(
        compression="", data=records, message_start_time=0, message_end_time=0, uncompressed_crc=0,
        uncompressed_size=len(records),
    )  # fmt: skip


def _message_record(channel_id: int, log_time: int, data: bytes) -> bytes:
    body = channel_id.to_bytes(2, "little") + (7).to_bytes(4, "little") + log_time.to_bytes(8, "little")
    body += (log_time + 1).to_bytes(8, "little") + data
    return b"\x05" + len(body).to_bytes(8, "little") + body


def test_chunk_messages_reads_what_breakup_chunk_reads_on_the_samples(monkeypatch):
    fallbacks = []
    broken_up = mcap_order._broken_up
    monkeypatch.setattr(mcap_order, "_broken_up", lambda *a: fallbacks.append(a) or broken_up(*a))
    chunks = _chunks(ROOT / "maps/sample3d/drive.mcap") + _chunks(ROOT / "maps/sample/drive.mcap")
    for chunk in chunks:
        for skip in (set(), {1, 3}):
            assert chunk_messages(chunk, skip) == _mcaps_messages(chunk, skip)
    assert len(chunks) > 10
    assert 0 < len(fallbacks) < len(chunks)  # the chunks holding Channel / Schema records take mcap's path


@pytest.mark.parametrize("cut", [1, 5, 9, 20, 30])
def test_a_cut_short_or_odd_chunk_is_read_or_refused_as_mcap_does(cut):
    records = _message_record(1, 10, b"abc") + _message_record(2, 11, b"") + _message_record(1, 12, b"xyz" * 9)
    for data in (records[:-cut], records + b"\x7f" + (3).to_bytes(8, "little") + b"pad", records[: 9 + 22 + 3]):
        chunk = _raw_chunk(data)
        try:
            expected = _mcaps_messages(chunk, set())
        except Exception as exc:  # noqa: BLE001 (whatever mcap raises, the same must come out)
            with pytest.raises(type(exc)):
                chunk_messages(chunk, set())
        else:
            assert chunk_messages(chunk, set()) == expected
    assert [m.data for _, m in chunk_messages(_raw_chunk(records), set())] == [b"abc", b"", b"xyz" * 9]
    assert [i for i, _ in chunk_messages(_raw_chunk(records), {2})] == [0, 2]


def test_chunk_messages_on_zstd_chunks_with_crc():
    out = io.BytesIO()
    writer = Writer(out, chunk_size=512, compression=CompressionType.ZSTD)
    writer.start()
    channel = writer.register_channel("/a", "cdr", writer.register_schema("s", "ros2msg", b""))
    for i in range(200):
        writer.add_message(channel, log_time=i, data=bytes([i % 256]) * (i % 17), publish_time=i)
    writer.finish()
    out.seek(0)
    reader = SeekingReader(out)
    chunks = []
    for index in reader.get_summary().chunk_indexes:
        out.seek(index.chunk_start_offset + 1 + 8)
        chunks.append(Chunk.read(mcap_order.ReadDataStream(out)))
    assert len(chunks) > 3 and chunks[0].compression == "zstd"
    got = [m for chunk in chunks for m in chunk_messages(chunk, set(), validate_crc=True)]
    assert [m.data for _, m in got] == [bytes([i % 256]) * (i % 17) for i in range(200)]
