"""The robot's pose at every scan, as the TF tree gives it: map -> odom (+) odom -> base_link.

A localizer publishes map -> odom only at its filter updates (nav2_amcl `sendTransform` after each update
and republishes the last one on gated scans); between updates the robot moves in the map with the odometry.
So at a scan stamp t the pose is map -> odom of the latest update at or before t, composed with odom -> base at
t interpolated from the odometry. Scans before the first update (waiting for an initial pose, or for a global
localization's commit) have no map -> odom yet and no pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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
    scan_stamps: np.ndarray, update_stamps: np.ndarray, update_map_to_odom: np.ndarray, odometry: ReferencePath
) -> ScanTrajectory:
    """The TF-tree pose at every scan stamp (N,) with an update at or before it.

    `update_stamps` (K,) non-decreasing with `update_map_to_odom` (K, 3): the map -> odom each update published.
    """
    scan_stamps = np.sort(np.asarray(scan_stamps, dtype=float).reshape(-1), kind="stable")
    update_stamps = np.asarray(update_stamps, dtype=float).reshape(-1)
    update_map_to_odom = np.asarray(update_map_to_odom, dtype=float).reshape(-1, 3)
    index = np.searchsorted(update_stamps, scan_stamps, side="right") - 1
    keep = index >= 0
    stamps, index = scan_stamps[keep], index[keep]
    map_to_odom = update_map_to_odom[index]
    odom = odometry_at(odometry, stamps)
    return ScanTrajectory(stamps, compose(map_to_odom, odom).reshape(-1, 3), map_to_odom, odom, index)
