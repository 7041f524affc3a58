"""A TF buffer without ROS: static and dynamic transforms, chains through the tree, interpolation.

Semantics follow tf2 (tf2/src/buffer_core.cpp, time_cache.cpp):
- each child frame has one parent; `lookup(target, source, t)` is tf2's lookupTransform(target, source, t):
  the pose of `source` in `target` (T_target_source), composed up from source and target to their
  common ancestor, each dynamic edge interpolated at t (linear in translation, slerp in rotation);
- static transforms hold at every time; dynamic samples older than `cache_time` behind an edge's newest
  are dropped; a sample at a stamp already stored is ignored (tf2's TF_REPEATED_DATA), and so is one older
  than the kept span (TF_OLD_DATA): both are counted in `ignored`;
- `stamp=None` is tf2's Time(0): the latest time every dynamic edge of the chain has data for;
- a transform with a non-finite stamp, translation or rotation, or a zero rotation, never enters the buffer:
  it is ignored and counted in `rejected` with the first reason in `rejection` (tf2's TF_NAN_INPUT and
  TF_DENORMALIZED_QUATERNION); the log readers refuse such messages first (io/message_checks.py);
- `tolerance` (s) lets a stamp lie that far outside an edge's span, clamped to its nearest sample, the
  way nav2 nodes accept a `transform_tolerance`.
Stamps may be one float or an array (K,): one lookup then serves many times (e.g. per-beam deskewing).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import (
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_rotate,
    quaternion_slerp,
    yaw_from_quaternion,
)
from prism_loc.messages import TFMessage, Transform


class TransformError(UserError):
    """A lookup the buffer cannot answer."""


class ExtrapolationError(TransformError):
    """The stamp lies outside an edge's buffered span (by more than the tolerance)."""


class ConnectivityError(TransformError):
    """No chain of transforms joins the two frames."""


def _unusable(stamp: float, translation: list[float], rotation: list[float], static: bool) -> str:
    """Why a transform cannot enter the buffer, or "" (a static one's stamp does not matter). On Python floats:
    numpy's reductions over 3 or 4 numbers cost more than the numbers, at every /tf message (issue 22)."""
    if not (static or math.isfinite(stamp)):
        return f"stamp {stamp}: expected a finite time in s"
    if not all(map(math.isfinite, translation)):
        return f"translation {translation}: expected finite x, y, z in m"
    if not (all(map(math.isfinite, rotation)) and any(rotation)):  # -0.0 is zero too
        return f"rotation {rotation}: expected a finite, non-zero quaternion x, y, z, w"
    return ""


def _unit(rotation: np.ndarray) -> np.ndarray:
    """rotation / np.linalg.norm(rotation) for a (4,) quaternion, the norm summed left to right as numpy's dot of
    four numbers sums them (the same bits), without its call overhead."""
    x, y, z, w = rotation.tolist()
    return rotation / math.sqrt(x * x + y * y + z * z + w * w)


def _strip(frame: str) -> str:
    return frame.lstrip("/")  # tf2 drops a leading slash (ROS 1 logs often carry "/base_link")


class _DynamicEdge:
    """Time-sorted samples of one parent -> child transform, in growable arrays; [start, end) is live."""

    def __init__(self, parent: str, child: str, capacity: int = 64) -> None:
        self.parent, self.child = parent, child
        self.stamps = np.empty(capacity)
        self.translations = np.empty((capacity, 3))
        self.rotations = np.empty((capacity, 4))
        self.start = self.end = 0

    @property
    def first(self) -> float:
        return float(self.stamps[self.start])

    @property
    def last(self) -> float:
        return float(self.stamps[self.end - 1])

    def _make_room(self) -> None:
        live = self.end - self.start
        if live * 2 > len(self.stamps):  # more than half full: grow (amortised O(1) appends)
            capacity = 2 * len(self.stamps)
            for name, shape in (("stamps", ()), ("translations", (3,)), ("rotations", (4,))):
                grown = np.empty((capacity, *shape))
                grown[:live] = getattr(self, name)[self.start : self.end]
                setattr(self, name, grown)
        else:  # mostly dropped samples at the front: move the live ones down
            for name in ("stamps", "translations", "rotations"):
                array = getattr(self, name)
                array[:live] = array[self.start : self.end].copy()
        self.start, self.end = 0, live

    def add(self, stamp: float, translation: np.ndarray, rotation: np.ndarray, cache_time: float) -> bool:
        """Store one sample; False when ignored (a repeated stamp, or older than the kept span)."""
        if self.end > self.start and stamp > self.stamps[self.end - 1]:
            index = self.end  # in order, as a log delivers them: no search (issue 22)
        elif self.end > self.start:
            live = self.stamps[self.start : self.end]
            index = self.start + int(np.searchsorted(live, stamp))
            if index < self.end and self.stamps[index] == stamp:
                return False
            if stamp < self.last - cache_time:
                return False
        else:
            index = self.start
        if self.end == len(self.stamps):
            index -= self.start
            self._make_room()
        if index < self.end:  # out of order: shift the later samples up by one (rare)
            for array in (self.stamps, self.translations, self.rotations):
                array[index + 1 : self.end + 1] = array[index : self.end].copy()
        self.stamps[index] = stamp
        self.translations[index] = translation
        self.rotations[index] = _unit(rotation)
        self.end += 1
        keep_from = self.last - cache_time
        if self.stamps[self.start] < keep_from:  # else nothing to drop: skip the search
            if self.stamps[self.start + 1] >= keep_from:  # one sample in, one out, as a log goes: no search either
                self.start += 1
            else:
                self.start += int(np.searchsorted(self.stamps[self.start : self.end], keep_from, side="left"))
        return True

    def sample(self, stamps: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
        """(K, 3) translations and (K, 4) rotations at `stamps` (K,); ExtrapolationError outside the span."""
        if len(stamps) == 1 and self.end - self.start > 1:
            one = self._sample_one(float(stamps[0]), tolerance)
            if one is not None:
                return one
        live = self.stamps[self.start : self.end]
        first, last = live[0], live[-1]
        outside = (stamps < first - tolerance) | (stamps > last + tolerance)
        if outside.any():
            bad = float(stamps[np.argmax(outside)])
            side = f"{first - bad:.3f} s before" if bad < first else f"{bad - last:.3f} s after"
            raise ExtrapolationError(
                f"TF {self.parent} -> {self.child}: stamp {bad:.6f} s is {side} the buffered span "
                f"[{first:.6f}, {last:.6f}] s ({len(live)} samples, tolerance {tolerance} s)"
            )
        if len(live) == 1:
            k = len(stamps)
            return np.repeat(self.translations[self.start : self.end], k, 0), np.repeat(
                self.rotations[self.start : self.end], k, 0
            )
        # minimum/maximum rather than np.clip: a third of the cost on the one-stamp lookups done per scan
        clamped = np.minimum(np.maximum(stamps, first), last)
        i = np.minimum(np.maximum(np.searchsorted(live, clamped, side="right") - 1, 0), len(live) - 2)
        t0, t1 = live[i], live[i + 1]
        s = (clamped - t0) / (t1 - t0)
        i += self.start
        translation = self.translations[i] + s[:, None] * (self.translations[i + 1] - self.translations[i])
        return translation, quaternion_slerp(self.rotations[i], self.rotations[i + 1], s)

    def _sample_one(self, stamp: float, tolerance: float) -> tuple[np.ndarray, np.ndarray] | None:
        """`sample` at one stamp inside the span, on Python floats: the numpy path's operations in its order
        (the interpolation above, then geometry.quaternion_slerp; numpy's add.reduce over 4 numbers sums them left
        to right), so the same bits (tests/test_tf_buffer.py) at a quarter of the cost: the per-scan lookups
        (issue 22). None outside the span or for a NaN stamp: the numpy path raises or answers."""
        one = self.sample_floats(stamp, tolerance)
        return None if one is None else (np.array([one[0]]), np.array([one[1]]))

    def sample_floats(self, stamp: float, tolerance: float) -> tuple[list[float], list[float]] | None:
        """`_sample_one` as Python lists (translation x y z, rotation x y z w); None where it gives None."""
        first, last = float(self.stamps[self.start]), float(self.stamps[self.end - 1])
        if not (first - tolerance <= stamp <= last + tolerance):
            return None
        clamped = min(max(stamp, first), last)
        live = self.stamps[self.start : self.end]
        i = min(max(int(np.searchsorted(live, clamped, side="right")) - 1, 0), len(live) - 2) + self.start
        t0, t1 = float(self.stamps[i]), float(self.stamps[i + 1])
        s = (clamped - t0) / (t1 - t0)
        a, b = self.translations[i].tolist(), self.translations[i + 1].tolist()
        translation = [a[k] + s * (b[k] - a[k]) for k in range(3)]
        q0, q1 = self.rotations[i].tolist(), self.rotations[i + 1].tolist()
        dot = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
        if dot < 0.0:
            q1 = [-x for x in q1]
        theta = math.acos(min(abs(dot), 1.0))
        sin_theta = math.sin(theta)
        if sin_theta < 1e-6:
            w0, w1 = 1.0 - s, s
        else:
            w0, w1 = math.sin((1.0 - s) * theta) / sin_theta, math.sin(s * theta) / sin_theta
        q = [w0 * x + w1 * y for x, y in zip(q0, q1, strict=True)]
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        return translation, [x / norm for x in q]


def _compose(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """T_a * T_b for (translation (K, 3), rotation (K, 4)) pairs."""
    return a[0] + quaternion_rotate(a[1], b[0]), quaternion_multiply(a[1], b[1])


def _invert(a: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    q_inv = quaternion_conjugate(a[1])
    return -quaternion_rotate(q_inv, a[0]), q_inv


class TfBuffer:
    """Static and dynamic transforms of one log; `lookup` answers T_target_source at a stamp."""

    def __init__(self, cache_time: float = 30.0) -> None:
        self.cache_time = float(cache_time)  # s of dynamic history kept per edge, behind its newest sample
        self._parent: dict[str, str] = {}  # child -> parent
        self._static: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # child -> (t (1, 3), q (1, 4))
        self._dynamic: dict[str, _DynamicEdge] = {}  # child -> samples
        self._chains: dict[tuple[str, str], tuple[list[str], list[str]]] = {}  # (target, source) -> (up, down)
        # (target, source) -> T_target_source of a chain of static edges alone: a sensor mount is looked up at every
        # scan (issue 22) and composes to the same numbers every time. Dropped when a static edge or the tree changes.
        self._static_poses: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        self._frames: list[str] | None = None  # sorted frame names, until the tree changes
        self.ignored = 0  # samples dropped as repeated or too old (tf2 warns about each)
        self.rejected = 0  # transforms refused as non-finite or with a zero rotation
        self.rejection = ""  # why the first one was refused

    # -- filling ------------------------------------------------------------------------------------------

    def add(self, transform: Transform, static: bool = False) -> None:
        """Store one transform (parent `frame_id` -> `child_frame_id`); static ones hold at all times."""
        parent, child = _strip(transform.frame_id), _strip(transform.child_frame_id)
        if not parent or not child or parent == child:
            raise UserError(f"TF {transform.frame_id!r} -> {transform.child_frame_id!r}: expected two frame names")
        translation = np.asarray(transform.translation, dtype=float).reshape(3)
        rotation = np.asarray(transform.rotation, dtype=float).reshape(4)
        problem = _unusable(float(transform.stamp), translation.tolist(), rotation.tolist(), static)
        if problem:
            self.rejected += 1
            self.rejection = self.rejection or f"TF {parent} -> {child} ignored: {problem}"
            return
        if self._parent.get(child) != parent:
            self._chains.clear()  # the tree changed shape
            self._static_poses.clear()
            self._frames = None
            self._parent[child] = parent
            self._static.pop(child, None)
            self._dynamic.pop(child, None)
        if static:
            self._dynamic.pop(child, None)
            self._static[child] = (translation[None], _unit(rotation)[None])
            self._static_poses.clear()
            return
        if self._static.pop(child, None) is not None:
            self._static_poses.clear()  # a static edge became dynamic
        edge = self._dynamic.get(child)
        if edge is None:
            edge = self._dynamic[child] = _DynamicEdge(parent, child)
        if not edge.add(float(transform.stamp), translation, rotation, self.cache_time):
            self.ignored += 1

    def add_message(self, message: TFMessage) -> None:
        for transform in message.transforms:
            self.add(transform, static=message.static)

    @property
    def frames(self) -> list[str]:
        if self._frames is None:
            self._frames = sorted(set(self._parent) | set(self._parent.values()))
        return list(self._frames)

    def span(self, parent: str, child: str) -> tuple[float, float] | None:
        """(first, last) buffered stamps of a dynamic edge, None for a static or absent one."""
        edge = self._dynamic.get(_strip(child))
        return None if edge is None or edge.parent != _strip(parent) else (edge.first, edge.last)

    # -- lookups ------------------------------------------------------------------------------------------

    def _ancestors(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent:
            chain.append(self._parent[chain[-1]])
            if len(chain) > len(self._parent) + 1:
                raise ConnectivityError(f"TF: the parents of {frame} form a loop: {' -> '.join(chain[:8])} ...")
        return chain

    def _chain(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """Children on the way up from source, and from target, to their common ancestor (cached)."""
        key = (target, source)
        if key not in self._chains:
            known = set(self._parent) | set(self._parent.values())
            for frame in (target, source):
                if frame not in known and target != source:
                    raise ConnectivityError(
                        f"TF: frame {frame!r} does not exist (looking up {source} in {target}); "
                        f"known frames: {', '.join(self.frames) or 'none'}"
                    )
            up_source, up_target = self._ancestors(source), self._ancestors(target)
            common = next((f for f in up_source if f in set(up_target)), None)
            if common is None:
                raise ConnectivityError(
                    f"TF: no chain joins {source} and {target} (roots {up_source[-1]} and {up_target[-1]}); "
                    f"known frames: {', '.join(self.frames)}"
                )
            self._chains[key] = (up_source[: up_source.index(common)], up_target[: up_target.index(common)])
        return self._chains[key]

    def _to_ancestor(self, children: list[str], stamps: np.ndarray, tolerance: float):
        """T_ancestor_frame for the frame at the start of `children` (K stamps); None for no edge (identity)."""
        pose = None
        for child in children:
            if child in self._static:
                edge = self._static[child]  # (1, 3), (1, 4): broadcasts against the K stamps
            else:
                edge = self._dynamic[child].sample(stamps, tolerance)
            pose = edge if pose is None else _compose(edge, pose)
        return pose

    def _latest_common_time(self, children: list[str]) -> float:
        lasts = [self._dynamic[c].last for c in children if c in self._dynamic]
        return min(lasts) if lasts else 0.0

    def lookup(
        self, target_frame: str, source_frame: str, stamp: float | np.ndarray | None, tolerance: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """T_target_source at `stamp`: (translation (3,), rotation (4,) xyzw), or (K, 3), (K, 4) for K stamps.

        The translation is the source origin in target coordinates; the rotation turns source axes into
        target axes. Raises ExtrapolationError or ConnectivityError (TransformError, a UserError).
        """
        target, source = _strip(target_frame), _strip(source_frame)
        up_source, up_target = self._chain(target, source)
        if stamp is None:
            stamp = self._latest_common_time(up_source + up_target)
        stamps = np.atleast_1d(np.asarray(stamp, dtype=float))
        pose = self._static_poses.get((target, source))
        if pose is None:
            pose = self._compose_chain(up_source, up_target, stamps, tolerance)
            if all(child in self._static for child in up_source + up_target):
                self._static_poses[(target, source)] = pose  # the same at every stamp (one row, broadcast below)
        if np.ndim(stamp) == 0:  # one row (or the identity's one pose): copied, the caller may write to it
            return pose[0].reshape(3).copy(), pose[1].reshape(4).copy()
        k = len(stamps)  # static-only chains come out with one row: give every stamp its own (writable) copy
        return np.broadcast_to(pose[0], (k, 3)).copy(), np.broadcast_to(pose[1], (k, 4)).copy()

    def _compose_chain(self, up_source: list[str], up_target: list[str], stamps: np.ndarray, tolerance: float):
        """T_target_source from the chains up to the common ancestor (one row when every edge is static)."""
        ancestor_source = self._to_ancestor(up_source, stamps, tolerance)
        ancestor_target = self._to_ancestor(up_target, stamps, tolerance)
        if ancestor_target is None:  # target is the common ancestor (e.g. map -> laser): no inverse needed
            pose = ancestor_source
        else:
            pose = _invert(ancestor_target)
            pose = pose if ancestor_source is None else _compose(pose, ancestor_source)
        if pose is None:  # target == source
            pose = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        return pose

    def lookup_pose2d(
        self, target_frame: str, source_frame: str, stamp: float | np.ndarray | None, tolerance: float = 0.0
    ) -> np.ndarray:
        """(3,) x, y, yaw (m, m, rad) of source in target, or (K, 3) for K stamps: `lookup` projected on the plane."""
        one = self._one_edge_floats(target_frame, source_frame, stamp, tolerance)
        if one is not None:  # odom -> base at one stamp, three times a scan (issue 22): lookup's numbers, no arrays
            (x, y, _), (qx, qy, qz, qw) = one
            return np.array([x, y, math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))])
        translation, rotation = self.lookup(target_frame, source_frame, stamp, tolerance)
        if translation.ndim == 1:  # one pose: no concatenate (its cost is the call, not the three numbers)
            return np.array([translation[0], translation[1], yaw_from_quaternion(rotation)])
        return np.concatenate([translation[..., :2], yaw_from_quaternion(rotation)[..., None]], axis=-1)

    def _one_edge_floats(
        self, target_frame: str, source_frame: str, stamp: Any, tolerance: float
    ) -> tuple[list[float], list[float]] | None:
        """`lookup` at one float stamp as Python lists when source is the child of one dynamic edge from target
        (the pose is that edge's sample as `_DynamicEdge.sample` gives it), else None: the general path answers."""
        if not isinstance(stamp, float):
            return None
        target, source = _strip(target_frame), _strip(source_frame)
        up_source, up_target = self._chain(target, source)
        if up_target or len(up_source) != 1 or up_source[0] in self._static:
            return None
        edge = self._dynamic[up_source[0]]
        return edge.sample_floats(stamp, tolerance) if edge.end - edge.start > 1 else None

    def can_transform(
        self, target_frame: str, source_frame: str, stamp: float | np.ndarray | None, tolerance: float = 0.0
    ) -> bool:
        try:
            self.lookup(target_frame, source_frame, stamp, tolerance)
        except TransformError:
            return False
        return True
