"""Replay a log in header-stamp order, the order estimators need, from the log-time order it was recorded in.

A recorder logs each message when it receives it, so stamps lag log times by transport and processing
delays (in the Olin TurtleBot 4 bag /odom lags by 0.045-0.32 s, /scan by about 1 ms). `Replay` holds
messages in a heap keyed by (stamp, arrival) and releases a message once the log clock has passed its
stamp by `reorder_window`: any later message that lags by at most the window has a later stamp, so the
output is sorted. Ties keep log order.

Decisions (tests in tests/test_replay.py):
- Zero stamps (an unset header) are dropped and counted in `dropped_zero_stamps[topic]`.
- A message that arrives after a message with a later stamp was already released ("late": it lagged by
  more than the window) is DROPPED and counted in `late[topic]` and as skipped by the reader (`LogReader.drop`,
  so `skipped_messages` and the status report it): the output stays sorted, which the estimators require, and
  seeking stays exact (below).
- /tf_static messages (TFMessage.static) are timeless: tf2 applies a static transform at every time, and
  their stamps are often hours old or zero. They are passed on as they arrive, never dropped as late or
  zero-stamped. After a seek those with stamp <= t are skipped like the rest: a consumer starting cold
  takes them from `reader.static_transforms()`.
- Seek: `Replay(reader, topics, start=t)` yields exactly the messages with stamp > t that the full replay
  yields, in the same order. Proof sketch: a message with stamp > t is released at a log time after
  t + window, and whether it is late depends only on released stamps above t; so the suffix depends only on
  messages with stamp > t, which were all logged after t - STAMP_LEAD_TOLERANCE unless a stamp leads its log
  time by more than that (counted in `ahead`). Reading starts there, by the log's index.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from typing import Any

from prism_loc.io.log_base import LogMessage, LogReader
from prism_loc.messages import TFMessage

# s; how far a header stamp may run ahead of its log time (clock offset between the robot's computers
# and the recorder's) and still be replayed exactly after a seek. Olin bag: scan stamps lead by <= 1.2 ms.
STAMP_LEAD_TOLERANCE = 0.2


def stamp_of(msg: Any) -> float:
    """The header stamp of a messages.py dataclass (s); TFMessage: its first transform's; Twist: its stamp."""
    if isinstance(msg, TFMessage):
        return msg.transforms[0].stamp if msg.transforms else 0.0
    return msg.stamp  # every other dataclass has one; Twist's is its log time (ros_convert)


def _is_static(msg: Any) -> bool:
    return isinstance(msg, TFMessage) and msg.static


class Replay:
    """Iterable of LogMessage in stamp order; re-iterating replays again from `start`."""

    def __init__(
        self, reader: LogReader, topics: list[str], start: float | None = None, reorder_window: float = 0.1
    ) -> None:
        if reorder_window < 0:
            raise ValueError(f"reorder_window must be >= 0 s, got {reorder_window}")
        self.reader = reader
        self.topics = list(topics)
        self.start = start
        self.reorder_window = float(reorder_window)
        # Log time the reader seeks to: only messages logged after it can have a stamp > start.
        self.read_from = None if start is None else start - STAMP_LEAD_TOLERANCE
        self._reset()

    def _reset(self) -> None:
        self._order = StampOrder(self.reader, self.reorder_window, start=self.start)
        self._log_time: float | None = None
        self._done = False

    @property
    def progress(self) -> float:
        """Fraction of the log's time span read so far, in [0, 1]; 1 once the replay is exhausted."""
        index = self.reader.index
        if self._done:
            return 1.0
        if self._log_time is None or index.duration <= 0:
            return 0.0
        return min(1.0, max(0.0, (self._log_time - index.start) / index.duration))

    def __iter__(self) -> Iterator[LogMessage]:
        self._reset()
        order = self._order
        for item in self.reader.messages(self.topics, start=self.read_from):
            self._log_time = item.log_time
            yield from order.push(item)
        yield from order.flush()
        self._done = True

    @property
    def dropped_zero_stamps(self) -> dict[str, int]:
        return self._order.dropped_zero_stamps

    @property
    def late(self) -> dict[str, int]:
        return self._order.late

    @property
    def ahead(self) -> int:
        return self._order.ahead

    @property
    def yielded(self) -> int:
        return self._order.yielded


class StampOrder:
    """The stamp-order rule of `Replay` (module docstring), pushed one message at a time: `push(message)` returns
    what it releases, in order, `flush()` the rest at the end. A live stream (`prism_loc.live`) pushes the messages
    as they arrive; `Replay` pushes a log's. `reader.drop` counts a late message as skipped."""

    def __init__(self, reader: Any, reorder_window: float, start: float | None = None) -> None:
        self.reader = reader
        self.window = float(reorder_window)
        self.start = start
        self.dropped_zero_stamps: dict[str, int] = {}
        self.late: dict[str, int] = {}
        self.ahead = 0  # messages whose stamp led their log time by more than STAMP_LEAD_TOLERANCE
        self.yielded = 0
        self._heap: list[tuple[float, int, LogMessage]] = []
        self._released = float("-inf")  # largest stamp released from the heap so far
        self._arrivals = 0
        self._why_late = f"out of order by more than the {self.window:g} s reorder window"

    def push(self, item: LogMessage) -> list[LogMessage]:
        """`item` in; the messages it releases (those no message within the window can precede any more)."""
        heap, out = self._heap, []
        horizon = item.log_time - self.window
        while heap and heap[0][0] <= horizon:
            self._released, _, ready = heapq.heappop(heap)
            out.append(ready)
        stamp = stamp_of(item.msg)
        if stamp - item.log_time > STAMP_LEAD_TOLERANCE:
            self.ahead += 1
        before_start = self.start is not None and stamp <= self.start
        if _is_static(item.msg):
            if not before_start:
                out.append(item)
        elif stamp == 0.0:
            self.dropped_zero_stamps[item.topic] = self.dropped_zero_stamps.get(item.topic, 0) + 1
        elif before_start:
            pass  # before the seek point: not ours, and cannot affect what follows (see module doc)
        elif stamp < self._released:
            self.late[item.topic] = self.late.get(item.topic, 0) + 1
            self.reader.drop(
                item, stamp, f"is {self._released - stamp:.3g} s before one already replayed ({self._why_late})"
            )
        elif stamp <= horizon:
            self._released = stamp  # older than all that waits: out in order at once
            out.append(item)
        else:
            heapq.heappush(heap, (stamp, self._arrivals, item))
        self._arrivals += 1
        self.yielded += len(out)
        return out

    def flush(self) -> list[LogMessage]:
        """What still waits, in stamp order (the end of a log)."""
        out = [heapq.heappop(self._heap)[2] for _ in range(len(self._heap))]
        self.yielded += len(out)
        return out
