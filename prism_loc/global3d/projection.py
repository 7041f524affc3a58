"""The 2D view global search matches in: structure in a height band above the ground, of the map and of a scan.

After hdl_global_localization's BBS front end (Koide et al.; the map's points in a height slab, projected onto an
occupancy grid) with one change: the band is measured above the ground, not in the map's z. The map's band is
taken above the ground grid under each point (`prism_loc.ndt3d.ground.GroundGrid`, the surface ndt3d stands its
particles on), so a ramp or a raised yard keeps its walls in the band; the scan's above its own floor plane
(`levelling.py`), which for a sensor on the ground is the ground under it. Walls, pillars and trunks cross the band
wherever it sits; the ground, kerbs and ceilings do not, so they cannot make a place look like another.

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


def project_scan(levelled: np.ndarray, sensor_height: float, band: tuple[float, float]) -> np.ndarray:
    """(K, 2) x, y of levelled scan points (M, 3) (sensor at the origin, z up) within `band` above the floor,
    which lies `sensor_height` m below the sensor."""
    pts = np.asarray(levelled, dtype=float).reshape(-1, 3)
    above = pts[:, 2] + sensor_height
    return pts[(above >= band[0]) & (above < band[1]), :2]
