"""Scan-to-map NDT registration for lidar3d: coarse then fine, judged, its covariance scaled.

`NdtPyramid.register(points, predicted)` runs `prism_loc.ndt.registration.register` on the coarse map (when
`ndt_coarse_resolution` > 0) from the prediction, then on the fine map from the coarse result, and returns:
- the fine registration's transform (map <- base_link) and its pose covariance (x y z roll pitch yaw, ROS order),
  the Laplace covariance of `registration.pose_covariance` scaled by N / `ndt_independent_points`: that one takes
  the N points as independent and shrinks as 1 / N, which neighbouring points of one scan (and the map's own
  errors) are not;
- the score per point over the best a point can score in one voxel (-d1, Magnusson 2009 eq. 6.8): 0 with no
  voxel, about 1 at the voxels' means, above 1 when a point scores in several of its 7 neighbours;
- `refusal`, why the pose is not taken ("" when it is): the fine stage did not converge, or scored below
  `ndt_min_score`. A coarse stage that did not converge only hands a poorer start to the fine one. A scan none of
  whose points falls in a voxel at the prediction is refused before any Newton step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.lidar3d.params import Lidar3dParams
from prism_loc.ndt import NdtVoxelMap, gauss_constants
from prism_loc.ndt.registration import NdtRegistrationParams, Registration, register
from prism_loc.ndt.score import point_values

MIN_SCAN_POINTS = 30  # fewer points after preprocessing: no registration (six unknowns, a meaningless Hessian)


@dataclass(frozen=True)
class Match:
    """One scan registered against the map, or refused."""

    registration: Registration  # the fine stage's
    transform: np.ndarray  # (4, 4) map <- base_link
    covariance: np.ndarray  # (6, 6) x y z roll pitch yaw, m^2 and rad^2
    score_per_point: float  # score / N / (-d1) of the fine stage
    iterations: int  # Newton steps over both stages
    refusal: str = ""


class NdtPyramid:
    """The map's fine and (optionally) coarse NDT voxels, built once per resolution."""

    def __init__(self, map_points: np.ndarray, params: Lidar3dParams) -> None:
        self.map_points = np.asarray(map_points, dtype=np.float64).reshape(-1, 3)
        self._maps: dict[float, NdtVoxelMap] = {}
        self.configure(params)

    def configure(self, params: Lidar3dParams) -> None:
        """Settings for the next registration; a voxel map is built only for a resolution not seen before."""
        self.params = params
        self.fine = self._map(params.ndt_resolution)
        self.coarse = self._map(params.ndt_coarse_resolution) if params.ndt_coarse_resolution > 0 else None
        self.settings = NdtRegistrationParams(
            max_iterations=params.ndt_max_iterations,
            neighbours=params.ndt_neighbours,
            transformation_epsilon=params.ndt_transformation_epsilon,
        )
        self.d1, self.d2 = gauss_constants(self.fine.resolution, self.settings.outlier_ratio)

    def _map(self, resolution: float) -> NdtVoxelMap:
        if resolution not in self._maps:
            self._maps[resolution] = NdtVoxelMap.build(self.map_points, resolution)
        return self._maps[resolution]

    def register(self, points: np.ndarray, predicted: np.ndarray) -> Match | str:
        """Align base_link points (K, 3) from the predicted map <- base_link (4, 4); the refusal alone (a str) when
        no point falls in a voxel of the widest map there (off the map: the score and its Hessian are zero)."""
        widest = self.fine if self.coarse is None else self.coarse
        if not np.any(widest.lookup(points @ predicted[:3, :3].T + predicted[:3, 3])[:, 0] >= 0):
            return f"no scan point in a map voxel at the predicted pose {np.round(predicted[:3, 3], 2).tolist()}"
        start, iterations = predicted, 0
        if self.coarse is not None:
            coarse = register(self.coarse, points, predicted, self.settings)
            start, iterations = coarse.transform, coarse.iterations
        reg = register(self.fine, points, start, self.settings)
        per_point = float(reg.score) / max(len(points), 1) / (-self.d1)
        covariance = reg.covariance * (len(points) / self.params.ndt_independent_points)
        refusal = ""
        if not reg.converged:
            refusal = f"did not converge in {reg.iterations} iterations (ndt_max_iterations)"
        elif per_point < self.params.ndt_min_score:
            refusal = f"score per point {per_point:.3f} below ndt_min_score {self.params.ndt_min_score:g}"
        return Match(reg, reg.transform, covariance, per_point, iterations + reg.iterations, refusal)

    def point_values(self, transform: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K,) in [0, 1]: each point's term of the fine score in its own voxel over the best, for drawing."""
        return point_values(self.fine, points @ transform[:3, :3].T + transform[:3, 3], self.d2)
