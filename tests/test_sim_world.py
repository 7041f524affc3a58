"""Generated buildings and the drive through them: closed maps, identical twins, a safe and limited path."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree
from sim_fixtures import sim_world  # noqa: F401

from prism_loc.errors import UserError
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.sim.drive import MAX_SPEED, MAX_TURN_RATE, STEP_S, room_goal
from prism_loc.sim.layout import build_layout
from prism_loc.sim.lidar import LidarModel, true_ranges
from prism_loc.sim.planner import Planner

TWIN = {"layout": "twin_rooms", "stand_still": 5.0}


def test_map_is_a_closed_building_of_the_right_size(sim_world):  # noqa: F811
    grid = sim_world.grid
    assert grid.resolution == 0.05
    width, height = grid.extent
    assert 20.0 <= max(width, height) <= 30.0 and min(width, height) >= 15.0
    # Walls close the building: no free cell touches unknown space, even diagonally, and the border is unknown.
    touching = ndimage.binary_dilation(grid.free, structure=np.ones((3, 3), bool)) & grid.unknown
    assert not touching.any()
    border = np.concatenate([grid.data[0], grid.data[-1], grid.data[:, 0], grid.data[:, -1]])
    assert np.all(border == -1)
    counts = grid.counts()
    assert counts["free"] > 100_000 and counts["occupied"] > 5_000 and counts["unknown"] > 20_000


def test_map_yaml_reads_back_as_the_same_grid(sim_world):  # noqa: F811
    loaded = load_map_yaml(sim_world.map_yaml)
    np.testing.assert_array_equal(loaded.data, sim_world.grid.data)
    np.testing.assert_array_equal(loaded.origin, sim_world.grid.origin)
    assert loaded.resolution == sim_world.grid.resolution


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twin_rooms_are_identical_cell_for_cell(seed):
    building = build_layout("twin_rooms", np.random.default_rng(seed))
    a, b = building.patch("twin_a"), building.patch("twin_b")
    assert a.shape == b.shape == (126, 126)  # 6 m room + two 0.15 m walls, in 0.05 m cells
    np.testing.assert_array_equal(a, b)
    assert np.count_nonzero(a == 100) > 1500  # walls and furniture, not an empty patch
    # ...and the rest of the building is not a copy: another room of the same size differs.
    r0, c0, r1, c1 = building.room("hall").box
    assert not np.array_equal(building.grid.data[r0 - 3 : r0 + 123, c0 - 3 : c0 + 123], a)


def test_a_scan_from_inside_one_twin_fits_the_other_exactly():
    building = build_layout("twin_rooms", np.random.default_rng(0))
    planner = Planner(building.grid, 0.4)
    start = room_goal(building, planner, np.ones(building.grid.data.shape, bool), "twin_a")
    shift = (building.room("twin_b").box[1] - building.room("twin_a").box[1]) * building.grid.resolution
    lidar = LidarModel()
    pose_a = np.tile([start[0], start[1], 0.7], (1, lidar.beams, 1))
    pose_b = pose_a + np.array([shift, 0.0, 0.0])
    ranges_a, ranges_b = true_ranges(building.grid, pose_a, lidar), true_ranges(building.grid, pose_b, lidar)
    assert np.isfinite(ranges_a).mean() > 0.9
    np.testing.assert_allclose(ranges_a, ranges_b, atol=1e-9)


def test_unknown_layout_is_a_user_error():
    with pytest.raises(UserError, match="layout: expected one of rooms, twin_rooms, office4, corridor, got 'maze'"):
        build_layout("maze", np.random.default_rng(0))


@pytest.mark.parametrize("sim_world", [{}, TWIN], indirect=True, ids=["rooms", "twin_rooms"])
def test_trajectory_keeps_0_3_m_from_every_occupied_cell(sim_world):  # noqa: F811
    grid = sim_world.grid
    centres = grid.cell_to_world(np.argwhere(grid.occupied))
    distance, _ = cKDTree(centres).query(sim_world.drive.pose[:, :2])
    # Nearest point of a cell square is at most half a diagonal closer than its centre.
    clearance = distance - grid.resolution / np.sqrt(2.0)
    assert clearance.min() >= 0.3
    assert sim_world.distance > 5.0  # it did drive somewhere


@pytest.mark.parametrize("sim_world", [{}, TWIN], indirect=True, ids=["rooms", "twin_rooms"])
def test_speeds_stay_within_limits_and_it_turns_in_place(sim_world):  # noqa: F811
    drive = sim_world.drive
    step = np.diff(drive.pose, axis=0)
    speed = np.hypot(step[:, 0], step[:, 1]) / STEP_S
    turn_rate = np.abs(step[:, 2]) / STEP_S
    assert speed.max() <= MAX_SPEED + 1e-9 and speed.max() > 0.9 * MAX_SPEED
    assert turn_rate.max() <= MAX_TURN_RATE + 1e-9
    in_place = (speed < 0.02) & (turn_rate > 0.5)
    assert in_place.sum() * STEP_S > 2.0  # s of turning on the spot
    assert np.all(np.abs(np.diff(speed)) / STEP_S <= 0.5 + 1e-6)  # acceleration limit 0.5 m/s^2


@pytest.mark.parametrize("sim_world", [TWIN], indirect=True, ids=["twin_rooms"])
def test_twin_drive_stands_still_then_leaves_the_twin(sim_world):  # noqa: F811
    drive, building = sim_world.drive, sim_world.building
    still = drive.t < 5.0
    assert np.all(drive.pose[still] == drive.pose[0])
    assert np.any(drive.pose[~still] != drive.pose[0])

    def inside(name):
        r0, c0, r1, c1 = building.room(name).box
        rc = building.grid.world_to_cell(drive.pose[:, :2])
        return (rc[:, 0] >= r0) & (rc[:, 0] < r1) & (rc[:, 1] >= c0) & (rc[:, 1] < c1)

    assert inside("twin_a")[0] and not inside("twin_a")[-1]
    assert not inside("twin_b").any()  # it never enters the other twin
    assert drive.visited[:2] == ["twin_a", "south0"]
    assert inside("south0").any()
