"""The occupancy grid every 2D backend works on.

Cell (row i, column j) covers world x in origin_x + [j, j+1) * resolution and y in
origin_y + [i, i+1) * resolution (for a zero origin yaw): row 0 is at the origin, which is the
bottom edge of a map.yaml image (image row 0 is the top) and the first row of a
nav_msgs/OccupancyGrid. Values are -1 unknown, 0 free .. 100 occupied, as in the ROS message.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from prism_loc.io.message_checks import ANGLE_BOUND, POSITION_BOUND

# What is physically possible for a robot's map; beyond it the numbers are corrupt, and the filters' arithmetic
# (cells of 1e-300 m, an origin at 1e300 m) overflows into NaN with numpy RuntimeWarnings instead of an error.
# m: a millimetre cell (100 M cells then cover 10 m x 10 m) up to 100 m cells (coarser than any lidar map).
RESOLUTION_RANGE = (1e-3, 100.0)
# The origin and the far corner within the messages' position bound (UTM northings reach 1e7 m), the origin's yaw
# within the angles a scan may carry (4 pi rad): `message_checks.POSITION_BOUND`, `ANGLE_BOUND`.
ORIGIN_BOUNDS = (POSITION_BOUND, POSITION_BOUND, ANGLE_BOUND)


def geometry_problem(resolution: float, origin: Sequence[float], width: int = 0, height: int = 0) -> str | None:
    """What makes a map's geometry impossible for a robot ("resolution: ...", "origin: ..."), None when it is fine;
    `width` x `height` cells (when known) must keep the far corner within POSITION_BOUND too."""
    low, high = RESOLUTION_RANGE
    if not low <= resolution <= high:  # NaN fails too
        return f"resolution: expected a cell size in [{low:g}, {high:g}] m, got {resolution:g}"
    for name, value, bound, unit in zip(("x", "y", "yaw"), origin, ORIGIN_BOUNDS, ("m", "m", "rad"), strict=True):
        if not abs(value) <= bound:
            return f"origin: {name} is {value:g} {unit}, expected |{name}| <= {bound:g} {unit}"
    far = max(abs(origin[0]), abs(origin[1])) + math.hypot(width, height) * resolution
    if far > POSITION_BOUND:
        return (
            f"origin: {width} x {height} cells of {resolution:g} m from [{origin[0]:g}, {origin[1]:g}] reach "
            f"{far:.3g} m from 0, expected a map within {POSITION_BOUND:g} m as the messages' positions"
        )
    return None


@dataclass
class OccupancyGrid:
    data: np.ndarray  # (height, width) int8 in {-1, 0..100}; data[i, j] is row i (y), column j (x)
    resolution: float  # m / cell
    origin: np.ndarray  # (3,) x, y, yaw of the corner of cell (0, 0), m, m, rad
    frame_id: str = "map"

    def __post_init__(self) -> None:
        self.data = np.asarray(self.data, dtype=np.int8)
        self.origin = np.asarray(self.origin, dtype=float).reshape(3)

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def occupied(self) -> np.ndarray:
        """(H, W) bool: occupancy >= 65. On trinary maps (0 / 100 / -1) this is nav2_amcl's `occ_state == +1`."""
        return self.data >= 65

    @property
    def free(self) -> np.ndarray:
        """(H, W) bool: known cells below 65. On trinary maps this is nav2_amcl's `occ_state == -1`."""
        return (self.data >= 0) & (self.data < 65)

    @property
    def unknown(self) -> np.ndarray:
        return self.data < 0

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) world points -> (..., 2) integer (row, col); may lie outside the grid."""
        xy = np.asarray(xy, dtype=float)
        c, s = np.cos(self.origin[2]), np.sin(self.origin[2])
        dx = xy[..., 0] - self.origin[0]
        dy = xy[..., 1] - self.origin[1]
        u = c * dx + s * dy  # along the grid's columns
        v = -s * dx + c * dy  # along the grid's rows
        col = np.floor(u / self.resolution).astype(np.int64)
        row = np.floor(v / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """(..., 2) (row, col) -> (..., 2) world coordinates of the cell centres."""
        rc = np.asarray(rc, dtype=float)
        u = (rc[..., 1] + 0.5) * self.resolution
        v = (rc[..., 0] + 0.5) * self.resolution
        c, s = np.cos(self.origin[2]), np.sin(self.origin[2])
        return np.stack([self.origin[0] + c * u - s * v, self.origin[1] + s * u + c * v], axis=-1)

    def contains(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        return (rc[..., 0] >= 0) & (rc[..., 0] < self.height) & (rc[..., 1] >= 0) & (rc[..., 1] < self.width)

    @property
    def extent(self) -> tuple[float, float]:
        """(width, height) of the map in metres."""
        return self.width * self.resolution, self.height * self.resolution

    def counts(self) -> dict[str, int]:
        return {
            "free": int(np.count_nonzero(self.free)),
            "occupied": int(np.count_nonzero(self.occupied)),
            "unknown": int(np.count_nonzero(self.unknown)),
        }
