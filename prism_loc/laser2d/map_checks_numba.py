"""Optional numba kernel for `map_checks.outside_fraction`: how many scan endpoints fall outside the map's cells.

numpy's `OccupancyGrid.world_to_cell` and `contains` make some 25 passes over the (M,) endpoints of every update
(~60 us at 240 beams, issue 22). Here one pass does `world_to_cell`'s float64 operations in its order, without fma
(numba contracts nothing by default), and compares the floors where the reference compares their int64 casts:
floor(v) >= 0 and floor(v) < n hold for the same v (NaN and +-inf fail both ways: numpy casts them to INT64_MIN),
so the count is the reference's integer.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def outside_count(points, ox, oy, c, s, resolution, height, width):
    """Points (M, 2) map-frame x, y outside rows [0, height) x columns [0, width) of a grid with origin (ox, oy),
    cos / sin of its yaw c, s (numpy's) and cell size `resolution` m."""
    count = 0
    for i in range(points.shape[0]):
        dx = points[i, 0] - ox
        dy = points[i, 1] - oy
        col = math.floor((c * dx + s * dy) / resolution)
        row = math.floor((-s * dx + c * dy) / resolution)
        if not (row >= 0.0 and row < height and col >= 0.0 and col < width):
            count += 1
    return count
