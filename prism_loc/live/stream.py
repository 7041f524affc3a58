"""The messages between the socket and the estimator: a bounded queue that keeps the newest and counts drops.

The client's thread `put`s each message as it arrives; the session's thread `get`s them. When the estimator
falls behind (a flood, a slow machine) the queue would grow without end and the estimator would run further and
further in the past: past `max_messages` or `max_bytes` the OLDEST message waiting is dropped and counted per
topic, so the estimator always works on what is recent. Per topic the stream also keeps what the page shows:
messages received, dropped, and when the last one arrived (wall clock) with its log time.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

from prism_loc.live.protocol import ChannelInfo

MAX_MESSAGES = 20_000  # waiting messages; 3D sample: 365 messages per s of log
MAX_BYTES = 512 * 2**20  # bytes waiting; a 64-beam LiDAR's PointCloud2 is ~2 MB


@dataclass(frozen=True)
class RawMessage:
    """One message as it came off the socket: its channel (topic, schema), log time and CDR bytes."""

    channel: ChannelInfo
    log_ns: int
    data: bytes
    received: float = field(default_factory=time.monotonic)  # s, wall clock (monotonic) at arrival

    @property
    def topic(self) -> str:
        return self.channel.topic


@dataclass
class TopicStats:
    received: int = 0
    dropped: int = 0  # dropped from the queue because the estimator was behind
    last_received: float | None = None  # monotonic s
    last_log_ns: int | None = None


class LiveStream:
    """Thread-safe bounded FIFO of RawMessage (see the module docstring); `close()` ends every `get`."""

    def __init__(self, max_messages: int = MAX_MESSAGES, max_bytes: int = MAX_BYTES) -> None:
        if max_messages < 1 or max_bytes < 1:
            raise ValueError(f"a live stream holds at least one message and one byte, not {max_messages}, {max_bytes}")
        self.max_messages, self.max_bytes = int(max_messages), int(max_bytes)
        self._queue: deque[RawMessage] = deque()
        self._bytes = 0
        self._cond = threading.Condition()
        self.stats: dict[str, TopicStats] = {}
        self.closed = False

    def put(self, message: RawMessage) -> None:
        with self._cond:
            stats = self.stats.setdefault(message.topic, TopicStats())
            stats.received += 1
            stats.last_received, stats.last_log_ns = message.received, message.log_ns
            self._queue.append(message)
            self._bytes += len(message.data)
            while len(self._queue) > self.max_messages or (self._bytes > self.max_bytes and len(self._queue) > 1):
                old = self._queue.popleft()
                self._bytes -= len(old.data)
                self.stats[old.topic].dropped += 1
            self._cond.notify()

    def get(self, timeout: float = 0.0) -> RawMessage | None:
        """The oldest waiting message, waiting up to `timeout` s for one; None when none came (or closed)."""
        with self._cond:
            if not self._queue and not self.closed and timeout > 0:
                self._cond.wait(timeout)
            if not self._queue:
                return None
            message = self._queue.popleft()
            self._bytes -= len(message.data)
            return message

    def waiting(self) -> list[RawMessage]:
        """A copy of what waits, oldest first, left in the queue (a session reads its mounts from it at open)."""
        with self._cond:
            return list(self._queue)

    def wait_for_any(self, timeout: float) -> bool:
        """True once a message waits (within `timeout` s)."""
        with self._cond:
            return self._cond.wait_for(lambda: bool(self._queue) or self.closed, timeout) and bool(self._queue)

    def dropped(self) -> dict[str, int]:
        with self._cond:
            return {topic: s.dropped for topic, s in self.stats.items() if s.dropped}

    def snapshot(self) -> dict[str, TopicStats]:
        with self._cond:
            return {topic: TopicStats(**vars(s)) for topic, s in self.stats.items()}

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()
