"""An optional numba kernel for `ground.GroundGrid.height_at`: the ground's z under many points in one pass
(and the cells, which `ground_at` then takes the attitude from).

ndt3d's ground crop asks for the ground under every downsampled point of each cloud (~7,000 a 16-ring sweep), and
global localization under the whole map's; numpy's `height_at` takes ~12 passes over them (the floor, two clips,
the cell centres, two gathers, the slope's dot product): 0.3-0.45 ms for 7,000 points on the project's machine.
Here each point is done in registers with numpy's arithmetic, operation for operation: the same doubles
(tests/test_ndt3d_ground.py). The dot product is `einsum`'s: one rounding of the two products' sum, a zero
always +0.0 (`einsum` adds its sum to a zeroed output), hence the `+ 0.0`. numba is imported when this module
is: `ground` imports it on first use and keeps numpy, the reference, without it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def plane_heights(xy, origin, cell_size, height, slope):
    """(z (P,) m, rows (P,), columns (P,)): `GroundGrid.height_at` and `cell_of` of contiguous float64 points
    xy (P, 2): each point's cell (clamped to the grid), the cell's plane z = height + slope . (xy - centre)."""
    n_rows, n_cols = height.shape
    n = xy.shape[0]
    z, rows, cols = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for i in range(n):
        col = min(max(np.int64(np.floor((xy[i, 0] - origin[0]) / cell_size)), 0), n_cols - 1)
        row = min(max(np.int64(np.floor((xy[i, 1] - origin[1]) / cell_size)), 0), n_rows - 1)
        dx = xy[i, 0] - (origin[0] + (col + 0.5) * cell_size)
        dy = xy[i, 1] - (origin[1] + (row + 0.5) * cell_size)
        z[i] = height[row, col] + ((dx * slope[row, col, 0] + dy * slope[row, col, 1]) + 0.0)
        rows[i], cols[i] = row, col
    return z, rows, cols
