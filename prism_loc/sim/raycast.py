"""Exact ray casting on an occupancy grid, all rays at once.

The grid traversal of Amanatides & Woo, "A fast voxel traversal algorithm for ray tracing" (1987),
run in lock step over every ray: each iteration moves every live ray into its next cell, across the
nearer of the two cell borders, and retires the rays that entered an occupied cell, left the grid or
passed `max_range`. The range returned is the exact distance to the border of the first occupied cell.

The lidar does not cast on the map itself but on `surfaces_through_cell_centres(map)`: a map built from scans
marks the cell each return fell in, so a surface lies on average through the middle of its cells, and a
likelihood field (nav2's, ours) scores an endpoint by the cell it falls in. Surfaces on the cells' borders
would put every return half a cell (2.5 cm) in front of the cells the map has for it: balanced between
opposite walls in a room, a bias towards the one wall in view at the end of a long corridor.
"""

from __future__ import annotations

import numpy as np

from prism_loc.maps.occupancy import OccupancyGrid


def cast_rays(grid: OccupancyGrid, origins: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
    """(R,) distances (m) from `origins` (R, 2) along world `angles` (R,) to the first occupied cell.

    inf where the ray leaves the grid or travels `max_range` without a hit; 0 where it starts in an
    occupied cell. Unknown cells do not stop a ray (a real beam does not know about them).
    """
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    res = grid.resolution
    # Work in cell units along the grid's own axes (the map origin may be rotated).
    c, s = np.cos(grid.origin[2]), np.sin(grid.origin[2])
    dx, dy = origins[:, 0] - grid.origin[0], origins[:, 1] - grid.origin[1]
    u, v = (c * dx + s * dy) / res, (-s * dx + c * dy) / res
    du, dv = np.cos(angles - grid.origin[2]), np.sin(angles - grid.origin[2])
    col, row = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    step_c, step_r = np.where(du >= 0, 1, -1), np.where(dv >= 0, 1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        delta_c = np.where(du != 0, 1.0 / np.abs(du), np.inf)  # ray length (cells) per column crossed
        delta_r = np.where(dv != 0, 1.0 / np.abs(dv), np.inf)
        next_c = np.where(du != 0, (col + (step_c > 0) - u) / du, np.inf)  # ray length to the next column border
        next_r = np.where(dv != 0, (row + (step_r > 0) - v) / dv, np.inf)
    limit = max_range / res
    occupied = grid.occupied
    height, width = occupied.shape

    ranges = np.full(len(angles), np.inf)
    inside = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    start_hit = np.zeros(len(angles), dtype=bool)
    start_hit[inside] = occupied[row[inside], col[inside]]
    ranges[start_hit] = 0.0
    # A ray starting outside the grid is followed like any other until it has entered and left again,
    # or travelled `limit`: simple, and rare (a sensor is normally on the map).
    live = np.flatnonzero(~start_hit)
    col, row, next_c, next_r = col[live], row[live], next_c[live], next_r[live]
    step_c, step_r, delta_c, delta_r = step_c[live], step_r[live], delta_c[live], delta_r[live]
    was_inside = inside[live]
    while live.size:
        across_col = next_c < next_r
        t = np.where(across_col, next_c, next_r)
        col = col + np.where(across_col, step_c, 0)
        row = row + np.where(across_col, 0, step_r)
        next_c = next_c + np.where(across_col, delta_c, 0.0)
        next_r = next_r + np.where(across_col, 0.0, delta_r)
        now_inside = (row >= 0) & (row < height) & (col >= 0) & (col < width)
        hit = np.zeros(live.size, dtype=bool)
        hit[now_inside] = occupied[row[now_inside], col[now_inside]]
        hit &= t <= limit
        ranges[live[hit]] = t[hit] * res
        # A ray is done when it hits, runs out of range, or leaves the grid after having been inside.
        done = hit | (t > limit) | (was_inside & ~now_inside)
        was_inside = was_inside | now_inside
        keep = ~done
        live, col, row, next_c, next_r = live[keep], col[keep], row[keep], next_c[keep], next_r[keep]
        step_c, step_r, delta_c, delta_r = step_c[keep], step_r[keep], delta_c[keep], delta_r[keep]
        was_inside = was_inside[keep]
    return ranges


def surfaces_through_cell_centres(grid: OccupancyGrid) -> OccupancyGrid:
    """The world a map stands for: its occupied space with every surface moved into the middle of its cells.

    That is the occupied space eroded by half a cell, which on a grid is the grid of the cells' corners: a cell
    of the returned grid (offset by half a cell, one row and column fewer) is occupied when all four map cells
    it spans are. Features one cell thin vanish; the simulator's walls are 3 cells, its furniture and boxes 8.
    """
    occupied = grid.occupied
    corners = occupied[:-1, :-1] & occupied[1:, :-1] & occupied[:-1, 1:] & occupied[1:, 1:]
    c, s = np.cos(grid.origin[2]), np.sin(grid.origin[2])
    half = 0.5 * grid.resolution
    origin = grid.origin + np.array([half * (c - s), half * (s + c), 0.0])  # half a cell along both grid axes
    return OccupancyGrid(np.where(corners, 100, 0).astype(np.int8), grid.resolution, origin, grid.frame_id)
