"""The TF an MCL backend reads odom -> base and the sensor mount from: /tf, /tf_static and odometry messages.

Odometry becomes the odom -> child transform unless /tf already carries that edge (a robot publishes both). When
the configured base frame is not in TF but the odometry's child is, that child is used, with a warning: a log
recorded with base_link and a parameter file saying base_footprint still localizes.
"""

from __future__ import annotations

import numpy as np

from prism_loc.messages import Odometry, Transform
from prism_loc.tf_buffer import TfBuffer, TransformError


class OdometryTf:
    """A `TfBuffer` fed with transforms and odometry, and the base frame to look poses up in."""

    def __init__(self) -> None:
        self.buffer = TfBuffer()
        # (parent, child) seen on /tf: odometry does not duplicate them
        self.dynamic_edges: set[tuple[str, str]] = set()
        self.odom_child: str | None = None  # the child frame of the last odometry message

    def add_transform(self, transform: Transform, static: bool) -> None:
        self.buffer.add(transform, static)
        if not static:
            self.dynamic_edges.add((transform.frame_id.lstrip("/"), transform.child_frame_id.lstrip("/")))

    def add_odometry(self, odometry: Odometry) -> None:
        parent, child = odometry.frame_id.lstrip("/"), odometry.child_frame_id.lstrip("/")
        self.odom_child = child
        if (parent, child) in self.dynamic_edges:
            return
        self.buffer.add(Transform(odometry.stamp, parent, child, odometry.position, odometry.orientation), False)

    def base_frame(self, wanted: str) -> tuple[str, str]:
        """The base frame to use, and a warning when it is not `wanted` (the configured one)."""
        frames = set(self.buffer.frames)
        if wanted in frames or self.odom_child is None or self.odom_child not in frames:
            return wanted, ""
        return self.odom_child, (
            f"base_frame_id {wanted!r} is not in TF; using the odometry's child frame {self.odom_child!r}"
        )

    def odom_pose_or_none(self, odom_frame: str, base: str, stamp: float, tolerance: float) -> np.ndarray | None:
        """(3,) odom -> base at `stamp`, or None when TF cannot say (a seed before the odometry starts)."""
        try:
            return self.buffer.lookup_pose2d(odom_frame, base, stamp, tolerance)
        except TransformError:
            return None
