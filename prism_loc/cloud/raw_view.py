"""The last cloud as received, for drawing before any pose: in the odom frame as RViz shows it with no map -> odom.

A 3D backend waiting for its initial pose has nothing at an estimate to draw; the raw cloud in the odom frame
(or, without odometry, at the sensor's origin) shows the user the walls the robot sees, so they can tell where
on the map to click. This is a drawing aid only: it never touches the filter's RNG or state, so a replay with
it is bit for bit the replay without it.

`drawables["raw_cloud"]` = {"points" (M, 3) float32 m in `frame`, "frame": the frame's name}; the backends hand
it over only while they wait for a pose (see prism_loc.backend.EstimatorState.drawables).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from prism_loc.geometry import quaternion_to_matrix
from prism_loc.messages import PointCloud
from prism_loc.tf_buffer import TfBuffer, TransformError

# A 128 x 1024 Ouster sweep has 131,072 points; 20,000 read as the same walls from a whole-map view and cost the
# browser a seventh, and the copy a snapshot-free 240 KB.
RAW_CLOUD_MAX_POINTS = 20_000
# s a TF may be extrapolated to the cloud's stamp, for backends without a transform_tolerance parameter: one sweep
# of a 10 Hz lidar (a drawing that far off is still where the walls are, to a click's precision)
RAW_TF_TOLERANCE_S = 0.1


def raw_cloud(
    cloud: PointCloud,
    tf: TfBuffer,
    frames: Sequence[str],
    tolerance: float,
    max_points: int = RAW_CLOUD_MAX_POINTS,
) -> dict[str, np.ndarray | str]:
    """drawables["raw_cloud"] of `cloud`: its returns (finite, not at the sensor's origin: a driver's "no return")
    in the first of `frames` TF joins to the cloud's frame at its stamp, else in the cloud's own frame (the sensor
    at the origin). At most `max_points`, an even stride through the sweep (deterministic: no RNG)."""
    xyz = np.asarray(cloud.xyz, dtype=np.float32).reshape(-1, 3)
    valid = np.flatnonzero(np.all(np.isfinite(xyz), axis=1) & np.any(xyz != 0.0, axis=1))
    if len(valid) > max_points:
        valid = valid[(np.arange(max_points, dtype=np.int64) * len(valid)) // max_points]
    points = xyz[valid]
    for frame in frames:
        try:
            translation, rotation = tf.lookup(frame, cloud.frame_id, float(cloud.stamp), tolerance)
        except TransformError:
            continue
        r = quaternion_to_matrix(np.asarray(rotation, dtype=float)).astype(np.float32)
        return {"points": points @ r.T + np.asarray(translation, dtype=np.float32), "frame": frame}
    return {"points": points.copy(), "frame": cloud.frame_id.lstrip("/")}
