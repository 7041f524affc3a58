"""The full pose of the estimate: the heaviest cluster's planar pose lifted onto the ground, its 6 x 6 covariance,
map -> odom, and the scored cloud in the map frame that ndt3d draws."""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import quaternion_from_rpy, wrap_angle
from prism_loc.mcl.clustering import cluster_particles
from prism_loc.mcl.filter import map_to_odom
from prism_loc.ndt import pose_matrix
from prism_loc.ndt3d.filter_state import Ndt3dFilter
from prism_loc.ndt3d.sensor import NdtSensorModel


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


def estimate(
    f: Ndt3dFilter, sensor: NdtSensorModel, bins: np.ndarray | None, zrp: np.ndarray, odom_pose: np.ndarray | None
) -> None:
    """The pose (heaviest cluster), its full pose on the ground, covariances and map -> odom, into `f`; `zrp`:
    the particles' (N, 3) z, roll, pitch, `bins` the resampling's KLD bins (None: cluster without them)."""
    clusters = cluster_particles(f.particles, f.weights, bins)
    f.pose, f.covariance = clusters.means[0], clusters.covariances[0]
    z, roll, pitch = sensor.z_roll_pitch(f.pose[None])[0]
    f.position = np.array([f.pose[0], f.pose[1], z])
    f.roll_pitch = (float(roll), float(pitch))
    f.orientation = quaternion_from_rpy(roll, pitch, f.pose[2])
    mean6 = np.array([f.pose[0], f.pose[1], z, roll, pitch, f.pose[2]])
    best = clusters.labels == 0
    f.pose_covariance = full_covariance(f.particles[best], f.weights[best], zrp[best], mean6, f.covariance)
    f.map_to_odom = map_to_odom(f.pose, odom_pose)
