"""The full pose of the estimate and what ndt3d draws: a planar estimate lifted onto the ground, its 6 x 6
covariance and the scored cloud (the NDT voxels around the robot: prism_loc.ndt.voxel_map.ellipsoids_near)."""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import wrap_angle
from prism_loc.ndt import pose_matrix


def full_covariance(
    particles: np.ndarray, weights: np.ndarray, zrp: np.ndarray, mean: np.ndarray, planar: np.ndarray
) -> np.ndarray:
    """(6, 6) covariance over x y z roll pitch yaw (ROS order) of the weighted particles (N, 3) with their ground
    z / roll / pitch (N, 3), second moments about the 6-vector `mean`. The x y yaw entries are the cluster's
    `planar` (3, 3), whose yaw is decoupled as nav2's: yaw's other cross terms are zero too, so the matrix stays
    positive semi-definite (a 5 x 5 moment matrix plus one variance)."""
    six = np.column_stack([particles[:, 0], particles[:, 1], zrp, particles[:, 2]])
    dev = six - mean
    dev[:, 5] = wrap_angle(dev[:, 5])
    w = weights / weights.sum()
    cov = (dev * w[:, None]).T @ dev
    cov[5, :] = cov[:, 5] = 0.0
    cov[np.ix_([0, 1, 5], [0, 1, 5])] = planar
    return 0.5 * (cov + cov.T)


def cloud_in_map(pose6: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, 3) float32: base-frame points (M, 3) at the 6-DoF pose, in the map frame."""
    m = pose_matrix(pose6)
    return (points @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
