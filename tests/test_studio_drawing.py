"""The studio's scene geometry, without viser: quaternions, colours, ellipses, textures, click rays."""

from __future__ import annotations

import math

import numpy as np

from app.studio import drawing
from app.studio.frame import errors_against_reference
from prism_loc.maps.occupancy import OccupancyGrid


def test_wxyz_from_yaw_is_a_rotation_about_z():
    # yaw = pi/2: w = cos(pi/4), z = sin(pi/4); rotating +x by it gives +y
    q = drawing.wxyz_from_yaw(math.pi / 2)
    np.testing.assert_allclose(q, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-15)
    w, z = q[0], q[3]
    rotated_x = np.array([1 - 2 * z * z, 2 * w * z])  # first column of the rotation matrix (x, y parts)
    np.testing.assert_allclose(rotated_x, [0.0, 1.0], atol=1e-15)
    assert drawing.wxyz_from_yaw(np.zeros(5)).shape == (5, 4)


def test_arrow_mesh_points_along_x_with_its_tip_at_half_the_length():
    vertices, faces = drawing.arrow_mesh(length=0.4, width=0.2)
    assert vertices[:, 0].max() == np.float32(0.2) and vertices[:, 0].min() == np.float32(-0.2)
    np.testing.assert_allclose(vertices[:, 1].max() - vertices[:, 1].min(), 0.2, rtol=1e-6)
    assert faces.max() < len(vertices) and np.all(vertices[:, 2] == 0)


def test_weight_colors_run_from_lightest_to_heaviest_and_uniform_is_heaviest():
    colors = drawing.weight_colors(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_array_equal(colors, [[30, 60, 200], [235, 130, 0], [190, 0, 0]])
    # 0.25 of the max is half way between the first two stops: (30+235)/2 = 132.5 -> 132 (round half even)
    np.testing.assert_array_equal(drawing.weight_colors(np.array([0.25, 1.0]))[0], [132, 95, 100])
    np.testing.assert_array_equal(drawing.weight_colors(np.full(4, 0.25)), np.tile([190, 0, 0], (4, 1)))
    assert drawing.weight_colors(np.zeros(0)).shape == (0, 3)


def test_covariance_ellipse_has_two_sigma_semi_axes_along_the_eigenvectors():
    # variance 4 along the 45 deg diagonal and 1 across: 2-sigma semi-axes 4 m and 2 m
    rot = np.array([[1, -1], [1, 1]]) / math.sqrt(2)
    cov = rot @ np.diag([4.0, 1.0]) @ rot.T
    points = drawing.covariance_ellipse(np.array([1.0, 2.0]), cov, n_sigma=2.0, n_points=360)
    radii = np.linalg.norm(points - [1.0, 2.0], axis=1)
    assert math.isclose(radii.max(), 4.0, rel_tol=1e-9) and math.isclose(radii.min(), 2.0, rel_tol=1e-3)
    far = points[np.argmax(radii)] - [1.0, 2.0]
    assert math.isclose(abs(far[0]), abs(far[1]), rel_tol=1e-9)  # the long axis is the diagonal


def test_polyline_and_closed_segments_join_consecutive_points():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    open_segments = drawing.polyline_segments(square, z=0.5)
    closed = drawing.closed_segments(square, z=0.5)
    assert open_segments.shape == (3, 2, 3) and closed.shape == (4, 2, 3)
    np.testing.assert_array_equal(closed[-1], [[0, 1, 0.5], [0, 0, 0.5]])
    assert drawing.polyline_segments(square[:1]).shape == (0, 2, 3)


def test_heading_wedge_spans_two_sigma_either_side():
    points = drawing.heading_wedge(np.array([1.0, 1.0, 0.0]), yaw_std=0.1, length=2.0)
    arc = points[1:-1] - [1.0, 1.0]
    angles = np.arctan2(arc[:, 1], arc[:, 0])
    np.testing.assert_allclose([angles.min(), angles.max()], [-0.2, 0.2], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(arc, axis=1), 2.0)


def test_downsample_keeps_one_cell_walls_of_a_4000_cell_map():
    data = np.zeros((4000, 4000), dtype=np.int8)
    data[1234, :] = 100  # a one-cell wall
    data[:, 3999] = -1  # an unknown last column
    reduced, factor = drawing.downsample_occupancy(data, max_px=2048)
    # ceil(4000 / 2048) = 2: 2000 x 2000, and the wall lands in row 1234 // 2 = 617
    assert factor == 2 and reduced.shape == (2000, 2000)
    assert np.all(reduced[617] == 100) and np.count_nonzero(reduced == 100) == 2000
    # the last output column mixes free (col 3998) and unknown (3999): free wins over unknown
    assert np.all(reduced[:, -1][np.arange(2000) != 617] == 0)


def test_occupancy_texture_rows_follow_the_grid_and_the_three_states_differ():
    data = np.zeros((3, 4), dtype=np.int8)
    data[0, 0] = 100  # the cell at the origin
    data[2, 3] = -1
    grid = OccupancyGrid(data, resolution=0.5, origin=np.array([10.0, 20.0, 0.0]))
    image, width, height = drawing.occupancy_texture(grid)
    assert image.shape == (3, 4, 3) and (width, height) == (2.0, 1.5)
    # viser puts image row 0 at the -y edge, which is where the grid's row 0 (the origin) is: no flip
    np.testing.assert_array_equal(image[0, 0], [20, 20, 28])
    np.testing.assert_array_equal(image[2, 3], drawing.UNKNOWN_RGB)
    np.testing.assert_array_equal(image[1, 1], drawing.FREE_RGB.astype(np.uint8))
    position, wxyz = drawing.grid_center_pose(grid, width, height)
    np.testing.assert_allclose(position, [11.0, 20.75, 0.0])
    np.testing.assert_allclose(wxyz, [1, 0, 0, 0])


def test_grid_center_pose_rotates_the_half_extent_with_the_origin_yaw():
    grid = OccupancyGrid(np.zeros((2, 4), np.int8), resolution=1.0, origin=np.array([0.0, 0.0, math.pi / 2]))
    position, wxyz = drawing.grid_center_pose(grid, 4.0, 2.0)
    # the grid's +x (columns, 4 m) points along world +y; its +y (rows, 2 m) along world -x
    np.testing.assert_allclose(position, [-1.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(wxyz, drawing.wxyz_from_yaw(math.pi / 2))


def test_likelihood_image_colours_the_estimators_field_and_keeps_block_maxima():
    field = np.array([[1.0, 0.5, 0.0, 0.25]], dtype=np.float32)
    image, width, height = drawing.likelihood_image(field, resolution=0.1)
    assert (width, height) == (0.4, 0.1)
    # alpha = 200 * field: opaque red where a beam endpoint scores best, transparent where it scores nothing
    np.testing.assert_array_equal(image[0, :, 3], [200, 100, 0, 50])
    np.testing.assert_array_equal(image[0, :, 1], [0, 60, 120, 90])
    # a 4000-cell-wide field shrinks by 2 to fit 2048 px; a lone 1.0 survives as its block's maximum
    wide = np.zeros((1, 4000), dtype=np.float32)
    wide[0, 3001] = 1.0
    reduced, width, _ = drawing.likelihood_image(wide, resolution=0.05)
    assert reduced.shape[:2] == (1, 2000) and width == 200.0 and reduced[0, 1500, 3] == 200


def test_the_likelihood_layer_draws_the_estimators_own_field(tmp_path_factory):
    from prism_loc.laser2d.localizer import Laser2dLocalizer
    from prism_loc.laser2d.params import Laser2dParams

    data = np.zeros((1, 11), dtype=np.int8)
    data[0, 0] = 100
    grid = OccupancyGrid(data, resolution=0.1, origin=np.zeros(3))
    field = Laser2dLocalizer(Laser2dParams(sigma_hit=0.2), grid).measurement_field()
    # cell 2 is 0.2 m (one sigma_hit) from the wall: exp(-1/2); cell 10 is 1 m = 5 sigma: exp(-12.5)
    np.testing.assert_allclose(field[0, [0, 2, 10]], [1.0, np.exp(-0.5), np.exp(-12.5)], rtol=1e-6)
    assert Laser2dLocalizer(Laser2dParams(laser_model_type="beam"), grid).measurement_field() is None


def test_click_ray_meets_the_ground_or_misses_it():
    # from (1, 2, 10) along (0, 0.6, -0.8): z reaches 0 after t = 12.5, at y = 2 + 7.5
    np.testing.assert_allclose(drawing.ray_ground_point([1, 2, 10], [0, 0.6, -0.8]), [1.0, 9.5])
    assert drawing.ray_ground_point([0, 0, 10], [0, 0.6, 0.8]) is None  # points up
    assert drawing.ray_ground_point([0, 0, 10], [1, 0, 0]) is None  # parallel


def test_pose_from_clicks_faces_the_second_click():
    np.testing.assert_allclose(drawing.pose_from_clicks([1, 1], [1, 3]), [1, 1, math.pi / 2])
    np.testing.assert_allclose(drawing.pose_from_clicks([1, 1], [0, 0]), [1, 1, -3 * math.pi / 4])
    np.testing.assert_allclose(drawing.pose_from_clicks([1, 1], [1, 1]), [1, 1, 0.0])


def test_errors_against_reference_interpolate_and_never_extrapolate():
    reference = np.array([[0.0, 0.0, 0.0, 3.0], [2.0, 2.0, 0.0, -3.0]])  # yaw crosses pi: unwrapped
    history = {
        "t": np.array([1.0, 3.0]),
        "x": np.array([1.0, 0.0]),
        "y": np.array([0.5, 0.0]),
        "yaw": np.array([math.pi, 0.0]),
    }
    errors = errors_against_reference(history, reference)
    # at t = 1 the reference is (1, 0) and its yaw half way from 3 to 2 pi - 3 (-3 unwrapped): exactly pi
    assert math.isclose(errors["position_error"][0], 0.5)
    assert errors["yaw_error"][0] < 1e-3
    assert np.isnan(errors["position_error"][1]) and np.isnan(errors["yaw_error"][1])


def test_a_drag_ends_where_the_cameras_ray_through_its_end_meets_the_ground():
    from app.studio.seed_tool import drag_pose

    # camera at (0, 0, 10); the drag's end (2, 1, 5) lies half way down: the ray meets z = 0 at (4, 2)
    pose = drag_pose(np.array([1.0, 1.0]), np.array([2.0, 1.0, 5.0]), np.array([0.0, 0.0, 10.0]))
    np.testing.assert_allclose(pose, [1.0, 1.0, math.atan2(1.0, 3.0)])
    assert drag_pose(np.array([1.0, 1.0]), np.array([2.0, 1.0, 12.0]), np.array([0.0, 0.0, 10.0])) is None
