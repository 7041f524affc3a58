"""Growing histories of a replay (poses over time, filter updates) that a session cuts back to restore a
snapshot, and that the app and the metrics read as numpy arrays; and `Record`, the bounded table an estimator keeps
in its own state (each gated correction, its biases over time) that its snapshot copies cheaply.
"""

from __future__ import annotations

import copy
import math
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prism_loc.backend import PLANAR_ROWS, UpdateResult, full_pose
from prism_loc.evaluation.pose3d import lift_planar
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

    def last(self, count: int) -> list[Any]:
        """The newest `count` items (fewer when there are fewer), oldest first, without copying the rest."""
        return self._items[max(self._length - count, 0) : self._length]

    def _cached(self, build: Any) -> Any:
        if self._cache is None or self._cache[0] != self._version:
            self._cache = (self._version, build(self.items()))
        return self._cache[1]


class PoseHistory(History):
    """Poses with their stamps: the planar pose (x, y, yaw) of each, and its full pose when one was given
    (position (3,), orientation (4,) x y z w; otherwise the planar pose lifted: z = 0, yaw only).

    `at` is asked after every filter update while the odometry grows: through `path()` that rebuilt the arrays
    of the whole history each time, quadratic in the log's length (issue 22). The stamps are therefore kept
    beside the items with the places where they decrease, and a view in stamp order interpolates only the two
    entries around the query, the same numbers as the whole path gives."""

    def __init__(self) -> None:
        super().__init__()
        self._stamps: list[float] = []  # of _items, index for index
        self._descents: set[int] = set()  # indices k whose stamp is not >= item k - 1's (NaN included), of all items

    def append(self, item: Any) -> None:
        k = self._length
        stamps = self._stamps
        if k == len(stamps) and (k == 0 or item[0] >= stamps[k - 1]):  # at the end, in order: the usual case
            self._items.append(item)
            stamps.append(item[0])
            self._length += 1
            self._version += 1  # no descent at k: flags index items only, and nothing was past the end
            return
        super().append(item)
        if k < len(stamps):  # rewritten: its pair with the kept item after it changes too
            stamps[k] = item[0]
            self._flag(k + 1)
        else:
            stamps.append(item[0])
        self._flag(k)

    def discard_after(self, length: int) -> None:
        super().discard_after(length)
        del self._stamps[max(length, 0) :]
        self._descents = {k for k in self._descents if k < len(self._stamps)}

    def _flag(self, k: int) -> None:
        if 0 < k < len(self._stamps) and not self._stamps[k] >= self._stamps[k - 1]:
            self._descents.add(k)
        else:
            self._descents.discard(k)

    def add(
        self, stamp: float, pose: np.ndarray, position: np.ndarray | None = None, orientation: np.ndarray | None = None
    ) -> None:
        full = None
        if position is not None and orientation is not None:  # both given (a reference message): nothing to lift
            full = np.concatenate(
                [np.asarray(position, dtype=float).reshape(3), np.asarray(orientation, dtype=float).reshape(4)]
            )
        elif position is not None or orientation is not None:
            lifted_position, lifted_orientation = lift_planar(np.asarray(pose, dtype=float).reshape(3))
            full = np.concatenate(
                [
                    lifted_position if position is None else np.asarray(position, dtype=float).reshape(3),
                    lifted_orientation if orientation is None else np.asarray(orientation, dtype=float).reshape(4),
                ]
            )
        self.append((float(stamp), np.asarray(pose, dtype=float).reshape(3), full))

    def path(self) -> ReferencePath:
        """The viewed entries as a `ReferencePath` (sorted by stamp), full poses included."""

        def build(items: list[tuple[float, np.ndarray, np.ndarray | None]]) -> ReferencePath:
            stamps = np.array([item[0] for item in items], dtype=float)
            poses = np.array([item[1] for item in items], dtype=float).reshape(-1, 3)
            positions, orientations = lift_planar(poses)
            given = [k for k, item in enumerate(items) if item[2] is not None]
            if given:
                full = np.array([items[k][2] for k in given], dtype=float)
                positions[given], orientations[given] = full[:, :3], full[:, 3:]
            return ReferencePath(stamps, poses, positions, orientations)

        return self._cached(build)

    def full_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K,) stamps, (K, 3) positions and (K, 4) orientations, sorted by stamp."""
        path = self.path()
        return path.stamps, path.positions, path.orientations

    def latest_full_at(self, stamp: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Position and orientation of the last entry with stamp <= `stamp` (see `latest_at`)."""
        path = self.path()
        index = int(np.searchsorted(path.stamps, stamp, side="right")) - 1
        return None if index < 0 else (path.positions[index].copy(), path.orientations[index].copy())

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
        count = self._length
        if count and not any(k < count for k in self._descents):
            # In stamp order, ReferencePath.interpolate reads the entries i, i + 1 around the query only
            # (its _segments): the same i here, the same two rows, the same numbers.
            stamps = self._stamps
            clamped = min(max(float(stamp), stamps[0]), stamps[count - 1])
            if count == 1 or clamped != clamped:  # one row matches only its own stamp; a NaN query matches nothing
                return np.array(self._items[0][1], dtype=float) if clamped == stamps[0] else np.full(3, np.nan)
            i = min(max(bisect_left(stamps, clamped, 0, count) - 1, 0), count - 2)
            return _pair_pose(stamps[i], stamps[i + 1], self._items[i][1], self._items[i + 1][1], clamped)
        path = self.path()
        if len(path) == 0:
            return None
        clamped = min(max(float(stamp), path.stamps[0]), path.stamps[-1])
        poses, _ = path.interpolate(np.array([clamped]), max_gap=math.inf)
        return poses[0]


def _pair_pose(t0: float, t1: float, pose0: np.ndarray, pose1: np.ndarray, query: float) -> np.ndarray:
    """(3,) `ReferencePath.interpolate` at `query` between two rows (t0 <= t1), in Python floats: the same
    operations in the same order (its `_segments` fraction, zero over an empty span; x, y linear; yaw along the
    shorter arc by `wrap_angle`, whose numpy remainder is Python's float %: fmod, then the divisor's sign), so the
    same bits, without building a path of two rows at every update (issue 22)."""
    (x0, y0, yaw0), (x1, y1, yaw1) = pose0.tolist(), pose1.tolist()
    span = t1 - t0
    frac = (query - t0) / span if span > 0 else 0.0
    turn = (yaw1 - yaw0 + math.pi) % (2.0 * math.pi) - math.pi
    yaw = (yaw0 + frac * turn + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([x0 + frac * (x1 - x0), y0 + frac * (y1 - y0), yaw])


class StampHistory(History):
    """Stamps (s), e.g. of the sensor messages a session dispatched.

    The sorted array is extended with the stamps appended since it was built, not rebuilt from the list: the
    session reads it at every 1 Hz diagnostic tick, and rebuilding 13,631 scan stamps at each of the Intel log's
    2691 ticks was quadratic (issue 22). Items before the view's end change only through `truncate` and
    `discard_after`, which drop a sorted prefix longer than the view.
    """

    def __init__(self) -> None:
        super().__init__()
        self._sorted = np.zeros(0)  # the first `_sorted_length` items, sorted
        self._sorted_length = 0

    def add(self, stamp: float) -> None:
        self.append(float(stamp))

    def truncate(self, length: int) -> None:
        super().truncate(length)
        self._forget_beyond(length)

    def discard_after(self, length: int) -> None:
        super().discard_after(length)
        self._forget_beyond(self._length)

    def _forget_beyond(self, length: int) -> None:
        if self._sorted_length > length:
            self._sorted, self._sorted_length = np.zeros(0), 0

    def arrays(self) -> np.ndarray:
        """(K,) stamps, sorted (the same values as sorting them all: a sorted float array is unique)."""
        if self._sorted_length != self._length:
            new = np.array(self._items[self._sorted_length : self._length], dtype=float)
            after = len(self._sorted) == 0 or new[0] >= self._sorted[-1]
            if after and np.all(new[1:] >= new[:-1]):
                merged = np.concatenate([self._sorted, new])  # in order, as a log delivers them
            else:
                merged = np.sort(np.concatenate([self._sorted, new]), kind="stable")
            self._sorted, self._sorted_length = merged, self._length
        return self._sorted


@dataclass
class UpdateArrays:
    """Filter updates as arrays, one row per update."""

    stamp: np.ndarray  # (K,) s
    pose: np.ndarray  # (K, 3) map -> base_link
    covariance: np.ndarray  # (K, 3, 3)
    particle_count: np.ndarray  # (K,) int
    ess: np.ndarray  # (K,)
    update_ms: np.ndarray  # (K,) ms
    # The full pose of each update (`backend.full_pose`: a planar backend's with z = 0, roll = pitch = 0)
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (K, 3) m
    orientation: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (K, 4) x y z w
    pose_covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 6, 6)))  # (K, 6, 6) ROS order

    def __len__(self) -> int:
        return len(self.stamp)


class UpdateHistory(History):
    """`UpdateResult`s in the order the filter produced them."""

    def arrays(self) -> UpdateArrays:
        def build(results: list[UpdateResult]) -> UpdateArrays:
            poses = np.array([r.pose for r in results], dtype=float).reshape(-1, 3)
            covariances = np.array([r.covariance for r in results], dtype=float).reshape(-1, 3, 3)
            # A planar update's full pose, as `full_pose` gives it, for all rows at once; then the rows that
            # carry 3D fields through `full_pose` itself.
            positions, orientations = lift_planar(poses)
            pose_covariances = np.zeros((len(results), 6, 6))
            pose_covariances[:, np.array(PLANAR_ROWS)[:, None], np.array(PLANAR_ROWS)] = covariances
            for k, r in enumerate(results):
                if r.position is not None or r.orientation is not None or r.pose_covariance is not None:
                    positions[k], orientations[k], pose_covariances[k] = full_pose(
                        r.pose, r.covariance, r.position, r.orientation, r.pose_covariance
                    )
            return UpdateArrays(
                stamp=np.array([r.stamp for r in results], dtype=float),
                pose=poses,
                covariance=covariances,
                particle_count=np.array([r.particle_count for r in results], dtype=np.int64),
                ess=np.array([r.ess for r in results], dtype=float),
                update_ms=np.array([r.update_ms for r in results], dtype=float),
                position=positions,
                orientation=orientations,
                pose_covariance=pose_covariances,
            )

        return self._cached(build)


class Record:
    """A bounded table an estimator appends rows to in its own state: named float64 columns, oldest row first.

    Made for `Estimator.snapshot()`, a deep copy taken every few seconds of log: rows fill chunks of `chunk` rows, a
    full chunk is sealed into a read-only array shared by every copy, and the open chunk is a list of row tuples that
    a copy copies by reference (tuples are immutable). A copy so costs O(chunk) pointers rather than O(rows) values,
    the snapshots' memory stays O(rows) in all, and it behaves exactly as a full copy would (nothing shared is ever
    written). Beyond `capacity` rows the oldest chunk is dropped (`dropped` counts them). A state hands a copy to
    whoever draws it (`copy.deepcopy`), who reads it with `arrays()` on their own thread.
    """

    def __init__(self, columns: tuple[str, ...], capacity: int = 65536, chunk: int = 256) -> None:
        if not 0 < chunk <= capacity:
            raise ValueError(f"chunk {chunk}, capacity {capacity}: expected 0 < chunk <= capacity")
        self.columns = tuple(columns)
        self.capacity, self.chunk = int(capacity), int(chunk)
        self.dropped = 0  # rows dropped from the front
        self._sealed: list[np.ndarray] = []  # (chunk, C) each, read-only, shared with copies
        self._open: list[tuple[float, ...]] = []  # the rows after them
        self._cache: tuple[int, np.ndarray] | None = None  # (appended, table)

    def __len__(self) -> int:
        return len(self._sealed) * self.chunk + len(self._open)

    @property
    def appended(self) -> int:
        """Rows appended since the start, dropped ones included: a version that changes with every append."""
        return self.dropped + len(self)

    def append(self, *values: float) -> None:
        """One row, a value per column in `columns` order."""
        if len(values) != len(self.columns):
            raise ValueError(f"{len(values)} values for the {len(self.columns)} columns {self.columns}")
        self._open.append(tuple(float(v) for v in values))
        if len(self._open) == self.chunk:
            sealed = np.array(self._open, dtype=np.float64)
            sealed.flags.writeable = False
            self._sealed.append(sealed)
            self._open = []
            while len(self) > self.capacity:
                del self._sealed[0]
                self.dropped += self.chunk

    def table(self) -> np.ndarray:
        """(K, C) rows, oldest first, read-only; rebuilt only after an append."""
        if self._cache is None or self._cache[0] != self.appended:
            open_rows = np.array(self._open, dtype=np.float64).reshape(-1, len(self.columns))
            table = np.concatenate([*self._sealed, open_rows])
            table.flags.writeable = False
            self._cache = (self.appended, table)
        return self._cache[1]

    def arrays(self) -> dict[str, np.ndarray]:
        """Column name -> (K,) values, oldest first: views of `table()`."""
        table = self.table()
        return {name: table[:, k] for k, name in enumerate(self.columns)}

    def __deepcopy__(self, memo: dict) -> Record:
        other = copy.copy(self)  # the sealed chunks, the row tuples and the cached table are immutable: shared
        other._sealed = list(self._sealed)
        other._open = list(self._open)
        memo[id(self)] = other
        return other
