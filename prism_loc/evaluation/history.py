"""Growing histories of a replay (poses over time, filter updates) that a session cuts back to restore a
snapshot, and that the app and the metrics read as numpy arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from prism_loc.backend import UpdateResult
from prism_loc.evaluation.reference import ReferencePath


class History:
    """Items in processing order, read through a view length.

    Restoring a snapshot cuts the view back (`truncate`) but keeps the items after it: replaying from there
    rewrites them with the same values (same inputs, same results), and a later snapshot ahead of the view
    can still be restored (`capacity` says how far). `discard_after` drops items for good, when an event
    changed what the replay will produce.
    """

    def __init__(self) -> None:
        self._items: list[Any] = []
        self._length = 0
        self._version = 0  # changes with every write: cached arrays are rebuilt when it moved
        self._cache: tuple[int, Any] | None = None

    def __len__(self) -> int:
        return self._length

    @property
    def capacity(self) -> int:
        return len(self._items)

    def append(self, item: Any) -> None:
        if self._length < len(self._items):
            self._items[self._length] = item
        else:
            self._items.append(item)
        self._length += 1
        self._version += 1

    def truncate(self, length: int) -> None:
        if not 0 <= length <= len(self._items):
            raise ValueError(f"cannot view {length} of {len(self._items)} items")
        self._length = length
        self._version += 1

    def discard_after(self, length: int) -> None:
        del self._items[max(length, 0) :]
        self._length = min(self._length, len(self._items))
        self._version += 1

    def items(self) -> list[Any]:
        return self._items[: self._length]

    def _cached(self, build: Any) -> Any:
        if self._cache is None or self._cache[0] != self._version:
            self._cache = (self._version, build(self.items()))
        return self._cache[1]


class PoseHistory(History):
    """Planar poses (x, y, yaw) with their stamps."""

    def add(self, stamp: float, pose: np.ndarray) -> None:
        self.append((float(stamp), np.asarray(pose, dtype=float).reshape(3)))

    def path(self) -> ReferencePath:
        """The viewed entries as a `ReferencePath` (sorted by stamp)."""

        def build(items: list[tuple[float, np.ndarray]]) -> ReferencePath:
            stamps = np.array([stamp for stamp, _ in items], dtype=float)
            return ReferencePath(stamps, np.array([pose for _, pose in items], dtype=float).reshape(-1, 3))

        return self._cached(build)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(K,) stamps and (K, 3) poses, sorted by stamp."""
        path = self.path()
        return path.stamps, path.poses

    def latest_at(self, stamp: float) -> np.ndarray | None:
        """The pose of the last entry with stamp <= `stamp` (a step function: what was published then)."""
        path = self.path()
        index = int(np.searchsorted(path.stamps, stamp, side="right")) - 1
        return None if index < 0 else path.poses[index].copy()

    def at(self, stamp: float) -> np.ndarray | None:
        """The pose interpolated at `stamp`, held constant before the first and after the last entry."""
        path = self.path()
        if len(path) == 0:
            return None
        clamped = min(max(float(stamp), path.stamps[0]), path.stamps[-1])
        poses, _ = path.interpolate(np.array([clamped]), max_gap=math.inf)
        return poses[0]


class StampHistory(History):
    """Stamps (s), e.g. of the sensor messages a session dispatched."""

    def add(self, stamp: float) -> None:
        self.append(float(stamp))

    def arrays(self) -> np.ndarray:
        """(K,) stamps, sorted."""
        return self._cached(lambda items: np.sort(np.array(items, dtype=float), kind="stable"))


@dataclass
class UpdateArrays:
    """Filter updates as arrays, one row per update."""

    stamp: np.ndarray  # (K,) s
    pose: np.ndarray  # (K, 3) map -> base_link
    covariance: np.ndarray  # (K, 3, 3)
    particle_count: np.ndarray  # (K,) int
    ess: np.ndarray  # (K,)
    update_ms: np.ndarray  # (K,) ms

    def __len__(self) -> int:
        return len(self.stamp)


class UpdateHistory(History):
    """`UpdateResult`s in the order the filter produced them."""

    def arrays(self) -> UpdateArrays:
        def build(results: list[UpdateResult]) -> UpdateArrays:
            return UpdateArrays(
                stamp=np.array([r.stamp for r in results], dtype=float),
                pose=np.array([r.pose for r in results], dtype=float).reshape(-1, 3),
                covariance=np.array([r.covariance for r in results], dtype=float).reshape(-1, 3, 3),
                particle_count=np.array([r.particle_count for r in results], dtype=np.int64),
                ess=np.array([r.ess for r in results], dtype=float),
                update_ms=np.array([r.update_ms for r in results], dtype=float),
            )

        return self._cached(build)
