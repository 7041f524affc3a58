"""What a replay session records as it goes, and the paths and poses derived from it.

Seven histories, in the order a `Snapshot` keeps their lengths: the filter updates, odom -> base_link, the
reference, the map -> odom published from each stamp on, the scan stamps, the map -> odom of each update (in
full for a 3D backend) and the stamps of the seeds. Derived: the pose at any time (map -> odom (+) odometry),
the odometry placed in the map, and the pose at every scan as the TF tree gives it (`evaluation.trajectory`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from prism_loc.backend import UpdateResult, full_pose
from prism_loc.evaluation.history import History, PoseHistory, StampHistory, UpdateHistory
from prism_loc.evaluation.pose3d import compose3d, inverse3d, lift_planar
from prism_loc.evaluation.trajectory import ScanTrajectory, poses_at_scans
from prism_loc.geometry import compose, inverse


class ReplayRecord:
    """The histories of one replay since its start; a seek truncates them to a snapshot's `lengths()`."""

    def __init__(self) -> None:
        self.updates = UpdateHistory()
        self.odom = PoseHistory()  # odom -> base_link of the odometry source
        self.reference = PoseHistory()
        self.map_to_odom = PoseHistory()  # the map -> odom the estimator published from each stamp on
        self.scans = StampHistory()  # header stamps of every sensor message dispatched
        self.seeds = StampHistory()  # stamps at which the filter was given a pose (log /initialpose or the user's)
        self.update_map_to_odom = PoseHistory()  # the map -> odom each filter update published

    @property
    def histories(self) -> tuple[History, ...]:
        return (
            self.updates,
            self.odom,
            self.reference,
            self.map_to_odom,
            self.scans,
            self.update_map_to_odom,
            self.seeds,
        )

    def lengths(self) -> tuple[int, ...]:
        return tuple(len(history) for history in self.histories)

    def capacities(self) -> list[int]:
        """How many items each history can still give back (a snapshot longer than that cannot be restored)."""
        return [history.capacity for history in self.histories]

    def truncate(self, lengths: Sequence[int]) -> None:
        for history, length in zip(self.histories, lengths, strict=True):
            history.truncate(length)

    def discard_after(self, kept: Sequence[int]) -> None:
        """Drop what is held beyond both the current length and `kept` (the latest snapshot's lengths)."""
        for history, length in zip(self.histories, kept, strict=True):
            history.discard_after(max(len(history), length))

    # --- recording --------------------------------------------------------------------------------------
    def record_map_to_odom(
        self, stamp: float, published: np.ndarray | None, pose: np.ndarray | None = None
    ) -> np.ndarray | None:
        """Keep the map -> odom in effect from `stamp` on: the one the estimator `published` (its state's), else
        the one that puts the odometry at `pose`; None (nothing kept) without either."""
        map_to_odom = published
        if map_to_odom is None and pose is not None and len(self.odom):
            map_to_odom = compose(pose, inverse(self.odom.at(stamp)))
        if map_to_odom is not None:
            self.map_to_odom.add(stamp, map_to_odom)
        return map_to_odom

    def record_update(self, update: UpdateResult, published: np.ndarray | None) -> None:
        """A filter update and the map -> odom the estimator `published` after it."""
        self.updates.append(update)
        map_to_odom = self.record_map_to_odom(update.stamp, published, update.pose)
        if map_to_odom is not None:
            self.update_map_to_odom.add(update.stamp, map_to_odom, *self._full_map_to_odom(update))

    def _full_map_to_odom(self, update: UpdateResult) -> tuple[np.ndarray | None, np.ndarray | None]:
        """A 3D backend's map -> odom as the full transform it publishes: its full pose at the update (*) the
        inverse of odom -> base_link there (planar wheel odometry, z = 0). (None, None) for a planar update, whose
        map -> odom is the planar one `record_map_to_odom` keeps, or without odometry."""
        if update.position is None and update.orientation is None:
            return None, None
        odom = self.odom.at(update.stamp)
        if odom is None:
            return None, None
        # Without the covariance: its 6 x 6, filled at every update, is not part of the transform.
        position, orientation, _ = full_pose(update.pose, None, update.position, update.orientation)
        return compose3d(position, orientation, *inverse3d(*lift_planar(odom)))

    # --- derived ----------------------------------------------------------------------------------------
    def pose_at(self, t: float) -> np.ndarray | None:
        """(3,) map -> base at t: the map -> odom published then (+) odometry at t; None before an estimate."""
        map_to_odom = self.map_to_odom.latest_at(t)
        odom = self.odom.at(t)
        if map_to_odom is None or odom is None:
            return None
        return compose(map_to_odom, odom)

    def odometry_path(self) -> np.ndarray:
        """(K, 4) t, x, y, yaw: the odometry so far, placed in the map through the current map -> odom."""
        stamps, poses = self.odom.arrays()
        state_m2o = self.map_to_odom.latest_at(math.inf)
        if state_m2o is not None:
            poses = compose(state_m2o, poses)
        return np.column_stack([stamps, poses]).reshape(-1, 4)

    def reference_path(self) -> np.ndarray:
        """(K, 4) t, x, y, yaw of the reference so far (empty without one)."""
        stamps, poses = self.reference.arrays()
        return np.column_stack([stamps, poses]).reshape(-1, 4)

    def scan_trajectory(self, has_odometry: bool) -> ScanTrajectory:
        """The pose at every scan from the first filter update on, as the TF tree gives it: map -> odom of the
        latest update at or before the scan's stamp (+) odom -> base at that stamp. Without odometry
        (`has_odometry` false) the filter's full pose at each update (map -> base_link), one row per update."""
        if not has_odometry:
            return self._update_trajectory()
        path = self.update_map_to_odom.path()
        return poses_at_scans(
            self.scans.arrays(), path.stamps, path.poses, self.odom.path(), path.positions, path.orientations
        )

    def _update_trajectory(self) -> ScanTrajectory:
        u = self.updates.arrays()
        n = len(u.stamp)
        zeros = np.zeros((n, 3))
        return ScanTrajectory(
            stamp=np.asarray(u.stamp, dtype=float),
            pose=np.asarray(u.pose, dtype=float).reshape(n, 3),
            map_to_odom=zeros,
            odom=zeros,
            update_index=np.arange(n),
            position=np.asarray(u.position, dtype=float).reshape(n, 3),
            orientation=np.asarray(u.orientation, dtype=float).reshape(n, 4),
        )
