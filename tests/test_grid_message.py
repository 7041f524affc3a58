"""OccupancyGrid <-> nav_msgs/OccupancyGrid: exact round trips and the origin quaternion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.maps.grid_message import grid_from_message, message_from_grid
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import OccupancyGridMsg


def make_grid() -> OccupancyGrid:
    rng = np.random.default_rng(11)
    data = rng.integers(-1, 101, size=(7, 9)).astype(np.int8)  # every value, not only 0 / 100 / -1
    return OccupancyGrid(data=data, resolution=0.05, origin=np.array([-3.5, 1.25, 0.7]), frame_id="map")


def test_round_trip_is_exact():
    grid = make_grid()
    msg = message_from_grid(grid, stamp=12.5)
    back = grid_from_message(msg)
    np.testing.assert_array_equal(back.data, grid.data)
    assert back.data.dtype == np.int8
    assert back.resolution == grid.resolution and back.frame_id == "map"
    np.testing.assert_allclose(back.origin, grid.origin, rtol=0, atol=1e-15)


def test_message_fields():
    msg = message_from_grid(make_grid(), stamp=12.5)
    assert (msg.stamp, msg.width, msg.height, msg.frame_id) == (12.5, 9, 7, "map")
    np.testing.assert_array_equal(msg.origin_position, [-3.5, 1.25, 0.0])
    # yaw 0.7 rad about z: (0, 0, sin 0.35, cos 0.35)
    np.testing.assert_allclose(msg.origin_orientation, [0.0, 0.0, math.sin(0.35), math.cos(0.35)])


def test_row_zero_of_the_message_is_row_zero_of_the_grid():
    data = np.zeros((3, 2), np.int8)
    data[0, 1] = 100  # first row of the message: the row at the origin
    msg = OccupancyGridMsg(0.0, "map", 1.0, 2, 3, np.zeros(3), np.array([0, 0, 0, 1.0]), data.reshape(-1))
    grid = grid_from_message(msg)
    assert grid.data[0, 1] == 100
    np.testing.assert_allclose(grid.cell_to_world(np.array([0, 1])), [1.5, 0.5])


def test_size_mismatch_names_the_topic():
    msg = message_from_grid(make_grid(), stamp=0.0)
    msg.width = 10
    with pytest.raises(UserError, match=r"^/map: OccupancyGrid data has 63 cells, expected 10 x 7$"):
        grid_from_message(msg, topic="/map")
