"""Reference trajectories: planar poses from pose-carrying messages, and interpolation at query stamps.

A reference (ground truth, a motion-capture topic, another localizer's output) is a time series of planar
poses. Metrics compare an estimate at its update stamp with the reference interpolated at that stamp:
linear in x and y, along the shorter arc in yaw. Inside the reference's span the pose is
interpolated between the two samples around the query; outside it, the end segment is extended by at most
`max_gap` (no extrapolation beyond it). A hole in the reference longer than `max_bridge` is not bridged:
there only queries within `max_gap` of a sample are matched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    return np.array([position[0], position[1], yaw_from_quaternion(orientation)], dtype=float)


@dataclass
class ReferencePath:
    stamps: np.ndarray  # (K,) s, non-decreasing
    poses: np.ndarray  # (K, 3) x, y, yaw

    def __post_init__(self) -> None:
        self.stamps = np.asarray(self.stamps, dtype=float).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=float).reshape(-1, 3)
        if len(self.stamps) != len(self.poses):
            raise ValueError(f"{len(self.stamps)} stamps for {len(self.poses)} poses")
        if np.any(np.diff(self.stamps) < 0):
            order = np.argsort(self.stamps, kind="stable")
            self.stamps, self.poses = self.stamps[order], self.poses[order]

    def __len__(self) -> int:
        return len(self.stamps)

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
        after = np.searchsorted(self.stamps, query, side="left")
        gap_after = np.abs(self.stamps[np.minimum(after, count - 1)] - query)
        gap_before = np.abs(query - self.stamps[np.maximum(after - 1, 0)])
        inside = (after > 0) & (after < count)
        bridged = inside & (gap_after + gap_before <= max_bridge)
        matched = bridged | (np.minimum(gap_after, gap_before) <= max_gap)
        if count == 1:
            out[matched] = self.poses[0]
            return out, matched
        # Segment [i, i+1] that brackets the query, clipped to the end segments for extrapolation.
        i = np.clip(after - 1, 0, count - 2)
        t0, t1 = self.stamps[i], self.stamps[i + 1]
        span = t1 - t0
        frac = np.divide(query - t0, span, out=np.zeros_like(query), where=span > 0)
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
