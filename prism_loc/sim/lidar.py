"""A spinning 2D lidar: per-beam timing, range noise, short outliers, dropouts, REP-117 values.

Each beam is cast from the laser pose at the beam's own time (the robot moves during a 0.1 s
rotation: 5 cm at full speed, the skew real scans carry). Range errors follow the beam model of
Thrun et al. sec. 6.3.1: gaussian noise around the true range (p_hit), a few short readings from
things not in the map (p_short, here uniform between range_min and the true range), misses beyond
range_max reported as +inf as REP-117 asks (p_max), plus a few NaN returns (no echo at all). Some drivers ignore
REP-117 and write every invalid return as 0.0, below range_min (the Neato's in ../shared/data/olin-ac109-neato, a
quarter to half of its beams): `invalid_as_zero`.
The surfaces the beams hit run through the middle of the map's occupied cells (raycast.py says why).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.sim.raycast import cast_rays, surfaces_through_cell_centres


@dataclass(frozen=True)
class LidarModel:
    beams: int = 720
    scan_time: float = 0.1  # s, one rotation (10 Hz)
    range_min: float = 0.12  # m
    range_max: float = 12.0  # m
    range_noise_std: float = 0.01  # m
    short_rate: float = 0.02  # fraction of beams with a random short reading
    nan_rate: float = 0.002  # fraction of beams with no echo (NaN)
    invalid_as_zero: bool = False  # write NaN and +inf returns as 0.0, as the Neato's driver does

    @property
    def angle_min(self) -> float:
        return -np.pi

    @property
    def angle_increment(self) -> float:
        return 2.0 * np.pi / self.beams  # 720 beams over 360 deg: the last beam is one step short of +pi

    @property
    def angle_max(self) -> float:
        return self.angle_min + (self.beams - 1) * self.angle_increment

    @property
    def time_increment(self) -> float:
        return self.scan_time / self.beams  # s between beams

    def beam_angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(self.beams)

    def beam_offsets(self) -> np.ndarray:
        """(B,) s from the scan stamp (first beam) to each beam."""
        return self.time_increment * np.arange(self.beams)


def true_ranges(grid: OccupancyGrid, laser_poses: np.ndarray, model: LidarModel) -> np.ndarray:
    """(S, B) exact ranges (m, inf for no hit within range_max) from laser poses (S, B, 3), one per beam, to the
    surfaces the map `grid` stands for (through the middle of its occupied cells)."""
    shape = laser_poses.shape[:-1]
    angles = laser_poses[..., 2] + model.beam_angles()
    ranges = cast_rays(
        surfaces_through_cell_centres(grid), laser_poses[..., :2].reshape(-1, 2), angles.reshape(-1), model.range_max
    )
    return ranges.reshape(shape)


def noisy_ranges(exact: np.ndarray, model: LidarModel, rng: np.random.Generator) -> np.ndarray:
    """(S, B) float32 ranges as a driver publishes them, from exact ranges (S, B)."""
    noise = rng.standard_normal(exact.shape) * model.range_noise_std
    short_pick = rng.random(exact.shape) < model.short_rate
    short_fraction = rng.random(exact.shape)
    nan_pick = rng.random(exact.shape) < model.nan_rate
    ranges = exact + noise  # inf stays inf
    reach = np.minimum(exact, model.range_max)
    short = model.range_min + short_fraction * (reach - model.range_min)
    ranges = np.where(short_pick, short, ranges)
    ranges = np.where(ranges >= model.range_max, np.inf, ranges)
    ranges = np.where(nan_pick, np.nan, ranges)
    if model.invalid_as_zero:
        ranges = np.where(np.isfinite(ranges), ranges, 0.0)
    return ranges.astype(np.float32)
