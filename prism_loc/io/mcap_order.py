"""The messages of an indexed MCAP in log-time order, as mcap's `SeekingReader.iter_messages(log_time_order=True)`
yields them, with tuple keys.

mcap 1.6 merges its chunks with a heap of wrapper objects ordered by a Python `__lt__` (mcap/_message_queue.py):
about 10 comparisons a message, each several Python calls, a quarter of the reading on a laser2d replay (the
profile in benchmarks/README.md, "replay"). Its order is a total one: a message by (log time, chunk start offset,
index in the chunk), a chunk by (message_start_time, chunk start offset) before its messages can be compared with
others. The same keys as tuples compare in C, so the messages come out in the same order (tests/test_mcap_order.py
checks it against mcap on overlapping chunks with equal log times).
"""

from __future__ import annotations

import heapq
import io
import struct
from collections.abc import Iterable, Iterator
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Message, Schema
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream
from mcap.summary import Summary

CHUNK = -1  # the index in a chunk's heap key: a chunk sorts before a message of its own offset and log time
_RECORD = struct.Struct("<BQ").unpack_from  # opcode, length
_MESSAGE = struct.Struct("<HIQQ").unpack_from  # channel_id, sequence, log_time, publish_time
MESSAGE_HEAD = 22  # bytes of a Message record before its data


def chunk_messages(chunk: Chunk, skip: set[int], validate_crc: bool = False) -> list[tuple[int, Message]]:
    """(index in the chunk, Message) of the messages in `chunk` whose channel id is not in `skip`, as mcap's
    `breakup_chunk` reads them (index = position among its records).

    breakup_chunk reads every field through a Python call (ReadDataStream.read1/read8/...), a quarter of reading a
    3D log with 200 Hz IMU (issue 22). Here a chunk of Message records only, each within the chunk, is read with
    two unpack_from per record; any other chunk (Channel / Schema / unknown records, a length running past the end)
    is left to breakup_chunk, so what mcap accepts, refuses or reads short stays exactly as it was.
    """
    stream, size = get_chunk_data_stream(chunk, validate_crc=validate_crc)
    data = stream.read(size)
    out: list[tuple[int, Message]] = []
    pos = i = 0
    while pos < size:
        if size - pos < 9:
            return _broken_up(chunk, skip, validate_crc)
        opcode, length = _RECORD(data, pos)
        start, pos = pos + 9, pos + 9 + length
        if opcode != Opcode.MESSAGE or length < MESSAGE_HEAD or pos > size:
            return _broken_up(chunk, skip, validate_crc)
        channel_id, sequence, log_time, publish_time = _MESSAGE(data, start)
        if channel_id not in skip:
            message = Message(channel_id, log_time, data[start + MESSAGE_HEAD : pos], publish_time, sequence)
            out.append((i, message))
        i += 1
    return out


def _broken_up(chunk: Chunk, skip: set[int], validate_crc: bool) -> list[tuple[int, Message]]:
    records = enumerate(breakup_chunk(chunk, validate_crc=validate_crc))
    return [(i, r) for i, r in records if isinstance(r, Message) and r.channel_id not in skip]


def chunks_matching(
    summary: Summary, topics: set[str] | None, starting_at: int | None, ending_before: int | None
) -> list[ChunkIndex]:
    """The chunks that may hold a message of `topics` in [starting_at, ending_before) ns (mcap.reader's
    _chunks_matching_topics): a chunk without message indexes may hold any topic."""
    out = []
    for chunk in summary.chunk_indexes:
        if starting_at is not None and chunk.message_end_time < starting_at:
            continue
        if ending_before is not None and chunk.message_start_time >= ending_before:
            continue
        offsets = chunk.message_index_offsets
        if topics is None or not offsets or any(summary.channels[c].topic in topics for c in offsets):
            out.append(chunk)
    return out


def iter_log_time_order(
    reader: SeekingReader,
    stream: io.BufferedReader,
    topics: Iterable[str] | None,
    starting_at: int | None = None,
    ending_before: int | None = None,
    validate_crcs: bool = False,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """(schema, channel, message) of `topics` in [starting_at, ending_before) ns, in mcap's log-time order."""
    wanted = None if topics is None else set(topics)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:  # no index to seek by: mcap reads the stream linearly
        yield from reader.iter_messages(
            topics=None if wanted is None else sorted(wanted),
            starting_at=starting_at,
            ending_before=ending_before,
            log_time_order=True,
        )
        return
    # the channels not wanted, by id: a message on an id the summary lacks still meets the KeyError below
    skip = set() if wanted is None else {i for i, c in summary.channels.items() if c.topic not in wanted}
    heap: list[tuple[int, int, int, Any]] = [
        (chunk.message_start_time, chunk.chunk_start_offset, CHUNK, chunk)
        for chunk in chunks_matching(summary, wanted, starting_at, ending_before)
    ]
    # Keys are unique (one chunk per offset, one message per index), so items are never compared; a summary that
    # lists a chunk twice fails on comparing them (a TypeError, which mcap_source reports as corrupt MCAP data).
    heapq.heapify(heap)
    while heap:
        _, offset, index, item = heapq.heappop(heap)
        if index != CHUNK:
            yield item
            continue
        stream.seek(offset + 1 + 8, io.SEEK_SET)  # past the chunk record's opcode (1 byte) and length (8)
        chunk = Chunk.read(ReadDataStream(stream))
        for i, record in chunk_messages(chunk, skip, validate_crc=validate_crcs):
            channel = summary.channels[record.channel_id]
            t = record.log_time
            if (starting_at is not None and t < starting_at) or (ending_before is not None and t >= ending_before):
                continue
            schema = None if channel.schema_id == 0 else summary.schemas[channel.schema_id]
            heapq.heappush(heap, (t, offset, i, (schema, channel, record)))
