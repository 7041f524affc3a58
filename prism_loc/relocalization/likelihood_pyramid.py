"""The score grid of the search and its stack of max-pooled grids, precomputed once per map.

The score of a pose is the sum over scan points of a Gaussian likelihood field (Thrun et al. sec. 6.4):
exp(-d^2 / (2 std^2)) with d the distance from the point's cell to the nearest occupied cell. It is
stored as uint16 (full scale `SCORE_MAX`) so that sums are exact integers: branch and bound then compares
bounds and scores without rounding, and a brute force search over the same grid agrees to the last bit.

Level h of the stack holds, at cell (r, c), the maximum of the score over the 2^h x 2^h block of cells
[r, r + 2^h) x [c, c + 2^h) (Hess et al. 2016, sec. V-C, eq. 12-14). All levels share one padded frame:
`pad` >= 2^depth empty cells on every side. When the pad also exceeds the scan's range, no point of a
pose on the map can fall off the frame and lookups need no clipping (the fast path); otherwise points
are clipped onto the outermost cells, which are zero on every level (the block of index 0 lies entirely
before the map, the one of the last index entirely after it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid

SCORE_MAX = 65535  # uint16 full scale: a point on an occupied cell scores this


def likelihood_field(grid: OccupancyGrid, std: float) -> np.ndarray:
    """(H, W) uint16 Gaussian likelihood field of the occupied cells, std in m."""
    occupied = grid.occupied
    if not occupied.any():
        raise UserError(f"map ({grid.width} x {grid.height} cells): no occupied cell, nothing to match a scan against")
    distance = distance_transform_edt(~occupied) * grid.resolution  # m to the nearest occupied cell centre
    field = np.exp(-0.5 * (distance / std) ** 2)
    return np.rint(field * SCORE_MAX).astype(np.uint16)


def _max_pool_step(level: np.ndarray, shift: int) -> np.ndarray:
    """Block maximum doubling: blocks of 2s from blocks of s = `shift`, zero beyond the array."""
    rows = level.copy()
    np.maximum(level[:-shift, :], level[shift:, :], out=rows[:-shift, :])
    out = rows.copy()
    np.maximum(rows[:, :-shift], rows[:, shift:], out=out[:, :-shift])
    return out


def max_pooled_stack(values: np.ndarray, depth: int, pad: int) -> tuple[np.ndarray, ...]:
    """Levels 0..depth of block maxima of `values` (H, W) in a frame of `pad` >= 2^depth cells on each side."""
    height, width = values.shape
    level = np.zeros((height + 2 * pad, width + 2 * pad), dtype=values.dtype)
    level[pad : pad + height, pad : pad + width] = values
    levels = [level]
    for h in range(1, depth + 1):
        levels.append(_max_pool_step(levels[-1], 2 ** (h - 1)))
    return tuple(levels)


@dataclass(frozen=True)
class LikelihoodPyramid:
    """Score and valid-pose grids at every branch-and-bound depth, in one padded frame."""

    scores: tuple[np.ndarray, ...]  # depth + 1 arrays (Hp, Wp) uint16: block max of the likelihood field
    valid: tuple[np.ndarray, ...]  # depth + 1 arrays (Hp, Wp) bool: the block holds a cell a pose may occupy
    pad: int  # cells before the map in the padded frame
    resolution: float  # m / cell
    map_shape: tuple[int, int]  # (H, W) of the map

    @property
    def depth(self) -> int:
        return len(self.scores) - 1

    @property
    def padded_shape(self) -> tuple[int, int]:
        return self.scores[0].shape

    @classmethod
    def build(
        cls, grid: OccupancyGrid, depth: int, std: float, require_free: bool, reach: float = 0.0
    ) -> LikelihoodPyramid:
        """`reach` (m): scan range the frame should cover without clipping (it costs memory, 2 bytes/cell/level)."""
        field = likelihood_field(grid, std)
        allowed = grid.free if require_free else np.ones(grid.data.shape, dtype=bool)
        if not allowed.any():
            raise UserError(f"map ({grid.width} x {grid.height} cells): no free cell for the robot to stand in")
        pad = max(2**depth, math.ceil(reach / grid.resolution) + 2)
        scores = max_pooled_stack(field, depth, pad)
        valid = max_pooled_stack(allowed, depth, pad)
        return cls(scores, valid, pad, float(grid.resolution), (grid.height, grid.width))

    def lookup_flat(self, level: int, flat: np.ndarray) -> np.ndarray:
        """Scores at flat padded-frame indices known to be inside the frame (the fast path)."""
        return self.scores[level].ravel()[flat]

    def lookup(self, level: int, rows: np.ndarray, cols: np.ndarray, table: str = "scores") -> np.ndarray:
        """Values at padded-frame (rows, cols), clipped onto the zero border when they fall off."""
        height, width = self.padded_shape
        rows = np.clip(rows, 0, height - 1)
        cols = np.clip(cols, 0, width - 1)
        array = self.scores[level] if table == "scores" else self.valid[level]
        return array.ravel()[rows * width + cols]
