"""The prior map: points sampled from the world's surfaces, as a survey (a mapping run or a TLS scan) gives.

Samples are drawn uniformly over the surface area (trimesh.sample.sample_surface, seeded), with Gaussian
noise, then voxel-downsampled so the density is even (~1 point per `voxel` m cube) as survey maps are
shipped. What is buried (box and trunk bases below the ground, box floors) is left out: no survey sees it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import trimesh

from prism_loc.cloud.preprocess import voxel_downsample
from prism_loc.sim3d.world import GROUND, Ground

SAMPLES_PER_CELL = 4.0  # samples per voxel face area before downsampling: most voxels on a surface get one
NOISE_STD = 0.015  # m
BURIED = 0.05  # m below the ground: buried


def survey_map(
    mesh: trimesh.Trimesh, rng: np.random.Generator, voxel: float = 0.1, ground: Ground = GROUND
) -> np.ndarray:
    """(M, 3) float32 map points in the mesh frame."""
    import trimesh

    count = int(mesh.area * SAMPLES_PER_CELL / voxel**2)
    points, _ = trimesh.sample.sample_surface(mesh, count, seed=rng)
    points = points + NOISE_STD * rng.standard_normal(points.shape)
    points = points[points[:, 2] >= ground.height(points[:, 0], points[:, 1]) - BURIED]
    return points[voxel_downsample(points, voxel)].astype(np.float32)
