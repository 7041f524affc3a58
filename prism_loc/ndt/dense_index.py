"""A dense grid of voxel numbers over the map's bounding box: a point's voxel in one multiply-add and one load.

The batched score looks up every (particle, point) pair, 10^6 lookups an ndt3d update. `VoxelHash` answers one in
a multiply, a shift and a probe loop whose exits depend on the data; a dense grid of int32 voxel numbers over the
map's voxels (plus a margin) answers it with a clamp, a truncation and one load, steps LLVM vectorises across
particles (`batch_numba.lane_scores`). A room of 20 x 15 x 3 m at 1 m is 3,192 cells (13 kB); a map whose box
exceeds `MAX_CELLS` keeps the hash (`NdtVoxelMap.dense_index` is None).

Cells hold the voxel's row (0..V-1) or V (no voxel). Queries are clamped to the box's outer cells before the
lookup: the margin of `MARGIN` empty cells on every side is wider than the 7-voxel lookup reaches, so a clamped
point and its face neighbours land on empty cells, as the unclamped ones would (a point beyond the margin is
more than a voxel from every map voxel).
"""

from __future__ import annotations

import numpy as np

MAX_CELLS = 1 << 23  # 32 MB of int32; larger boxes use the hash (a 200 x 200 x 40 m map at 1 m is 1.6 M cells)
MARGIN = 3  # empty cells around the map's voxels: a clamped query (layer 1) and its +-1 neighbours stay empty


class DenseIndex:
    """Voxel numbers of a map's voxels on a dense grid. Indices are in the keys' offset units (voxel index +
    KEY_FIELD_OFFSET), the batch kernel's coordinates; cell (i, j, k) of the grid is index origin + (i, j, k)."""

    def __init__(self, indices: np.ndarray, offset: int) -> None:
        """indices: (V, 3) int64 voxel indices of the map's voxels (V >= 1); offset: KEY_FIELD_OFFSET."""
        shifted = np.asarray(indices, dtype=np.int64) + offset
        self.origin = shifted.min(axis=0) - MARGIN  # (3,) int64
        self.shape = tuple(int(s) for s in shifted.max(axis=0) - self.origin + 1 + MARGIN)
        self.cells = np.full(int(np.prod(self.shape)), len(shifted), dtype=np.int32)
        self.cells[self.linear(shifted - self.origin)] = np.arange(len(shifted), dtype=np.int32)
        self.missing = len(shifted)
        # the clamp range of a query's offset coordinates: the outermost margin cells but one
        self.low = (self.origin + 1).astype(np.float64)
        self.high = (self.origin + np.array(self.shape) - 2).astype(np.float64)

    @classmethod
    def build(cls, indices: np.ndarray, offset: int) -> DenseIndex | None:
        """The index of (V, 3) voxel indices, or None when the map is empty or its box exceeds MAX_CELLS."""
        if len(indices) == 0:
            return None
        extent = np.ptp(indices, axis=0) + 1 + 2 * MARGIN
        if np.prod(extent.astype(float)) > MAX_CELLS:
            return None
        return cls(indices, offset)

    def linear(self, cell: np.ndarray) -> np.ndarray:
        """Flat positions (...,) of (..., 3) grid cells."""
        return (cell[..., 0] * self.shape[1] + cell[..., 1]) * self.shape[2] + cell[..., 2]

    def deltas(self, offsets: np.ndarray) -> np.ndarray:
        """(K,) int32 flat position differences of (K, 3) neighbour offsets."""
        return self.linear(np.asarray(offsets, dtype=np.int64)).astype(np.int32)

    def lookup(self, units: np.ndarray) -> np.ndarray:
        """Voxel numbers (...,) of (..., 3) finite offset coordinates (the kernel's clamp and truncation, numpy)."""
        clamped = np.minimum(np.maximum(units, self.low), self.high)
        return self.cells[self.linear(clamped.astype(np.int64) - self.origin)]
