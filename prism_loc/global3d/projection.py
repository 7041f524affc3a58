"""The 2D view global search matches in: structure in a height band above the ground, of the map and of a scan.

After hdl_global_localization's BBS front end (Koide et al.; the map's points in a height slab, projected onto an
occupancy grid) with one change: the band is measured above the ground, not in the map's z. The map's band is
taken above the ground grid under each point (`prism_loc.ndt3d.ground.GroundGrid`, the surface ndt3d stands its
particles on), so a ramp or a raised yard keeps its walls in the band; the scan's the same way, above the scan's
own lowest points in each `SCAN_FLOOR_CELL` cell of the levelled scan (its local floor), not above one floor plane:
from the foot of a ramp the plane of the floor under the sensor runs under the raised yard, whose ground then lies
in the band and projects as a wall the map does not have, and on the ramp it runs into the yard's walls above their
band. Measured on scan 50 of the nine matrix worlds at the true pose: the mean per-point score of the projected scan
0.34-0.96 (median 0.48) above the floor plane, 0.77-0.99 (median 0.95) above the local floor. Walls, pillars and
trunks cross the band wherever it sits; the ground, kerbs and ceilings do not, so they cannot make a place look
like another.

Cells: occupied where `min_points` map points fall in the band (one stray point is not a wall); free where the
ground grid measured ground and nothing is in the band (the search only puts the sensor there, as laser2d's puts
the robot on free cells); unknown elsewhere (outside the survey, under roofs the survey never saw beneath).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid

if TYPE_CHECKING:  # the ground grid is ndt3d's, which imports this package: no import at run time
    from prism_loc.ndt3d.ground import GroundGrid

SCAN_FLOOR_CELL = 0.5  # m, as the map's ground grid (ground_cell_size): a wall's cell holds the floor at its foot
SCAN_FLOOR_PERCENTILE = 5.0  # % lowest z of a cell taken as its floor, as GroundGrid (not one stray return)
MARGIN = 2.0  # m of unknown cells around the map's footprint, so a scan reaching past the last wall still fits


def project_map(
    points: np.ndarray, ground: GroundGrid, resolution: float, band: tuple[float, float], min_points: int = 2
) -> OccupancyGrid:
    """The occupancy grid of map points (N, 3) m in `band` (low, high) m above `ground`, `resolution` m cells."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    low, high = band
    if not high > low:
        raise UserError(f"height band: the top ({high} m) must lie above the bottom ({low} m)")
    origin = np.floor((pts[:, :2].min(axis=0) - MARGIN) / resolution) * resolution
    shape = np.ceil((pts[:, :2].max(axis=0) + MARGIN - origin) / resolution).astype(np.int64)[::-1]  # rows, cols
    above = pts[:, 2] - ground.height_at(pts[:, :2])
    inside = pts[(above >= low) & (above < high)]
    if len(inside) == 0:
        raise UserError(
            f"point-cloud map: no point {low:g} to {high:g} m above its ground, nothing for a global search to match "
            f"(reloc3d_band_low / reloc3d_band_high)"
        )
    cells = np.floor((inside[:, :2] - origin) / resolution).astype(np.int64)
    counts = np.bincount(cells[:, 1] * shape[1] + cells[:, 0], minlength=int(shape.prod())).reshape(shape)
    occupied = counts >= min_points
    rows, cols = np.indices(shape)
    centres = origin + (np.stack([cols, rows], axis=-1).reshape(-1, 2) + 0.5) * resolution
    g_rows, g_cols = ground.cell_of(centres)
    g_ij = np.floor((centres - ground.origin) / ground.cell_size).astype(np.int64)
    on_grid = (g_ij[:, 0] == g_cols) & (g_ij[:, 1] == g_rows)  # cell_of clamps: off the grid is not ground
    measured = (ground.measured[g_rows, g_cols] & on_grid).reshape(shape)
    data = np.full(shape, -1, dtype=np.int8)
    data[measured] = 0
    data[occupied] = 100
    return OccupancyGrid(data=data, resolution=float(resolution), origin=np.array([origin[0], origin[1], 0.0]))


def local_floor(points: np.ndarray, cell: float = SCAN_FLOOR_CELL) -> np.ndarray:
    """(M,) m, the floor's z under each of the points (M, 3): the SCAN_FLOOR_PERCENTILE-th lowest z of its `cell`
    m x-y cell. A cell the scan saw no floor in (a wall's face above the lowest ring) takes its lowest hit: the band
    then starts higher up the wall, which crosses it all the same."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    ij = np.floor(pts[:, :2] / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    # one integer per cell (np.unique over rows sorts a void view: 20x slower on a 90,000-point OS0 scan)
    _, key = np.unique(ij[:, 1] * (int(ij[:, 0].max()) + 1) + ij[:, 0], return_inverse=True)
    key = key.ravel()
    order = np.lexsort((pts[:, 2], key))  # by cell, then z
    counts = np.bincount(key)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pick = starts + np.floor(SCAN_FLOOR_PERCENTILE / 100.0 * (counts - 1)).astype(np.int64)
    return pts[order[pick], 2][key]


def project_scan(levelled: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    """(K, 2) x, y of levelled scan points (M, 3) (sensor at the origin, z up) within `band` above the scan's local
    floor (`local_floor`)."""
    pts = np.asarray(levelled, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    above = pts[:, 2] - local_floor(pts)
    return pts[(above >= band[0]) & (above < band[1]), :2]
