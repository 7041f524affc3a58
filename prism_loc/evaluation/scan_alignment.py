"""How well scans fit a map at given poses: the share of each scan's endpoints within 0.10 m of a wall.

The judge where a log has no reference (issue 18): draw every valid return of a scan at the pose the TF tree gives
for its stamp and count the endpoints that land within `NEAR_WALL` of an occupied cell. It measures the estimate
with the whole scan, not the beams the filter chose, and against the map's occupied cells as they are (nav2's
distance, not the field our sensor model uses), so the judge is the same for every model it compares.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prism_loc.geometry import transform_points
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import Replay
from prism_loc.laser2d.likelihood_field import obstacle_distance
from prism_loc.laser2d.scan import laser_mount, select_beams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan, TFMessage
from prism_loc.tf_buffer import TfBuffer, TransformError

NEAR_WALL = 0.10  # m: an endpoint this close to an occupied cell "is on a wall" (issue 18's measure)
MOUNT_TOLERANCE = 1.0  # s: nav2's transform_tolerance, for a mount published on /tf (the Neato's)


@dataclass
class LaserEndpoints:
    """Every scan of a log as endpoints in the base frame: scan k is points[offsets[k]:offsets[k + 1]]."""

    stamps: np.ndarray  # (K,) s, the scans' header stamps
    points: np.ndarray  # (P, 2) m, base frame
    offsets: np.ndarray  # (K + 1,) int

    def scan(self, k: int) -> np.ndarray:
        return self.points[self.offsets[k] : self.offsets[k + 1]]


def read_endpoints(
    log_path: str | Path, scan_topic: str, base_frame: str, reorder_window: float = 0.5
) -> LaserEndpoints:
    """Every valid return (finite, inside the scan's own range limits) of `scan_topic`, placed in `base_frame` with
    the mount from /tf_static and /tf at the scan's stamp (a mirrored mount sweeps the other way, as in laser2d).
    Scans whose mount TF cannot be looked up are left out."""
    tf = TfBuffer()
    stamps, chunks = [], []
    reader = open_log(log_path)
    topics = [t for t in ("/tf_static", "/tf") if t in reader.index.topics] + [scan_topic]
    for item in Replay(reader, topics, reorder_window=reorder_window):
        msg = item.msg
        if isinstance(msg, TFMessage):
            for transform in msg.transforms:
                tf.add(transform, msg.static)
        elif isinstance(msg, LaserScan) and item.topic == scan_topic:
            try:
                mount, mirrored = laser_mount(tf, base_frame, msg.frame_id, msg.stamp, MOUNT_TOLERANCE)
            except TransformError:
                continue
            beams = select_beams(msg, len(msg.ranges), 0.0, 0.0)
            if mirrored:
                beams.bearings = -beams.bearings
            stamps.append(float(msg.stamp))
            chunks.append(transform_points(mount, beams.points()))
    order = np.argsort(stamps, kind="stable")  # the replay's header-stamp order may swap scans within its window
    chunks = [chunks[i] for i in order]
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in chunks])]).astype(np.int64)
    points = np.concatenate(chunks) if chunks else np.zeros((0, 2))
    return LaserEndpoints(np.asarray(stamps, dtype=float)[order], points.reshape(-1, 2), offsets)


class WallDistance:
    """Distance (m) from any map point to the nearest occupied cell centre; off the map counts as far."""

    def __init__(self, grid: OccupancyGrid, cap: float = 1.0) -> None:
        self.grid, self.cap = grid, cap
        self.distance = obstacle_distance(grid, cap)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        rc = self.grid.world_to_cell(points)
        inside = self.grid.contains(rc)
        d = np.full(len(rc), self.cap, dtype=np.float64)
        d[inside] = self.distance[rc[inside, 0], rc[inside, 1]]
        return d


def scan_alignment(
    walls: WallDistance, endpoints: LaserEndpoints, stamps: np.ndarray, poses: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (M,), share (M,)): for each pose (N, 3) at stamps (N,) that is a scan's stamp, the share of that
    scan's endpoints within NEAR_WALL of an occupied cell. Scans without valid returns are left out."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(endpoints.stamps) == 0:
        return stamps[:0], np.zeros(0)
    k = np.minimum(np.searchsorted(endpoints.stamps, stamps), len(endpoints.stamps) - 1)
    counts = np.diff(endpoints.offsets)[k]
    rows = np.flatnonzero((endpoints.stamps[k] == stamps) & (counts > 0))
    scans, counts = k[rows], counts[rows]
    # One pass over all endpoints: each pose repeated for its scan's points, no loop over scans.
    owner = np.repeat(np.arange(len(scans)), counts)
    first = np.cumsum(counts) - counts  # where each scan's points start in the gathered array
    index = endpoints.offsets[scans][owner] + np.arange(len(owner)) - first[owner]
    world = _apply(poses[rows][owner], endpoints.points[index])
    near = walls(world) < NEAR_WALL
    share = np.bincount(owner, weights=near, minlength=len(scans)) / counts
    return stamps[rows], share


def _apply(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Each point (P, 2) moved by its own pose (P, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x, y = points[:, 0], points[:, 1]
    return np.column_stack([poses[:, 0] + c * x - s * y, poses[:, 1] + s * x + c * y])
