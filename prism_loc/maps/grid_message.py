"""OccupancyGrid <-> nav_msgs/OccupancyGrid (as `messages.OccupancyGridMsg`).

Both keep row 0 at the origin, so the cells copy over unchanged; the origin's yaw is the z rotation of
the message's origin quaternion (nav2_map_server writes it with orientationAroundZAxis(yaw)).
"""

from __future__ import annotations

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import quaternion_from_yaw, yaw_from_quaternion
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import OccupancyGridMsg


def grid_from_message(msg: OccupancyGridMsg, topic: str = "") -> OccupancyGrid:
    """The grid of a map message; raises UserError (naming `topic`) when its size and data disagree."""
    where = f"{topic}: " if topic else ""
    data = np.asarray(msg.data)
    if data.size != msg.width * msg.height:
        raise UserError(f"{where}OccupancyGrid data has {data.size} cells, expected {msg.width} x {msg.height}")
    if not msg.resolution > 0:
        raise UserError(f"{where}OccupancyGrid resolution {msg.resolution}: expected a positive cell size in m")
    origin = np.array(
        [msg.origin_position[0], msg.origin_position[1], float(yaw_from_quaternion(msg.origin_orientation))]
    )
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
