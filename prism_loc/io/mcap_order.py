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
from collections.abc import Iterable, Iterator
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary

CHUNK = -1  # the index in a chunk's heap key: a chunk sorts before a message of its own offset and log time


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
        for i, record in enumerate(breakup_chunk(chunk, validate_crc=validate_crcs)):
            if not isinstance(record, Message):
                continue
            channel = summary.channels[record.channel_id]
            if wanted is not None and channel.topic not in wanted:
                continue
            t = record.log_time
            if (starting_at is not None and t < starting_at) or (ending_before is not None and t >= ending_before):
                continue
            schema = None if channel.schema_id == 0 else summary.schemas[channel.schema_id]
            heapq.heappush(heap, (t, offset, i, (schema, channel, record)))
