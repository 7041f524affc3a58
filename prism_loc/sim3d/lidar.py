"""A spinning multi-ring lidar ray cast against the world mesh with open3d's RaycastingScene (Embree).

The head turns counter-clockwise seen from above at `rate_hz`; column c (azimuth 2 pi c / columns from the
sensor's +x) fires at `stamp + c / (columns * rate_hz)`, all rings of it at once, as a Velodyne firing
sequence does to within microseconds. Each column's rays leave the sensor pose at that column's time, so a
sweep taken while driving is motion-distorted, and every point carries its time relative to the stamp (the
first column), the convention of velodyne_pointcloud's float32 `time` field. Points are in the sensor frame
of their own instant, as a driver writes them. A ray with no hit within `max_range` is dropped.

open3d is imported here, only when a scene is built, so nothing else in prism_loc loads it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SpinningLidar:
    rings: int = 16  # laser channels
    fov_deg: tuple[float, float] = (-15.0, 15.0)  # vertical field of view (lowest, highest ring), deg
    columns: int = 900  # firings per revolution (0.4 deg at 900)
    rate_hz: float = 10.0  # revolutions per second
    min_range: float = 0.3  # m
    max_range: float = 60.0  # m
    range_noise_std: float = 0.01  # m, Gaussian along the ray
    # m: coordinates are rounded to multiples of this (2^-9 m ~ 2 mm, Velodyne's range unit; 1/5 of the noise).
    # A power of two leaves the low mantissa bits zero, which halves the zstd-compressed log.
    resolution: float = 2.0**-9

    @property
    def scan_time(self) -> float:
        return 1.0 / self.rate_hz

    def column_offsets(self) -> np.ndarray:
        """(C,) s after the stamp at which each column fires."""
        return np.arange(self.columns) / (self.columns * self.rate_hz)

    def directions(self) -> np.ndarray:
        """(C, R, 3) unit rays in the sensor frame, column-major (the order the points are written in)."""
        azimuth = 2.0 * np.pi * np.arange(self.columns) / self.columns
        elevation = np.deg2rad(np.linspace(self.fov_deg[0], self.fov_deg[1], self.rings))
        ca, sa = np.cos(azimuth)[:, None], np.sin(azimuth)[:, None]
        ce, se = np.cos(elevation)[None, :], np.sin(elevation)[None, :]
        return np.stack([ca * ce, sa * ce, np.broadcast_to(se, (self.columns, self.rings))], axis=-1)


def raycasting_scene(vertices: np.ndarray, faces: np.ndarray) -> Any:
    """An open3d RaycastingScene of one triangle mesh (vertices (V, 3) m, faces (F, 3))."""
    import open3d as o3d  # lazy: only the 3D simulator needs it

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    return scene


def cast(scene: Any, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(N,) float64 m to the first hit of each ray (inf: none); origins, directions (N, 3) in the mesh frame."""
    import open3d as o3d

    rays = np.ascontiguousarray(np.concatenate([origins, directions], axis=-1), dtype=np.float32)
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)


def sweep(
    scene: Any,
    lidar: SpinningLidar,
    sensor_pose: Any,
    stamp: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One revolution from `stamp` (s): points (M, 3) float32 in the sensor frame of their column's time and
    times (M,) float64 s after the stamp. `sensor_pose(t) -> (position (C, 3), rotation (C, 3, 3))` in the
    mesh frame. All C x R rays go to Embree in one call; the noise is drawn for every ray, hit or not, so
    the random stream does not depend on what was hit."""
    offsets = lidar.column_offsets()
    position, rotation = sensor_pose(stamp + offsets)
    local = lidar.directions()  # (C, R, 3)
    world = np.einsum("cij,crj->cri", rotation, local)
    origins = np.broadcast_to(position[:, None, :], world.shape)
    distance = cast(scene, origins.reshape(-1, 3), world.reshape(-1, 3))
    noisy = distance + lidar.range_noise_std * rng.standard_normal(distance.shape)
    keep = (distance <= lidar.max_range) & (noisy >= lidar.min_range)
    points = local.reshape(-1, 3)[keep] * noisy[keep, None]
    if lidar.resolution > 0.0:
        points = np.round(points / lidar.resolution) * lidar.resolution
    times = np.repeat(offsets, lidar.rings)[keep]
    return points.astype(np.float32), times
