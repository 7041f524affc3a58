"""Augmented MCL's recovery (Thrun et al. table 8.3): averages of the measurement likelihood decide how many
random particles a resampling injects, and a `RandomPoseSampler` draws them.

nav2_amcl keeps w_slow / w_fast in pf.c (pf_update_sensor, pf_update_resample) and draws the random poses with
amcl_node's uniformPoseGenerator; `resample.kld_resample` takes the fraction and the sampler.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid


class RandomPoseSampler(Protocol):
    """Draws `count` planar poses (count, 3) x, y, yaw in the map frame (m, m, rad) from `rng` alone.

    Used for augmented MCL's injected particles and for uniform global localization; where the poses may lie
    (free cells of a grid, the footprint of a point-cloud map) is the sampler's business.
    """

    def __call__(self, count: int, rng: np.random.Generator) -> np.ndarray: ...


@dataclass
class AugmentedRecovery:
    """Short- and long-term averages of the measurement likelihood; their ratio says how many random particles
    to inject (Thrun et al. table 8.3; nav2 pf.c, pf_update_sensor and pf_update_resample)."""

    w_slow: float = 0.0
    w_fast: float = 0.0

    def update(self, w_avg: float, alpha_slow: float, alpha_fast: float) -> None:
        # nav2 starts both averages at the first value instead of at zero.
        if not np.isfinite(w_avg) or w_avg <= 0.0:
            return  # nav2 leaves them alone when the total weight is zero
        self.w_slow = w_avg if self.w_slow == 0.0 else self.w_slow + alpha_slow * (w_avg - self.w_slow)
        self.w_fast = w_avg if self.w_fast == 0.0 else self.w_fast + alpha_fast * (w_avg - self.w_fast)

    def random_fraction(self) -> float:
        """max(0, 1 - w_fast / w_slow); 0 before any update."""
        if self.w_slow <= 0.0:
            return 0.0
        return max(0.0, 1.0 - self.w_fast / self.w_slow)

    def reset(self) -> None:
        """After injecting: "Reset averages, to avoid spiraling off into complete randomness" (nav2)."""
        self.w_slow = self.w_fast = 0.0


class FreeSpaceSampler:
    """A `RandomPoseSampler`: poses uniform over the free cells of a grid, yaw uniform (nav2's
    uniformPoseGenerator, NEW_UNIFORM_SAMPLING)."""

    def __init__(self, grid: OccupancyGrid, downsample: bool = False) -> None:
        self.grid = grid
        free = grid.free.copy()
        if downsample:  # nav2 createFreeSpaceVector with freespace_downsampling: every other cell in x and y
            free[1::2, :] = False
            free[:, 1::2] = False
        self.cells = np.argwhere(free)  # (F, 2) row, col

    def __call__(self, count: int, rng: np.random.Generator) -> np.ndarray:
        if len(self.cells) == 0:
            raise UserError("map: has no free cells to draw random particles from (recovery / global localization)")
        pick = self.cells[rng.integers(0, len(self.cells), count)]
        # Uniform within each cell (nav2 takes the cell centre), then into the map frame.
        rc = pick + rng.random((count, 2)) - 0.5
        xy = self.grid.cell_to_world(rc)
        yaw = rng.uniform(-np.pi, np.pi, count)
        return np.column_stack([xy, yaw])
