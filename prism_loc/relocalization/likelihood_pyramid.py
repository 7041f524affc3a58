"""The score grid of the search and its block-maximum tables, built once per map (and cached per block size).

The score of a pose is the sum over scan points of a Gaussian likelihood field (Thrun et al. sec. 6.4):
exp(-d^2 / (2 std^2)) with d the distance from the point's cell to the nearest occupied cell. It is
stored as uint8 (full scale `SCORE_MAX`) so that sums are exact integers: branch and bound then compares
bounds and scores without rounding, and a brute force search over the same grid agrees to the last bit.
(uint8 rather than uint16: the tables are gathered at random, and half the bytes is 1.5x faster.)

The table of block size S holds, at cell (r, c), the maximum of the score over the S x S block of cells
[r, r + S) x [c, c + S): Hess et al. 2016 (sec. V-C, eq. 12-14) precompute these for S = 2^h; the search
also needs S = 2^h + 2 r to bound a node that spans several yaws (see bbs.py). All tables share one padded
frame of `pad` >= every S empty cells on each side. When the pad also exceeds the scan's range, no point of
a pose on the map can fall off the frame and lookups need no clipping (the fast path); otherwise points
are clipped onto the outermost cells, which are zero in every table (the block of index 0 lies entirely
before the map, the one of the last index entirely after it).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid

SCORE_MAX = 255  # uint8 full scale: a point on an occupied cell scores this


def likelihood_field(grid: OccupancyGrid, std: float) -> np.ndarray:
    """(H, W) uint8 Gaussian likelihood field of the occupied cells, std in m."""
    occupied = grid.occupied
    if not occupied.any():
        raise UserError(f"map ({grid.width} x {grid.height} cells): no occupied cell, nothing to match a scan against")
    distance = distance_transform_edt(~occupied) * grid.resolution  # m to the nearest occupied cell centre
    field = np.exp(-0.5 * (distance / std) ** 2)
    return np.rint(field * SCORE_MAX).astype(np.uint8)


def _shift_max(values: np.ndarray, shift: int, axis: int) -> np.ndarray:
    """out[i] = max(values[i], values[i + shift]) along `axis`, zero beyond the array."""
    if shift == 0:
        return values
    out = values.copy()
    head = [slice(None)] * values.ndim
    tail = [slice(None)] * values.ndim
    head[axis], tail[axis] = slice(None, -shift), slice(shift, None)
    np.maximum(values[tuple(head)], values[tuple(tail)], out=out[tuple(head)])
    return out


def _power_block_max(values: np.ndarray, k: int) -> np.ndarray:
    """Block maximum over 2^k x 2^k blocks by doubling (Hess et al. 2016, sec. V-C)."""
    for h in range(k):
        values = _shift_max(_shift_max(values, 2**h, 0), 2**h, 1)
    return values


def _widen(power: np.ndarray, k: int, size: int) -> np.ndarray:
    """Blocks of `size` in [2^k, 2^(k+1)) from blocks of 2^k: two overlapping blocks cover it (a sparse table)."""
    return _shift_max(_shift_max(power, size - 2**k, 0), size - 2**k, 1)


def block_max(values: np.ndarray, size: int) -> np.ndarray:
    """out[r, c] = max(values[r : r + size, c : c + size]), zero beyond the array."""
    k = int(math.floor(math.log2(size)))
    return _widen(_power_block_max(values, k), k, size)


class LikelihoodPyramid:
    """Score and valid-pose block maxima in one padded frame; tables are made on first use and kept."""

    def __init__(self, grid: OccupancyGrid, std: float, require_free: bool, pad: int) -> None:
        field = likelihood_field(grid, std)
        allowed = grid.free if require_free else np.ones(grid.data.shape, dtype=bool)
        if not allowed.any():
            raise UserError(f"map ({grid.width} x {grid.height} cells): no free cell for the robot to stand in")
        self.pad = int(pad)  # cells before (and after) the map in the padded frame
        self.resolution = float(grid.resolution)  # m / cell
        self.map_shape = (grid.height, grid.width)
        self._field = np.pad(field, self.pad)
        self._allowed = np.pad(allowed, self.pad)
        self._scores: dict[int, np.ndarray] = {1: self._field}
        self._valid: dict[int, np.ndarray] = {1: self._allowed}

    @classmethod
    def build(
        cls, grid: OccupancyGrid, depth: int, std: float, require_free: bool, reach: float = 0.0
    ) -> LikelihoodPyramid:
        """A frame wide enough for blocks of 2^(depth + 1) cells and, unclipped, for scans of `reach` (m)."""
        return cls(grid, std, require_free, pad=2 ** (depth + 1) + math.ceil(reach / grid.resolution) + 2)

    @property
    def padded_shape(self) -> tuple[int, int]:
        return self._field.shape

    def scores(self, size: int) -> np.ndarray:
        """(Hp, Wp) uint8 block maximum of the likelihood field over size x size blocks."""
        if size > self.pad:
            raise ValueError(f"block of {size} cells exceeds the frame's pad of {self.pad}")
        if size not in self._scores:
            k = int(math.floor(math.log2(size)))
            self._scores[size] = _widen(self._power(self._scores, self._field, k), k, size)
        return self._scores[size]

    def valid(self, size: int) -> np.ndarray:
        """(Hp, Wp) bool: the size x size block holds a cell a pose may occupy."""
        if size not in self._valid:
            k = int(math.floor(math.log2(size)))
            self._valid[size] = _widen(self._power(self._valid, self._allowed, k), k, size)
        return self._valid[size]

    @staticmethod
    def _power(cache: dict[int, np.ndarray], base: np.ndarray, k: int) -> np.ndarray:
        """The 2^k table, doubled up from the largest power of two already in `cache`."""
        have = max(h for h in range(k + 1) if 2**h in cache)
        table = cache[2**have]
        for h in range(have, k):
            table = cache[2 ** (h + 1)] = _shift_max(_shift_max(table, 2**h, 0), 2**h, 1)
        return table

    def lookup(self, table: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Values of `table` at padded-frame (rows, cols), clipped onto the zero border when they fall off."""
        height, width = table.shape
        rows = np.clip(rows, 0, height - 1)
        cols = np.clip(cols, 0, width - 1)
        return table.ravel()[rows * width + cols]
