"""An optional numba kernel for `search_tree.TreeSearch._evaluate`: the nodes' bounds summed without the temporary.

numpy gathers a (points x nodes) block of table values (int32 indices, then uint8 values, ~10 MB per chunk) and
sums it; a whole-map search of a 100 x 100 m map spends most of its time there (issue 22: 0.86 s, target 0.3 s).
Fused, each node's sum runs over its points in registers: on this loaded 2-core machine 2.2x less CPU than numpy
on the 30 x 20 m map and 3x on the 100 x 100 m one (0.07 / 0.49 s against 0.15 / 1.48 s, K = 5). Serial: a
search calls it once per tree level and round (45 calls on a 3 m map), mostly on a few thousand nodes, where
`prange` threads cost more than they give (with them the 30 x 20 m search took 3x numpy's CPU at load 24).
The sums are integers, so the result is the numpy path's exactly; the numpy path stays the reference (tests/test_relocalization_bbs.py checks both give the same bounds and candidates).

numba is optional and imported only when this module is: `search_tree` falls back to numpy without it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def node_bounds(table, flat, middle, offset):  # pragma: no cover - compiled
    """(N,) int64: sum over points m of table[flat[middle[n], m] + offset[n]]; `flat` (yaws, points) holds flat
    indices into `table`, row-major, so one node reads its yaw's points contiguously."""
    n_points, n_nodes = flat.shape[1], middle.shape[0]
    out = np.empty(n_nodes, dtype=np.int64)
    for n in range(n_nodes):
        yaw, shift = middle[n], offset[n]
        total = 0
        for m in range(n_points):
            total += table[flat[yaw, m] + shift]
        out[n] = total
    return out
