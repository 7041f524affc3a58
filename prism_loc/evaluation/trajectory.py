"""The robot's pose at every scan, as the TF tree gives it: map -> odom (+) odom -> base_link.

A localizer publishes map -> odom only at its filter updates (nav2_amcl `sendTransform` after each update
and republishes the last one on gated scans); between updates the robot moves in the map with the odometry.
So at a scan stamp t the pose is map -> odom of the latest update at or before t, composed with odom -> base at
t interpolated from the odometry. Scans before the first update (waiting for an initial pose, or for a global
localization's commit) have no map -> odom yet and no pose.

Each row has the full pose too. A planar backend's map -> odom (z = 0, no roll or pitch) gives the planar pose
lifted (z = 0, yaw only); a 3D backend's is a full transform, composed in SE(3) with odom -> base_link (wheel
odometry: planar, z = 0), and the row's planar view is that pose's x, y and ZYX yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prism_loc.evaluation.pose3d import compose3d, lift_planar, planar_of
from prism_loc.evaluation.reference import ReferencePath
from prism_loc.geometry import compose


@dataclass
class ScanTrajectory:
    """One row per scan from the first filter update on."""

    stamp: np.ndarray  # (N,) s, the scans' header stamps
    pose: np.ndarray  # (N, 3) map -> base_link, x y (m) yaw (rad)
    map_to_odom: np.ndarray  # (N, 3) of the latest update at or before the stamp
    odom: np.ndarray  # (N, 3) odom -> base_link at the stamp
    update_index: np.ndarray  # (N,) int: which update's map -> odom
    position: np.ndarray  # (N, 3) m, map -> base_link
    orientation: np.ndarray  # (N, 4) x y z w, map -> base_link

    def full_rows(self) -> np.ndarray:
        """(N, 8) t, x, y, z, qx, qy, qz, qw (a TUM file's columns)."""
        return np.column_stack([self.stamp, self.position, self.orientation]).reshape(-1, 8)

    def __len__(self) -> int:
        return len(self.stamp)


def odometry_at(odometry: ReferencePath, stamps: np.ndarray) -> np.ndarray:
    """(N, 3) odom -> base at stamps (N,): interpolated, held constant outside the odometry's span (as
    `PoseHistory.at`); NaN rows when there is no odometry at all."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    if len(odometry) == 0:
        return np.full((len(stamps), 3), np.nan)
    clamped = np.clip(stamps, odometry.stamps[0], odometry.stamps[-1])
    poses, _ = odometry.interpolate(clamped, max_gap=math.inf)
    return poses


def poses_at_scans(
    scan_stamps: np.ndarray,
    update_stamps: np.ndarray,
    update_map_to_odom: np.ndarray,
    odometry: ReferencePath,
    map_to_odom_position: np.ndarray | None = None,
    map_to_odom_orientation: np.ndarray | None = None,
) -> ScanTrajectory:
    """The TF-tree pose at every scan stamp (N,) with an update at or before it.

    `update_stamps` (K,) non-decreasing with `update_map_to_odom` (K, 3): the map -> odom each update published,
    and its full transform `map_to_odom_position` (K, 3), `map_to_odom_orientation` (K, 4) (None: planar).
    """
    scan_stamps = np.sort(np.asarray(scan_stamps, dtype=float).reshape(-1), kind="stable")
    update_stamps = np.asarray(update_stamps, dtype=float).reshape(-1)
    update_map_to_odom = np.asarray(update_map_to_odom, dtype=float).reshape(-1, 3)
    index = np.searchsorted(update_stamps, scan_stamps, side="right") - 1
    keep = index >= 0
    stamps, index = scan_stamps[keep], index[keep]
    map_to_odom = update_map_to_odom[index]
    odom = odometry_at(odometry, stamps)
    pose = compose(map_to_odom, odom).reshape(-1, 3)
    position, orientation = lift_planar(pose)
    if map_to_odom_position is not None and map_to_odom_orientation is not None:
        m2o_position = np.asarray(map_to_odom_position, dtype=float).reshape(-1, 3)[index]
        m2o_orientation = np.asarray(map_to_odom_orientation, dtype=float).reshape(-1, 4)[index]
        # Rows under a planar map -> odom keep the planar composition (bit for bit what laser2d always wrote).
        full = (m2o_position[:, 2] != 0.0) | np.any(m2o_orientation[:, :2] != 0.0, axis=1)
        if np.any(full):
            odom_position, odom_orientation = lift_planar(odom[full])
            position[full], orientation[full] = compose3d(
                m2o_position[full], m2o_orientation[full], odom_position, odom_orientation
            )
            pose[full] = planar_of(position[full], orientation[full])
    return ScanTrajectory(stamps, pose, map_to_odom, odom, index, position, orientation)
