"""Is the filter's world the map's? Checks that turn silently wrong runs into WARN / ERROR diagnostics.

nav2_amcl scores an endpoint off the map at the maximum obstacle distance (likelihood_field_model.cpp), so a map
that does not cover the scans, or a pose far outside it, leaves every particle equally (un)likely: the filter then
follows odometry alone and would report "tracking". These checks say so instead, with numbers.
"""

from __future__ import annotations

import numpy as np

from prism_loc.maps.occupancy import OccupancyGrid

OUTSIDE_WARN = 0.5  # fraction of a scan's endpoints outside the map from which an update is a WARN
OUTSIDE_ERROR = 0.9  # ... and an ERROR: the fit is mostly to nothing, the estimate is odometry alone


def map_extent(grid: OccupancyGrid) -> str:
    """The map's axis-aligned bounds in its frame, e.g. "x [-10.00, 10.00] m, y [-5.00, 5.00] m"."""
    corners = grid.cell_to_world(np.array([[0, 0], [0, grid.width], [grid.height, 0], [grid.height, grid.width]]) - 0.5)
    low, high = corners.min(axis=0), corners.max(axis=0)
    return f"x [{low[0]:.2f}, {high[0]:.2f}] m, y [{low[1]:.2f}, {high[1]:.2f}] m"


def outside_fraction(grid: OccupancyGrid, points: np.ndarray) -> float:
    """Fraction of the (M, 2) map-frame points that lie outside the grid's cells (0 for no points)."""
    if len(points) == 0:
        return 0.0
    return float(np.mean(~grid.contains(grid.world_to_cell(points))))


def coverage_problem(grid: OccupancyGrid, fraction: float) -> tuple[str, str]:
    """(level, text) when the `fraction` of scan endpoints outside the map is too high, else ("OK", "")."""
    if fraction < OUTSIDE_WARN:
        return "OK", ""
    level = "ERROR" if fraction >= OUTSIDE_ERROR else "WARN"
    return level, (
        f"{fraction:.0%} of scan endpoints fall outside the map (extent {map_extent(grid)}): the map does not cover "
        "the scans, the estimate follows odometry"
    )


def pose_problem(grid: OccupancyGrid, pose: np.ndarray) -> str:
    """Why a planar pose (3,) cannot be where the robot is on this map (outside it, unknown or occupied), or ""."""
    rc = grid.world_to_cell(np.asarray(pose, dtype=float)[:2])
    where = f"({pose[0]:.2f} m, {pose[1]:.2f} m)"
    if not grid.contains(rc):
        return f"{where} is outside the map (extent {map_extent(grid)})"
    value = int(grid.data[rc[0], rc[1]])
    if value < 0:
        return f"{where} is in unknown space on the map (extent {map_extent(grid)})"
    if value >= 65:  # OccupancyGrid.occupied
        return f"{where} is in an occupied cell of the map (extent {map_extent(grid)})"
    return ""
