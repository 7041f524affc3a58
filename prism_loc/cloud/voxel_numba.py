"""An optional numba kernel for `preprocess.voxel_downsample`: the first point of each voxel in one pass.

numpy finds them with `np.unique(key, return_index=True)` and a sort back to input order, two sorts of the
cloud's keys, after five passes for the keys (2.8 ms CPU for 14,400 points at 0.1 m, ndt3d's and fusion3d's scan
preparation). Here the keys are computed as numpy does, then one pass in input order keeps a point when its key
is not yet in an open-addressing set (KLD's, `mcl.kld_numba`: Fibonacci hashing, linear probing, load <= 1/2):
the same indices, ascending, as integers (tests/test_cloud_preprocess.py), 12x faster. Where the cloud's box has
few cells (at most 4 n + DIRECT_CELLS), a flag per cell replaces the hash set: fusion3d's 12,800-point sweeps at
0.5 m, 0.44 -> 0.14 ms (issue 22). numba is imported when this module is: `preprocess` imports it on first use and
keeps numpy, the reference, without it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.mcl.kld_numba import occupied_bins


@njit(cache=True)
def first_per_voxel(points, leaf_size):
    """(ascending indices of the first point of each voxel, True), as `preprocess.voxel_downsample`'s int64 key
    path computes its cells (floor(p / leaf_size) less the minimum, keys by the extents), or (empty, False) when
    the extent's product reaches 2^62 or a cell is not finite (numpy's path then)."""
    n = points.shape[0]
    cells = np.empty((n, 3))
    lo = np.full(3, np.inf)
    for i in range(n):
        for a in range(3):
            c = np.floor(points[i, a] / leaf_size)
            if not np.isfinite(c):  # numpy's NaN / inf semantics are its own: leave such clouds to it
                return np.zeros(0, dtype=np.int64), False
            cells[i, a] = c
            lo[a] = min(lo[a], c)
    hi = np.full(3, -np.inf)
    for i in range(n):
        for a in range(3):
            cells[i, a] -= lo[a]
            hi[a] = max(hi[a], cells[i, a])
    extent = hi + 1.0
    if not extent[0] * extent[1] * extent[2] < 2.0**62:
        return np.zeros(0, dtype=np.int64), False
    ny, nz = np.int64(extent[1]), np.int64(extent[2])
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        keys[i] = (np.int64(cells[i, 0]) * ny + np.int64(cells[i, 1])) * nz + np.int64(cells[i, 2])
    cells_total = extent[0] * extent[1] * extent[2]
    if cells_total <= 4.0 * n + DIRECT_CELLS:
        return first_of_each_cell(keys, np.int64(cells_total)), True
    return first_of_each_key(keys), True


DIRECT_CELLS = 65536  # a box of at most 4 n + this many cells is marked in a flag per cell instead of hashed


@njit(cache=True)
def first_of_each_cell(keys, cells):
    """`first_of_each_key` for keys in [0, cells): one flag per cell, no hashing (the drive's sweeps at 0.5 m: ~60,000
    cells for 12,800 points, 0.30 -> ~0.03 ms)."""
    seen = np.zeros(cells, dtype=np.bool_)
    out = np.empty(keys.shape[0], dtype=np.int64)
    n = 0
    for i in range(keys.shape[0]):
        if not seen[keys[i]]:
            seen[keys[i]] = True
            out[n] = i
            n += 1
    return out[:n].copy()


@njit(cache=True)
def first_of_each_key(keys):
    """(V,) ascending indices of the first occurrence of each distinct int64 key: where KLD's running count of
    distinct keys (`kld_numba.occupied_bins`, the same hash set) steps up."""
    counts = occupied_bins(keys)
    out = np.empty(counts.shape[0], dtype=np.int64)
    n, previous = 0, 0
    for i in range(counts.shape[0]):
        if counts[i] > previous:
            out[n] = i
            n += 1
            previous = counts[i]
    return out[:n].copy()
