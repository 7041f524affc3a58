"""The histories side of a replay session: read-only views of its `ReplayRecord` (the updates, the odometry and
reference paths, the seeds, map -> odom over time, the pose at any time, the TF-tree trajectory), as the
`Session` mixin `SessionHistories`. A seek truncates the record; these read whatever it holds now."""

from __future__ import annotations

import numpy as np

from prism_loc.backend import UpdateResult
from prism_loc.evaluation.history import PoseHistory, UpdateArrays
from prism_loc.evaluation.trajectory import ScanTrajectory
from prism_loc.replay.record import ReplayRecord
from prism_loc.replay.topics import OdometrySource


class SessionHistories:
    """What `Session` has recorded so far; it sets `_record` and `odometry`."""

    _record: ReplayRecord
    odometry: OdometrySource

    @property
    def updates(self) -> list[UpdateResult]:
        """Every filter update so far, in order (do not modify)."""
        return self._record.updates.items()

    def update_arrays(self) -> UpdateArrays:
        return self._record.updates.arrays()

    def odometry_path(self) -> np.ndarray:
        """(K, 4) t, x, y, yaw: the odometry so far, placed in the map through the current map -> odom."""
        return self._record.odometry_path()

    def reference_path(self) -> np.ndarray:
        """(K, 4) t, x, y, yaw of the reference topic so far (empty without one)."""
        return self._record.reference_path()

    def seed_stamps(self) -> np.ndarray:
        """(K,) stamps (s) at which the filter was given a pose so far: the log's /initialpose or the user's seeds."""
        return self._record.seeds.arrays()

    def reference_poses(self) -> np.ndarray:
        """(K, 8) t, x, y, z, qx, qy, qz, qw of the reference topic so far, its poses as given (empty without one)."""
        return self._record.reference.path().full_rows()

    def map_to_odom_at(self, t: float) -> np.ndarray | None:
        return self._record.map_to_odom.latest_at(t)

    def odom_at(self, t: float) -> np.ndarray | None:
        """(3,) odom -> base at t, interpolated from the odometry (held outside its span); None without any."""
        return self._record.odom.at(t)

    def scan_trajectory(self) -> ScanTrajectory:
        """The pose at every scan so far from the first filter update on, as the TF tree gives it (without
        odom -> base_link: the estimates themselves, one per update); `ReplayRecord.scan_trajectory`."""
        return self._record.scan_trajectory(has_odometry=bool(self.odometry.topic or self.odometry.parent))

    def pose_at(self, t: float) -> np.ndarray | None:
        """(3,) map -> base at t: the map -> odom published then (+) odometry at t; None before an estimate."""
        return self._record.pose_at(t)

    @property
    def _odom(self) -> PoseHistory:  # odom -> base_link so far (tests compare pose_at with it)
        return self._record.odom
