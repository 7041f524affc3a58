"""Reference trajectories: poses from pose-carrying messages, and interpolation at query stamps.

A reference (ground truth, a motion-capture topic, another localizer's output) is a time series of full poses
(position + orientation as the messages give them) with their planar view (x, y, ZYX yaw). Metrics compare an
estimate at its stamp with the reference interpolated there: the planar view linearly in x and y and along the
shorter arc in yaw (`interpolate`), the full pose linearly in position and by slerp in orientation
(`interpolate_full`). Inside the reference's span the pose is
interpolated between the two samples around the query; outside it, the end segment is extended by at most
`max_gap` (no extrapolation beyond it). A hole in the reference longer than `max_bridge` is not bridged:
there only queries within `max_gap` of a sample are matched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.evaluation.pose3d import (
    canonical,
    interpolate_full,
    lift_planar,
    one_float_pose,
    planar_of,
    rotation_angle,
)
from prism_loc.geometry import wrap_angle, yaw_from_quaternion
from prism_loc.messages import Odometry, PoseStamped, PoseWithCovarianceStamped, Transform

# ROS types whose messages carry one pose with a header: what a reference topic may be.
REFERENCE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)

DEFAULT_MAX_GAP = 0.1  # s: extrapolation allowed past the ends of the reference (the bound)
DEFAULT_MAX_BRIDGE = 1.0  # s: a reference silent for longer has a hole (dropout), not a segment to interpolate


def planar_pose_of(msg: PoseStamped | PoseWithCovarianceStamped | Odometry | Transform) -> np.ndarray:
    """(3,) x, y, yaw of the pose a message carries (a Transform: the child frame in the parent)."""
    if isinstance(msg, Transform):
        position, orientation = msg.translation, msg.rotation
    else:
        position, orientation = msg.position, msg.orientation
    if one_float_pose(
        position, orientation
    ):  # what the readers give, at every odometry, TF and reference message: yaw_from_quaternion's floats (issue 22)
        x, y, _ = position.tolist()
        return np.array([x, y, float(yaw_from_quaternion(orientation))])  # its one-quaternion path on Python floats
    return np.array([position[0], position[1], yaw_from_quaternion(orientation)], dtype=float)


def pose_of(msg: PoseStamped | PoseWithCovarianceStamped | Odometry | Transform) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) m and orientation (4,) x y z w of the pose a message carries, as given."""
    if isinstance(msg, Transform):
        position, orientation = msg.translation, msg.rotation
    else:
        position, orientation = msg.position, msg.orientation
    return np.array(position, dtype=float).reshape(3), np.array(orientation, dtype=float).reshape(4)


@dataclass
class ReferencePath:
    """Poses at stamps: the planar view `poses` and the full `positions` / `orientations` (None: the planar
    poses lifted, z = 0 and yaw only). `from_full` builds one from full poses, with their planar view."""

    stamps: np.ndarray  # (K,) s, non-decreasing
    poses: np.ndarray  # (K, 3) x, y, yaw
    positions: np.ndarray | None = None  # (K, 3) m
    orientations: np.ndarray | None = None  # (K, 4) x y z w

    def __post_init__(self) -> None:
        self.stamps = np.asarray(self.stamps, dtype=float).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=float).reshape(-1, 3)
        lifted_positions, lifted_orientations = lift_planar(self.poses)
        given_positions, given_orientations = self.positions, self.orientations
        self.positions = lifted_positions if given_positions is None else np.asarray(given_positions, dtype=float)
        self.orientations = lifted_orientations if given_orientations is None else np.asarray(given_orientations)
        self.positions = self.positions.reshape(-1, 3)
        self.orientations = self.orientations.astype(float).reshape(-1, 4)
        if not len(self.stamps) == len(self.poses) == len(self.positions) == len(self.orientations):
            raise ValueError(f"{len(self.stamps)} stamps for {len(self.poses)} poses")
        if np.any(np.diff(self.stamps) < 0):
            order = np.argsort(self.stamps, kind="stable")
            self.stamps, self.poses = self.stamps[order], self.poses[order]
            self.positions, self.orientations = self.positions[order], self.orientations[order]

    @classmethod
    def from_full(cls, stamps: np.ndarray, positions: np.ndarray, orientations: np.ndarray) -> ReferencePath:
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        orientations = np.asarray(orientations, dtype=float).reshape(-1, 4)
        return cls(stamps, planar_of(positions, orientations), positions, orientations)

    def __len__(self) -> int:
        return len(self.stamps)

    def full_rows(self) -> np.ndarray:
        """(K, 8) t, x, y, z, qx, qy, qz, qw (a TUM file's columns)."""
        return np.column_stack([self.stamps, self.positions, self.orientations]).reshape(-1, 8)

    def _segments(
        self, query: np.ndarray, max_gap: float, max_bridge: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For query stamps (M,): the matched mask (see `interpolate`), and the segment index i (M,) whose
        samples i, i + 1 bracket each query (clipped to the end segments) with the fraction along it (M,)."""
        count = len(self.stamps)
        after = np.searchsorted(self.stamps, query, side="left")
        gap_after = np.abs(self.stamps[np.minimum(after, count - 1)] - query)
        gap_before = np.abs(query - self.stamps[np.maximum(after - 1, 0)])
        inside = (after > 0) & (after < count)
        bridged = inside & (gap_after + gap_before <= max_bridge)
        matched = bridged | (np.minimum(gap_after, gap_before) <= max_gap)
        if count == 1:
            return matched, np.zeros(len(query), dtype=np.int64), np.zeros(len(query))
        i = np.clip(after - 1, 0, count - 2)
        t0, t1 = self.stamps[i], self.stamps[i + 1]
        span = t1 - t0
        frac = np.divide(query - t0, span, out=np.zeros_like(query), where=span > 0)
        return matched, i, frac

    def interpolate_full(
        self, query: np.ndarray, max_gap: float = DEFAULT_MAX_GAP, max_bridge: float = DEFAULT_MAX_BRIDGE
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (M, 3), orientations (M, 4) and the matched mask (M,) at query stamps (M,), matched as by
        `interpolate`: position linear, orientation by slerp along the shorter arc (unmatched rows NaN)."""
        query = np.asarray(query, dtype=float).reshape(-1)
        positions, orientations = np.full((len(query), 3), np.nan), np.full((len(query), 4), np.nan)
        if len(self.stamps) == 0 or len(query) == 0:
            return positions, orientations, np.zeros(len(query), dtype=bool)
        matched, i, frac = self._segments(query, max_gap, max_bridge)
        if len(self.stamps) == 1:
            positions[matched], orientations[matched] = self.positions[0], canonical(self.orientations[0])
            return positions, orientations, matched
        p0, q0, p1, q1 = self.positions[i], self.orientations[i], self.positions[i + 1], self.orientations[i + 1]
        p, q = interpolate_full(p0, q0, p1, q1, frac)
        positions[matched], orientations[matched] = p[matched], q[matched]
        return positions, orientations, matched

    def interpolate(
        self, query: np.ndarray, max_gap: float = DEFAULT_MAX_GAP, max_bridge: float = DEFAULT_MAX_BRIDGE
    ) -> tuple[np.ndarray, np.ndarray]:
        """Poses (M, 3) at query stamps (M,) and a mask (M,) of the matched ones (unmatched rows are NaN).

        A query is matched when it lies between two samples at most `max_bridge` s apart, or within
        `max_gap` s of a sample. Between two samples the pose is interpolated linearly (yaw along the
        shorter arc); before the first or after the last sample the end segment is extended.
        """
        query = np.asarray(query, dtype=float).reshape(-1)
        out = np.full((len(query), 3), np.nan)
        count = len(self.stamps)
        if count == 0 or len(query) == 0:
            return out, np.zeros(len(query), dtype=bool)
        matched, i, frac = self._segments(query, max_gap, max_bridge)
        if count == 1:
            out[matched] = self.poses[0]
            return out, matched
        p0, p1 = self.poses[i], self.poses[i + 1]
        xy = p0[:, :2] + frac[:, None] * (p1[:, :2] - p0[:, :2])
        yaw = wrap_angle(p0[:, 2] + frac * wrap_angle(p1[:, 2] - p0[:, 2]))
        out[matched] = np.column_stack([xy, yaw])[matched]
        return out, matched


def pose_errors(estimates: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and absolute yaw error (rad, in [0, pi]) between rows of two (M, 3) pose arrays."""
    estimates = np.asarray(estimates, dtype=float).reshape(-1, 3)
    reference = np.asarray(reference, dtype=float).reshape(-1, 3)
    position = np.hypot(estimates[:, 0] - reference[:, 0], estimates[:, 1] - reference[:, 1])
    yaw = np.abs(wrap_angle(estimates[:, 2] - reference[:, 2]))
    return position, yaw


@dataclass
class FullPoseErrors:
    """Per-row errors of full estimates against a full reference, in the world (map) frame, as evo's APE
    without alignment reports them (Grupp 2017): `translation` the 3D distance, `xy` its projection on the
    plane (evo `--project_to_plane xy`), `z` the absolute height difference, `yaw` the absolute wrapped ZYX-yaw
    difference, `rotation` the angle of R_ref^T R_est. All (M,), m or rad."""

    translation: np.ndarray
    xy: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    rotation: np.ndarray


def full_pose_errors(
    positions: np.ndarray, orientations: np.ndarray, ref_positions: np.ndarray, ref_orientations: np.ndarray
) -> FullPoseErrors:
    """Errors between rows of estimates (M, 3) + (M, 4) and reference poses (M, 3) + (M, 4)."""
    delta = np.asarray(positions, dtype=float).reshape(-1, 3) - np.asarray(ref_positions, dtype=float).reshape(-1, 3)
    orientations = np.asarray(orientations, dtype=float).reshape(-1, 4)
    ref_orientations = np.asarray(ref_orientations, dtype=float).reshape(-1, 4)
    yaw = np.abs(wrap_angle(yaw_from_quaternion(orientations) - yaw_from_quaternion(ref_orientations)))
    return FullPoseErrors(
        translation=np.linalg.norm(delta, axis=1),
        xy=np.hypot(delta[:, 0], delta[:, 1]),
        z=np.abs(delta[:, 2]),
        yaw=np.asarray(yaw, dtype=float).reshape(-1),
        rotation=rotation_angle(ref_orientations, orientations),
    )
