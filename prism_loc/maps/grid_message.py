"""OccupancyGrid <-> nav_msgs/OccupancyGrid (as `messages.OccupancyGridMsg`).

Both keep row 0 at the origin, so the cells copy over unchanged; the origin's yaw is the z rotation of
the message's origin quaternion (nav2_map_server writes it with orientationAroundZAxis(yaw)).
"""

from __future__ import annotations

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import quaternion_from_yaw, yaw_from_quaternion
from prism_loc.maps.occupancy import OccupancyGrid, geometry_problem
from prism_loc.messages import OccupancyGridMsg


def grid_from_message(msg: OccupancyGridMsg, topic: str = "") -> OccupancyGrid:
    """The grid of a map message; raises UserError (naming `topic`) when it cannot be a map: its size and data
    disagree, it has no cell, or its resolution or origin is not a finite number."""
    where = f"{topic}: " if topic else ""
    data = np.asarray(msg.data)
    if data.size != msg.width * msg.height:
        raise UserError(f"{where}OccupancyGrid data has {data.size} cells, expected {msg.width} x {msg.height}")
    if data.size == 0:
        raise UserError(
            f"{where}OccupancyGrid has {msg.width} x {msg.height} cells: expected a map of at least one cell"
        )
    if not (np.isfinite(msg.resolution) and msg.resolution > 0):
        raise UserError(f"{where}OccupancyGrid resolution {msg.resolution}: expected a positive cell size in m")
    position = np.asarray(msg.origin_position, dtype=float).reshape(3)
    orientation = np.asarray(msg.origin_orientation, dtype=float).reshape(4)
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(orientation)) and np.any(orientation != 0.0)):
        raise UserError(
            f"{where}OccupancyGrid origin position {position.tolist()}, orientation {orientation.tolist()}: "
            "expected finite numbers and a non-zero quaternion"
        )
    origin = np.array([position[0], position[1], float(yaw_from_quaternion(orientation))])
    problem = geometry_problem(float(msg.resolution), origin, msg.width, msg.height)
    if problem:
        raise UserError(f"{where}OccupancyGrid {problem}")
    return OccupancyGrid(
        data=data.astype(np.int8).reshape(msg.height, msg.width),
        resolution=float(msg.resolution),
        origin=origin,
        frame_id=msg.frame_id,
    )


def message_from_grid(grid: OccupancyGrid, stamp: float) -> OccupancyGridMsg:
    """The nav_msgs/OccupancyGrid of `grid`, stamped `stamp` (s); z of the origin is 0."""
    return OccupancyGridMsg(
        stamp=float(stamp),
        frame_id=grid.frame_id,
        resolution=float(grid.resolution),
        width=grid.width,
        height=grid.height,
        origin_position=np.array([grid.origin[0], grid.origin[1], 0.0]),
        origin_orientation=quaternion_from_yaw(grid.origin[2]),
        data=grid.data.copy(),
    )
