"""Gravity from one scan: the dominant floor plane below the sensor, and the rotation that levels the scan.

A 2D projection of a 3D scan only matches a 2D projection of the map when both are taken along gravity: a handheld
sensor tilted by 20 deg (the BALM scans) smears a wall 10 m away over 3.6 m of height, so a height band cut in the
sensor frame slices the wrong structure (hdl_global_localization levels its scans with the IMU for the same reason).
Without an IMU the floor says where "up" is: RANSAC (Fischler and Bolles 1981) over planes through three scan points,
kept only when nearly horizontal (within `max_tilt` of the sensor's z) and below the sensor (a ceiling is above it,
a wall is not horizontal), the one with the most inliers refined by least squares (the smallest principal axis of
its inliers). The floor's distance below the sensor is the sensor's height, which places the scan's height band
above the ground as the map's is placed above its ground grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RANSAC_PLANES = 192  # triplets tried: with half the near points on the floor, 1 - (1 - 1/8)^192 ~ 1 - 1e-11
INLIER_DISTANCE = 0.08  # m from the plane: the lidar's range noise plus a floor's unevenness
MIN_INLIER_SHARE = 0.05  # of the near points: fewer and there is no floor to trust (the scan is taken as level)
NEAR_RANGE = 15.0  # m: the floor is fitted to points this close (far floor points are few and noisy)
HEIGHT_POINTS = 20  # floor points nearest to the sensor its height is the median over (at least; else a quarter)
MAX_POOL = 4000  # points the inliers are counted over (evenly strided), bounding the (planes x points) block


@dataclass(frozen=True)
class Levelling:
    """The scan's floor: `rotation` (3, 3) maps sensor-frame vectors into a gravity-aligned frame with the same
    heading (the minimal rotation taking the floor normal to +z); `height` m, the sensor above the floor."""

    rotation: np.ndarray
    height: float
    normal: np.ndarray  # (3,) unit floor normal in the sensor frame, pointing up
    inliers: int  # floor points found (0: no floor, `rotation` is the identity and `height` the fallback)

    @property
    def tilt(self) -> float:
        """rad between the sensor's z axis and gravity."""
        return float(np.arccos(np.clip(self.normal[2], -1.0, 1.0)))

    def level(self, points: np.ndarray) -> np.ndarray:
        """(M, 3) sensor-frame points in the levelled frame (origin at the sensor, z up, floor at -height)."""
        return np.asarray(points, dtype=float) @ self.rotation.T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the minimal rotation taking unit vector a onto unit vector b (Rodrigues' formula)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def level_scan(
    points: np.ndarray, rng: np.random.Generator, max_tilt: float = 0.6, fallback_height: float = 0.0
) -> Levelling:
    """The floor of sensor-frame points (M, 3) m; `max_tilt` rad bounds the sensor's tilt from gravity (0.6 rad
    = 34 deg, above a handheld sensor's 20 deg); without a floor the scan is taken as level at `fallback_height`."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    near = pts[np.hypot(pts[:, 0], pts[:, 1]) < NEAR_RANGE]
    near = near[near[:, 2] < 0.0]  # the floor is below the sensor (a tilted sensor still has it below)
    flat = Levelling(np.eye(3), float(fallback_height), np.array([0.0, 0.0, 1.0]), 0)
    if len(near) < 3:
        return flat
    pool = near[np.linspace(0, len(near) - 1, min(len(near), MAX_POOL)).round().astype(np.int64)]
    triplets = pool[rng.integers(0, len(pool), (RANSAC_PLANES, 3))]
    normals = np.cross(triplets[:, 1] - triplets[:, 0], triplets[:, 2] - triplets[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    normals = normals[ok] / norm[ok, None]
    normals *= np.sign(normals[:, 2:3] + 1e-300)  # up
    offsets = -np.einsum("ij,ij->i", normals, triplets[ok, 0])  # n . p + d = 0; d > 0: the sensor is above
    keep = (normals[:, 2] >= np.cos(max_tilt)) & (offsets > 0.1)
    if not keep.any():
        return flat
    normals, offsets = normals[keep], offsets[keep]
    inliers = np.abs(pool @ normals.T + offsets) < INLIER_DISTANCE  # (pool, planes)
    best = int(np.argmax(inliers.sum(axis=0)))
    if inliers[:, best].sum() < MIN_INLIER_SHARE * len(pool):
        return flat
    # least squares on every near point within the inlier distance of the best plane
    members = near[np.abs(near @ normals[best] + offsets[best]) < INLIER_DISTANCE]
    centre = members.mean(axis=0)
    normal = np.linalg.svd(members - centre, full_matrices=False)[2][-1]
    normal = normal if normal[2] > 0 else -normal
    # The height under the sensor from the floor points nearest to it: on a curved ramp the plane through 15 m of
    # floor passes 0.2-0.3 m off the ground at the sensor's foot (measured on the matrix worlds' ramp).
    along = members @ normal  # signed heights along the normal, negative: below the sensor
    reach = np.linalg.norm(members - np.outer(along, normal), axis=1)
    nearest = np.argsort(reach)[: max(HEIGHT_POINTS, len(members) // 4)]
    height = float(-np.median(along[nearest]))
    return Levelling(rotation_between(normal, np.array([0.0, 0.0, 1.0])), height, normal, len(members))
