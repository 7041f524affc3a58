"""One cloud made ready for the NDT score: into the base frame, cropped, downsampled, drawn, deskewed.

Order of the steps, cheapest first: the range crop (distance from the sensor) and the height crop (z in the base
frame) on every point; then the voxel downsample (`scan_leaf_size`: evens the density, a lidar's near field holds
most points), the ground split (voxels less than `score_ground_clearance` above the map's ground under them, at the
odometry-predicted pose, are left out: ground says where z, roll and pitch are, which the ground grid already gives,
and nothing of x, y, yaw), and a draw of `scan_points` with the filter's RNG; only the kept points are deskewed. Deskewing after
the draw moves the same points as before it (each point moves by its own time); only which point stands for its
voxel can differ from a deskew-first pipeline, by the few cm the sweep moves a point.

Deskewing (prism_loc.cloud.deskew) re-expresses each point, taken at stamp + time, in the base frame at the stamp:
the points are first put into the base frame with the (rigid) mount, then moved with the base's motion in the odom
frame. That motion is constant-velocity: odom -> base from TF at stamp - SWEEP_WINDOW and at the stamp, continued
linearly (PoseTrack extrapolates its end segments), or, when TF has no such history, the last odometry's twist.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from prism_loc.cloud import (
    ConstantTwist,
    PoseInterpolator,
    PoseTrack,
    deskew,
    random_subsample,
    range_mask,
    voxel_downsample,
)
from prism_loc.geometry import quaternion_to_matrix
from prism_loc.messages import Odometry, PointCloud
from prism_loc.tf_buffer import TfBuffer, TransformError

SWEEP_WINDOW = 0.1  # s; the odometry interval the base velocity is taken over (one sweep of a 10 Hz lidar)
# Fewer voxels above the ground than this: score them all, ground included. In an open field the update then runs
# on odometry with a near-flat score, as it did before ground was left out, instead of on a handful of points.
MIN_STRUCTURE_POINTS = 20


@dataclass
class PreparedCloud:
    points: np.ndarray  # (K, 3) float64 m, base frame at the cloud's stamp
    received: int  # points in the message
    cropped: int  # left after the range and height crops
    deskewed: bool  # per-point times were used to move the points
    deskew_note: str  # why not, when the cloud had times but was not deskewed
    ground_left_out: int = 0  # downsampled points near the ground, not scored
    downsampled: int = 0  # points after the voxel downsample, before the ground split and the draw


def sweep_motion(
    tf: TfBuffer,
    odom_frame: str,
    base_frame: str,
    stamp: float,
    tolerance: float,
    odometry: Odometry | None,
) -> PoseInterpolator | None:
    """The base frame's motion around `stamp` (see the module docstring); None when nothing tells it."""
    stamps = np.array([stamp - SWEEP_WINDOW, stamp])
    try:
        position, rotation = tf.lookup(odom_frame, base_frame, stamps, tolerance)
        return PoseTrack(stamps, position, rotation)
    except TransformError:
        pass
    if odometry is not None and abs(odometry.stamp - stamp) <= max(tolerance, SWEEP_WINDOW):
        return ConstantTwist(np.asarray(odometry.linear_velocity), np.asarray(odometry.angular_velocity))
    return None


def prepare_cloud(
    cloud: PointCloud,
    mount: tuple[np.ndarray, np.ndarray],
    *,
    min_range: float,
    max_range: float,
    min_height: float,
    max_height: float,
    leaf_size: float,
    max_points: int,
    rng: np.random.Generator,
    motion: PoseInterpolator | None,
    above_ground: Callable[[np.ndarray], np.ndarray] | None = None,
    ground_clearance: float = 0.0,
) -> PreparedCloud:
    """The cloud's points in the base frame, ready to score. mount: (translation (3,), quaternion (4,)) of the
    sensor in the base frame at the stamp; motion: the base's motion for deskewing, or None. above_ground:
    base-frame points (K, 3) -> (K,) m above the map's ground; the downsampled points lower than
    `ground_clearance` are left out before the draw (unless fewer than MIN_STRUCTURE_POINTS would be left)."""
    xyz = np.asarray(cloud.xyz, dtype=np.float64).reshape(-1, 3)
    rotation = quaternion_to_matrix(np.asarray(mount[1], dtype=float))
    base = xyz @ rotation.T + np.asarray(mount[0], dtype=float)
    keep = range_mask(xyz, min_range, max_range) & (base[:, 2] >= min_height) & (base[:, 2] < max_height)
    idx = np.flatnonzero(keep)
    cropped = len(idx)
    left_out = downsampled = 0
    if cropped:
        idx = idx[voxel_downsample(base[idx], leaf_size)]  # finite points (range_mask): preprocess's crop keeps all
        downsampled = len(idx)
        if above_ground is not None and ground_clearance > 0.0:
            structure = above_ground(base[idx]) >= ground_clearance
            if np.count_nonzero(structure) >= MIN_STRUCTURE_POINTS:
                left_out = len(idx) - int(np.count_nonzero(structure))
                idx = idx[structure]
        idx = idx[random_subsample(len(idx), max_points, rng)]
    points = base[idx]
    note = ""
    deskewed = False
    if cloud.time is not None and len(points):
        times = np.asarray(cloud.time, dtype=float)[idx]
        if motion is None:
            note = "no odometry over the sweep to deskew with"
        elif np.any(times != 0.0):
            points = deskew(points, times, motion, float(cloud.stamp))
            deskewed = True
    return PreparedCloud(points, len(xyz), cropped, deskewed, note, left_out, downsampled)
