"""The View panel's camera placements: top-down frames the whole map, orbit looks from the south, follow keeps
the user's offset. Pure geometry, checked against the camera's own field of view."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from app.studio import camera
from prism_loc.maps.occupancy import OccupancyGrid


def _grid(width_cells: int, height_cells: int, resolution: float, origin=(-3.0, 5.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(np.zeros((height_cells, width_cells), np.int8), resolution, np.array(origin))


def test_top_down_frames_the_whole_map_from_straight_above():
    grid = _grid(400, 300, 0.05)  # 20 m x 15 m
    centre, size = camera.extent_of(grid)
    np.testing.assert_allclose(centre, [7.0, 12.5, 0.0])
    view = camera.top_down(centre, size, aspect=1.6, panel=0.3)
    height = view.position[2] - view.look_at[2]
    visible_height = 2 * height * math.tan(view.fov / 2)
    visible_width = 1.6 * visible_height
    free_width = 0.7 * visible_width  # left of the control panel
    # the map fits the free part with the margin on its binding side (here the width: 20 m in 1.12 x the height)
    assert free_width == pytest.approx(camera.MARGIN * 20.0) and visible_height >= 15.0
    # and is centred in it: the free part's centre is the map's centre
    free_centre_x = view.look_at[0] - visible_width / 2 + free_width / 2
    assert free_centre_x == pytest.approx(7.0)
    tilt = math.degrees(math.atan2(view.look_at[1] - view.position[1], height))
    assert 0 < tilt < 1.5 and view.position[0] == view.look_at[0]  # north up, a hair south of vertical
    assert view.fov == pytest.approx(math.radians(20.0))


def test_a_wide_map_is_fitted_by_its_width():
    view = camera.top_down(np.zeros(3), np.array([100.0, 10.0]), aspect=1.6, panel=0.0)
    height = view.position[2]
    assert 2 * height * math.tan(view.fov / 2) * 1.6 == pytest.approx(camera.MARGIN * 100.0)
    assert view.look_at[0] == 0.0  # no panel, no shift


def test_a_point_cloud_map_is_framed_on_its_bulk_not_its_outliers():
    rng = np.random.default_rng(0)
    xyz = rng.uniform([0, 0, 0], [40, 20, 3], size=(10000, 3))
    xyz[0] = (5000.0, 5000.0, 0.0)  # one stray return
    centre, size = camera.extent_of(SimpleNamespace(xyz=xyz))
    np.testing.assert_allclose(centre[:2], [20, 10], atol=0.6)
    np.testing.assert_allclose(size, [40, 20], rtol=0.05)
    view = camera.orbit(centre, size)
    assert view.position[1] < centre[1] and view.position[2] > centre[2] and view.fov == pytest.approx(math.radians(75))


def test_following_keeps_the_users_offset_and_zoom():
    position, look_at = np.array([1.0, -4.0, 10.0]), np.array([1.0, 0.0, 0.0])
    new_position, new_look_at = camera.followed(position, look_at, np.array([6.0, 2.0, 0.5]))
    np.testing.assert_allclose(new_look_at, [6.0, 2.0, 0.5])
    np.testing.assert_allclose(new_position - new_look_at, position - look_at)


def test_a_click_lands_on_the_ground_field_of_a_3d_map():
    from app.studio.drawing3d import ray_surface_point

    # a ramp z = 0.2 x (m) on a 0.1 m grid from (0, 0): a raised yard, not z = 0
    x = (np.arange(200) + 0.5) * 0.1
    ground = {"origin": np.zeros(2), "cell": 0.1, "heights": np.tile(0.2 * x, (100, 1))}
    origin = np.array([5.0, -6.0, 12.0])
    direction = np.array([5.0, 11.0, -12.0])  # towards (10, 5, 0) on z = 0
    point = ray_surface_point(origin, direction / np.linalg.norm(direction), ground)
    on_plane = ray_surface_point(origin, direction, None)
    np.testing.assert_allclose(on_plane, [10.0, 5.0, 0.0])
    # the ray meets z = 0.2 x where 12 - 12 t = 0.2 (5 + 5 t): t = 11 / 13
    t = 11.0 / 13.0
    np.testing.assert_allclose(point, [5 + 5 * t, -6 + 11 * t, 12 - 12 * t], atol=0.03)  # within a cell's step
    assert ray_surface_point(origin, np.array([0.0, 0.0, 1.0]), ground) is None  # pointing up


def test_before_any_camera_the_robot_is_drawn_readable_on_a_large_map_and_true_to_scale_on_a_small_one():
    from app.studio.marker_size import ROBOT_SIZE_M, particle_arrow_m, robot_size_m

    assert robot_size_m(10.0) == ROBOT_SIZE_M  # a 10 m room: as it is
    assert robot_size_m(25.0) == pytest.approx(0.75)  # the bundled sample: 3 % of its larger side
    assert robot_size_m(200.0) == pytest.approx(6.0)  # 200 m: 3 % of the view
    assert robot_size_m(None) == ROBOT_SIZE_M
    # particles 2 % of the map (so two thirds of the robot), 0.25 m at least, 3 m at most
    assert particle_arrow_m(25.0) == pytest.approx(0.5) and particle_arrow_m(40.0) == pytest.approx(0.8)
    assert particle_arrow_m(5.0) == 0.25 and particle_arrow_m(1000.0) == 3.0 and particle_arrow_m(None) == 0.25


def test_with_a_camera_particles_and_the_robot_keep_their_share_of_the_view_whatever_the_zoom():
    from app.studio.marker_size import VIEW_STEP, particle_arrow_m, robot_size_m, view_height_m

    # the bundled sample fitted top-down: a 20 deg view from 78 m shows 2 * 78 * tan(10 deg) = 27.5 m, rounded to
    # 2^(19 / 4) = 26.9 m (the nearest step of 2^(1/4))
    whole = view_height_m((0.0, -1.56, 78.0), (0.0, 0.0, 0.0), math.radians(20.0))
    assert whole == pytest.approx(2.0 ** (19 / 4)) and whole / VIEW_STEP < 27.5 < whole * VIEW_STEP
    # zoomed in 10x on one corner: a tenth of the size in metres, the same share of the screen (2.5 % and 4 %)
    close = view_height_m((0.0, -0.156, 7.8), (0.0, 0.0, 0.0), math.radians(20.0))
    assert close == pytest.approx(whole * 2.0 ** (-13 / 4)) and 2.5 < close < 2.9
    for view in (whole, close):
        assert particle_arrow_m(25.0, view) == pytest.approx(0.025 * view)
        assert robot_size_m(25.0, view) == pytest.approx(0.04 * view)
    assert robot_size_m(25.0, close) < 0.12 < 0.6  # smaller than the robot's map-based floor: readable, not huge
    # the orbit camera's 75 deg at 40 m: 61.4 m high (64 m rounded), the robot 2.6 m; the map's size no longer matters
    orbit = view_height_m((0.0, -14.0, 37.5), (0.0, 0.0, 0.0), math.radians(75.0))
    assert orbit == pytest.approx(2.0 ** (24 / 4)) and robot_size_m(None, orbit) == robot_size_m(1000.0, orbit)
    # a camera that says nothing (not reported yet: at its look-at point) leaves the map's sizes in force
    assert view_height_m((1.0, 2.0, 3.0), (1.0, 2.0, 3.0), math.radians(75.0)) is None
