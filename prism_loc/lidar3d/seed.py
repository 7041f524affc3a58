"""A seed for lidar3d as a 6-DoF pose: planar seeds (a click, RViz's 2D Pose Estimate, `--initial-pose X Y YAW`)
stand on the map's ground; a 6-DoF seed (`--initial-pose X Y Z ROLL PITCH YAW`, the initial_pose_* parameters)
is taken as it is.

A planar (x, y, yaw) takes z = ground + base_height and the roll and pitch of a base resting on the ground there
(`prism_loc.ndt3d.ground.GroundGrid.ground_at`), as Autoware's pose initializer fits a 2D estimate's height to the
map; its 3 x 3 covariance fills the x y yaw rows of the 6 x 6 (ROS order), and z, roll, pitch take the ground's
own uncertainty, GROUND_Z_STD and GROUND_TILT_STD.
"""

from __future__ import annotations

import numpy as np

from prism_loc.backend import PLANAR_ROWS
from prism_loc.errors import UserError
from prism_loc.ndt.euler import pose_matrix
from prism_loc.ndt3d.ground import GroundGrid

GROUND_Z_STD = 0.1  # m: a ground cell's plane against the floor it was fitted to, plus where base_link really is
GROUND_TILT_STD = 0.05  # rad: the same for roll and pitch (a handheld sensor is tilted far more: the NDT finds it)


def seed_pose(
    pose: np.ndarray, covariance: np.ndarray, ground: GroundGrid, base_height: float, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """(map <- base_link (4, 4), covariance (6, 6)) of a seed: pose (3,) x y yaw or (6,) x y z roll pitch yaw (m,
    rad), covariance (3, 3) over x y yaw or (6, 6) in ROS order. A UserError naming `what` when they are not
    finite or of those shapes."""
    pose = np.asarray(pose, dtype=float).reshape(-1)
    covariance = np.asarray(covariance, dtype=float)
    if pose.shape not in ((3,), (6,)) or covariance.shape not in ((3, 3), (6, 6)):
        raise UserError(
            f"{what}: expected a pose of 3 (x y yaw) or 6 (x y z roll pitch yaw) numbers and a 3 x 3 or 6 x 6 "
            f"covariance, got {pose.shape} and {covariance.shape}"
        )
    if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(covariance))):
        raise UserError(f"{what}: the pose {pose.tolist()} and its covariance must be finite")
    if len(pose) == 3:
        z, roll, pitch = (float(v[0]) for v in ground.ground_at(pose[None, :2], pose[2:3]))
        pose = np.array([pose[0], pose[1], z + base_height, roll, pitch, pose[2]])
    full = np.diag([0.0, 0.0, GROUND_Z_STD**2, GROUND_TILT_STD**2, GROUND_TILT_STD**2, 0.0])
    if covariance.shape == (3, 3):
        full[np.ix_(PLANAR_ROWS, PLANAR_ROWS)] = covariance
    else:
        full = covariance.copy()
    return pose_matrix(pose), 0.5 * (full + full.T)
