"""NDT-MCL's sensor model: the NDT score of the scan at each particle, the particle standing on the map's ground.

Saarinen et al. IROS 2013 weight each particle by the NDT score of the scan at its pose. Particles are planar
(x, y, yaw); z, roll and pitch come from the ground grid under each one (ground.py), so the 3D scan is scored at a
full 6-DoF pose without sampling the three extra dimensions. The score is Magnusson 2009 eq. 6.10 (`score_planar`,
the numba kernel when installed), one voxel per point; tempered, log w += temperature * score
(params.likelihood_temperature says why).
"""

from __future__ import annotations

import numpy as np

from prism_loc.ndt import NdtVoxelMap, gauss_constants, pose_matrix, score_planar
from prism_loc.ndt.score import point_values
from prism_loc.ndt3d.ground import GroundGrid


class NdtSensorModel:
    """`log_likelihood(particles, points) -> (P,)` over an NDT map, with the ground grid giving z, roll, pitch."""

    def __init__(
        self, ndt_map: NdtVoxelMap, ground: GroundGrid, outlier_ratio: float, temperature: float, base_height: float
    ) -> None:
        self.ndt_map, self.ground = ndt_map, ground
        self.outlier_ratio, self.temperature, self.base_height = outlier_ratio, temperature, base_height
        self.d1, self.d2 = gauss_constants(ndt_map.resolution, outlier_ratio)

    def z_roll_pitch(self, particles: np.ndarray) -> np.ndarray:
        """(P, 3) z (m, the base frame's origin), roll, pitch (rad) of particles (P, 3) standing on the ground."""
        z, roll, pitch = self.ground.ground_at(particles[:, :2], particles[:, 2])
        return np.column_stack([z + self.base_height, roll, pitch])

    def scores(self, particles: np.ndarray, points: np.ndarray, zrp: np.ndarray) -> np.ndarray:
        """(P,) NDT scores, eq. 6.10, of base-frame points (M, 3) at the particles, in [0, -d1 M]."""
        return score_planar(self.ndt_map, points, particles, zrp, outlier_ratio=self.outlier_ratio)

    def log_likelihood(self, scores: np.ndarray) -> np.ndarray:
        """(P,) tempered log-likelihoods of the scores."""
        return self.temperature * scores

    def point_values(self, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(M,) how well each base-frame point scores at the 6-DoF pose (x y z roll pitch yaw): its term of eq. 6.10
        divided by the best possible (-d1), so 1 at a voxel's mean and 0 outside every voxel."""
        m = pose_matrix(np.asarray(pose, dtype=float))
        return point_values(self.ndt_map, points @ m[:3, :3].T + m[:3, 3], self.d2)
