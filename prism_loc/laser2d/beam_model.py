"""nav2's `beam` sensor model: ray cast each beam on the grid and compare ranges (Thrun et al. table 6.1).

Per beam with observed range z and expected range z* (nav2_amcl/src/sensors/laser/beam_model.cpp):

    pz = z_hit exp(-(z - z*)^2 / (2 sigma^2))            good but noisy hit
       + z_short lambda exp(-lambda z)      if z < z*   unexpected obstacle
       + z_max                              if z == range_max
       + z_rand / range_max                 if z < range_max
    p = 1 + sum_beams pz^3                                nav2's ad-hoc combination

Ray casting follows nav2's map_calc_range: a ray stops at the first cell that is not free (occupied or unknown)
or leaves the map, else at range_max. Instead of a Bresenham walk per ray we sphere-trace all N x B rays at once
on the distance (in cells) from each cell centre to the nearest non-free cell centre: a ray may safely advance
by that distance minus one cell diagonal, and by half a cell when close to a wall. The expected range is accurate
to about half a cell.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from prism_loc.laser2d.scan import GridIndexer, ScanBeams
from prism_loc.maps.occupancy import OccupancyGrid

MIN_STEP_CELLS = 0.5  # cells; the march step next to walls
SAFETY_CELLS = float(np.sqrt(2.0))  # cells; a point lies within half a diagonal of its cell centre, so does a wall


class RayCaster:
    """Expected ranges of many rays on one grid."""

    def __init__(self, grid: OccupancyGrid) -> None:
        self.indexer = GridIndexer(grid)
        self.resolution = grid.resolution
        free = self.indexer.pad(grid.free, False).reshape(self.indexer.padded_shape)
        self._clearance = ndimage.distance_transform_edt(free).astype(np.float32).ravel()  # cells; 0 at non-free

    def cast(self, laser_poses: np.ndarray, bearings: np.ndarray, range_max: float) -> np.ndarray:
        """(N, B) float64 ranges (m) from laser poses (N, 3) along `bearings` (B,) in the laser frame."""
        x, y, c, s = self.indexer.cell_poses(laser_poses)
        cb, sb = np.cos(bearings).astype(np.float32), np.sin(bearings).astype(np.float32)
        dx = (c[:, None] * cb - s[:, None] * sb).ravel()
        dy = (s[:, None] * cb + c[:, None] * sb).ravel()
        x0 = np.repeat(x, len(bearings))
        y0 = np.repeat(y, len(bearings))
        t_max = np.float32(range_max / self.resolution)
        t = np.zeros(len(x0), dtype=np.float32)
        active = np.arange(len(x0))
        h, w = self.indexer.padded_shape
        while len(active):
            ta = t[active]
            col = np.clip(x0[active] + ta * dx[active], 0, w - 1).astype(np.int64)
            row = np.clip(y0[active] + ta * dy[active], 0, h - 1).astype(np.int64)
            clearance = self._clearance[row * w + col]
            hit = clearance == 0.0
            ta = ta + np.maximum(clearance - SAFETY_CELLS, MIN_STEP_CELLS)
            t[active] = np.where(hit, t[active], np.minimum(ta, t_max))
            active = active[~hit & (ta < t_max)]
        return np.minimum(t.astype(np.float64) * self.resolution, range_max).reshape(len(laser_poses), len(bearings))


class BeamModel:
    """Thrun's four-part beam mixture, combined as nav2 does (p = 1 + sum pz^3)."""

    def __init__(
        self,
        grid: OccupancyGrid,
        z_hit: float,
        z_short: float,
        z_max: float,
        z_rand: float,
        sigma_hit: float,
        lambda_short: float,
    ) -> None:
        self.caster = RayCaster(grid)
        self.z_hit, self.z_short, self.z_max, self.z_rand = z_hit, z_short, z_max, z_rand
        self.sigma_hit, self.lambda_short = sigma_hit, lambda_short

    def log_likelihood(self, laser_poses: np.ndarray, beams: ScanBeams, converged: bool = False) -> np.ndarray:
        if len(beams.ranges) == 0:
            return np.zeros(len(laser_poses))
        expected = self.caster.cast(laser_poses, beams.bearings, beams.range_max)
        z = beams.ranges[None, :]
        err = z - expected
        pz = self.z_hit * np.exp(-(err**2) / (2.0 * self.sigma_hit**2))
        pz += np.where(err < 0.0, self.z_short * self.lambda_short * np.exp(-self.lambda_short * z), 0.0)
        at_max = beams.ranges >= beams.range_max
        pz += np.where(at_max, self.z_max, self.z_rand / beams.range_max)[None, :]
        return np.log1p((pz**3).sum(axis=1))
