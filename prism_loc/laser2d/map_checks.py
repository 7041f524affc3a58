"""Is the filter's world the map's? Checks that turn silently wrong runs into WARN / ERROR diagnostics.

nav2_amcl scores an endpoint off the map at the maximum obstacle distance (likelihood_field_model.cpp), so a map
that does not cover the scans, or a pose far outside it, leaves every particle equally (un)likely: the filter then
follows odometry alone and would report "tracking". These checks say so instead, with numbers.
"""

from __future__ import annotations

import math

import numpy as np

from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.laser2d.map_checks_numba")

OUTSIDE_WARN = 0.5  # fraction of a scan's endpoints outside the map from which an update is a WARN
OUTSIDE_ERROR = 0.9  # ... and an ERROR: the fit is mostly to nothing, the estimate is odometry alone


def map_extent(grid: OccupancyGrid) -> str:
    """The map's axis-aligned bounds in its frame, e.g. "x [-10.00, 10.00] m, y [-5.00, 5.00] m"."""
    corners = grid.cell_to_world(np.array([[0, 0], [0, grid.width], [grid.height, 0], [grid.height, grid.width]]) - 0.5)
    low, high = corners.min(axis=0), corners.max(axis=0)
    return f"x [{low[0]:.2f}, {high[0]:.2f}] m, y [{low[1]:.2f}, {high[1]:.2f}] m"


def outside_fraction(grid: OccupancyGrid, points: np.ndarray) -> float:
    """Fraction of the (M, 2) map-frame points that lie outside the grid's cells (0 for no points): counted by one
    numba pass (`map_checks_numba`, the same integer) where it imports, else by the numpy reference."""
    if len(points) == 0:
        return 0.0
    kernels = _switch.kernels()
    if kernels is None or points.dtype != np.float64 or points.ndim != 2 or points.shape[1] != 2:
        return outside_fraction_numpy(grid, points)
    ox, oy, oyaw = grid.origin
    c, s = np.cos(oyaw), np.sin(oyaw)  # world_to_cell's (numpy's) cosine and sine
    outside = kernels.outside_count(points, ox, oy, c, s, float(grid.resolution), grid.height, grid.width)
    return outside / len(points)  # np.mean of the booleans: their sum (exact) over the count


def outside_fraction_numpy(grid: OccupancyGrid, points: np.ndarray) -> float:
    """The numpy reference of `outside_fraction`."""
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


def cell_of(grid: OccupancyGrid, x: float, y: float) -> tuple[int, int]:
    """(row, col) of one finite map-frame point: `OccupancyGrid.world_to_cell`'s operations on Python floats (the
    same integers, tests/test_laser2d_sensor.py), without its dozen numpy calls at every update (issue 22)."""
    ox, oy, oyaw = (float(v) for v in grid.origin)
    c, s = math.cos(oyaw), math.sin(oyaw)
    dx, dy = x - ox, y - oy
    resolution = float(grid.resolution)
    return math.floor((-s * dx + c * dy) / resolution), math.floor((c * dx + s * dy) / resolution)


def pose_problem(grid: OccupancyGrid, pose: np.ndarray) -> str:
    """Why a planar pose (3,) cannot be where the robot is on this map (outside it, unknown or occupied), or ""."""
    x, y = float(pose[0]), float(pose[1])
    where = f"({pose[0]:.2f} m, {pose[1]:.2f} m)"
    row, col = cell_of(grid, x, y) if math.isfinite(x) and math.isfinite(y) else (-1, -1)
    if not (0 <= row < grid.height and 0 <= col < grid.width):
        return f"{where} is outside the map (extent {map_extent(grid)})"
    value = int(grid.data[row, col])
    if value < 0:
        return f"{where} is in unknown space on the map (extent {map_extent(grid)})"
    if value >= 65:  # OccupancyGrid.occupied
        return f"{where} is in an occupied cell of the map (extent {map_extent(grid)})"
    return ""
