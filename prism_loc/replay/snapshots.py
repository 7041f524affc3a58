"""The snapshots a replay session seeks with: when one is due, which one restores a time, which an event voids.

A snapshot at stamp S holds the state after everything on the timeline with stamp <= S and nothing later
(the session takes it only then). One at -inf, taken before the first message, is always there, so every
time has a snapshot at or before it.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass
class Snapshot:
    stamp: float  # s; -inf: before the first message
    estimator: Any  # the estimator's own snapshot()
    lengths: tuple[int, ...]  # of the session's histories, in the session's order
    params: Any  # the parameters in effect
    counts: dict[str, int]  # the session's message counters


class SnapshotStore:
    """Snapshots sorted by stamp, at least `interval` s of log time apart."""

    def __init__(self, initial: Snapshot, interval: float) -> None:
        if not math.isinf(initial.stamp):
            raise ValueError("the first snapshot must be the one before the first message (stamp -inf)")
        self.interval = float(interval)
        self._items = [initial]
        self._stamps = [initial.stamp]

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[Snapshot]:
        return iter(self._items)

    def due(self, stamp: float) -> bool:
        """Whether a snapshot at `stamp` is wanted: none yet after -inf, or the latest before it is `interval` old."""
        latest = self._stamps[bisect.bisect_right(self._stamps, stamp) - 1]
        return math.isinf(latest) or stamp - latest >= self.interval

    def add(self, snapshot: Snapshot) -> None:
        index = bisect.bisect_right(self._stamps, snapshot.stamp)
        self._items.insert(index, snapshot)
        self._stamps.insert(index, snapshot.stamp)

    def latest_usable(self, stamp: float, capacities: Sequence[int]) -> Snapshot:
        """The latest snapshot at or before `stamp` whose histories are still held (lengths <= capacities)."""
        index = bisect.bisect_right(self._stamps, stamp) - 1
        while index > 0 and any(n > c for n, c in zip(self._items[index].lengths, capacities, strict=True)):
            index -= 1
        return self._items[index]

    def drop_from(self, stamp: float) -> None:
        """Void the snapshots at or after `stamp` (an event there is not in them); the one at -inf stays."""
        keep = max(bisect.bisect_left(self._stamps, stamp), 1)
        del self._items[keep:], self._stamps[keep:]

    def latest_lengths(self) -> tuple[int, ...]:
        return self._items[-1].lengths
