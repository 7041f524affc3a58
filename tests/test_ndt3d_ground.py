"""The ground grid: heights and attitudes on a synthetic slope, holes filled, walls ignored, random poses on it."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.ndt3d.ground import GroundGrid, GroundSampler


def _slope(rng, n=20000, size=10.0):
    xy = rng.uniform(0.0, size, (n, 2))
    return np.column_stack([xy, 0.1 * xy[:, 0]])  # z = 0.1 x: uphill towards +x


def test_tilted_plane_gives_height_and_rep103_attitude():
    ground = GroundGrid.build(_slope(np.random.default_rng(0)), cell_size=0.5)
    xy = np.array([[3.3, 4.1], [5.0, 5.0], [7.7, 2.2], [2.0, 8.0]])
    yaw = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    z, roll, pitch = ground.ground_at(xy, yaw)
    np.testing.assert_allclose(z, 0.1 * xy[:, 0], atol=2e-3)
    a = np.arctan(0.1)  # 0.0997 rad
    # heading +x faces uphill: nose up, which is a negative pitch about +y (REP-103), no roll
    # heading +y: uphill is on the right (-y of the base), the left side low: negative roll; heading -y: the mirror
    np.testing.assert_allclose(roll, [0.0, -a, 0.0, a], atol=1e-3)
    np.testing.assert_allclose(pitch, [-a, 0.0, a, 0.0], atol=1e-3)


def test_attitude_matches_the_normal_for_any_heading():
    # R = Rz(yaw) Ry(pitch) Rx(roll) must carry the base's z axis onto the ground normal (-0.1, 0, 1) / norm
    ground = GroundGrid.build(_slope(np.random.default_rng(1)), cell_size=1.0)
    yaw = np.linspace(-3.0, 3.0, 13)
    _, roll, pitch = ground.ground_at(np.full((13, 2), 5.0), yaw)
    z_axis = np.stack(
        [
            np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
            np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
            np.cos(pitch) * np.cos(roll),
        ],
        axis=1,
    )
    np.testing.assert_allclose(z_axis, np.tile([-0.1, 0.0, 1.0] / np.hypot(0.1, 1.0), (13, 1)), atol=1e-3)


def test_holes_take_the_neighbours_plane_and_walls_do_not_lift_the_ground():
    rng = np.random.default_rng(2)
    pts = _slope(rng)
    hole = (np.abs(pts[:, 0] - 5.0) < 1.5) & (np.abs(pts[:, 1] - 5.0) < 1.5)  # a 3 m x 3 m gap, no points
    pts = pts[~hole]
    wall = np.column_stack([rng.uniform(0, 10, 4000), np.full(4000, 9.9), rng.uniform(0, 3, 4000)])
    wall[:, 2] += 0.1 * wall[:, 0]  # a wall standing on the slope at y = 9.9
    ground = GroundGrid.build(np.vstack([pts, wall]), cell_size=0.5)
    assert not ground.measured[10, 10]  # the cell at (5.25, 5.25) had no points
    z, _, pitch = ground.ground_at(np.array([[5.0, 5.0], [4.1, 5.9], [6.0, 9.95]]), np.zeros(3))
    # filled from the fitted planes around it: the slope continues through the gap
    np.testing.assert_allclose(z, [0.5, 0.41, 0.6], atol=0.01)
    np.testing.assert_allclose(pitch[:2], -np.arctan(0.1), atol=5e-3)
    # the wall's foot (its points within the 0.15 m band of the floor) tilts its cell's plane by ~0.01 rad (0.6 deg)
    assert abs(pitch[2] + np.arctan(0.1)) < 0.015
    assert not ground.traversable[19, 12]  # the wall's cell: map points 0.3-1.5 m above the ground


def test_a_stray_point_under_the_floor_does_not_set_the_ground():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 4.0, (4000, 2))
    pts = np.column_stack([xy, rng.normal(0.0, 0.005, 4000)])
    pts = np.vstack([pts, [[1.2, 1.2, -0.8]]])  # one reflection 0.8 m below the floor
    z, _, _ = GroundGrid.build(pts, cell_size=0.5).ground_at(np.array([[1.2, 1.2]]), np.zeros(1))
    assert abs(z[0]) < 0.01


def test_ground_sampler_draws_traversable_cells_only():
    rng = np.random.default_rng(4)
    pts = _slope(rng)
    pillar = np.column_stack([rng.uniform(2, 3, 3000), rng.uniform(2, 3, 3000), rng.uniform(0, 2, 3000)])
    pillar[:, 2] += 0.1 * pillar[:, 0]
    ground = GroundGrid.build(np.vstack([pts, pillar]), cell_size=0.5)
    sampler = GroundSampler(ground)
    poses = sampler(5000, np.random.default_rng(5))
    assert poses.shape == (5000, 3)
    assert np.all((poses[:, :2] >= 0.0) & (poses[:, :2] <= 10.0))
    inside_pillar = np.all((poses[:, :2] > 2.0) & (poses[:, :2] < 3.0), axis=1)
    assert not inside_pillar.any()
    assert np.all(np.abs(poses[:, 2]) <= np.pi)
    np.testing.assert_array_equal(poses, sampler(5000, np.random.default_rng(5)))  # same seed, same poses


def test_empty_map_is_a_user_error():
    from prism_loc.errors import UserError

    with pytest.raises(UserError, match="no finite points"):
        GroundGrid.build(np.full((3, 3), np.nan), cell_size=0.5)


def test_height_at_is_the_plane_under_each_point():
    ground = GroundGrid.build(_slope(np.random.default_rng(3)), cell_size=0.5)
    xy = np.array([[3.3, 4.1], [7.7, 2.2]])
    np.testing.assert_allclose(ground.height_at(xy), ground.ground_at(xy, np.zeros(2))[0])
    np.testing.assert_allclose(ground.height_at(xy), 0.1 * xy[:, 0], atol=2e-3)


def _prepare(points, clearance, above_ground):
    from prism_loc.messages import PointCloud
    from prism_loc.ndt3d.scan import prepare_cloud

    cloud = PointCloud(stamp=0.0, frame_id="lidar", xyz=points.astype(np.float32))
    return prepare_cloud(
        cloud, (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])), min_range=0.0, max_range=100.0, min_height=-100.0,
        max_height=100.0, leaf_size=0.3, max_points=600, rng=np.random.default_rng(0), motion=None,
        above_ground=above_ground, ground_clearance=clearance,
    )  # fmt: skip


def test_ground_points_are_left_out_of_the_score_before_the_draw():
    # A 10 x 10 m floor at z = 0 (1 point per 0.4 m cell: 625 voxels) and a wall x = 5, 0.5 .. 3 m high (150 voxels)
    g = np.arange(0.0, 10.0, 0.4)
    floor = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    floor = np.column_stack([floor, np.zeros(len(floor))])
    y, z = np.meshgrid(np.arange(0.0, 10.0, 0.4), np.arange(0.5, 3.0, 0.4))
    wall = np.column_stack([np.full(y.size, 5.05), y.ravel(), z.ravel()])
    points = np.concatenate([floor, wall])

    def height(p):
        return p[:, 2]  # the ground is z = 0

    split = _prepare(points, 0.3, height)
    assert split.downsampled == len(points) and split.ground_left_out == len(floor)
    assert len(split.points) == len(wall) and np.all(split.points[:, 2] >= 0.5)  # 150 < 600: all of the wall
    every = _prepare(points, 0.0, height)  # 0 m: every point scored, as before the split
    assert every.ground_left_out == 0 and len(every.points) == 600
    # fewer than MIN_STRUCTURE_POINTS (20) above the ground: an open field, every point scored
    few = _prepare(np.concatenate([floor, wall[:10]]), 0.3, height)
    assert few.ground_left_out == 0 and len(few.points) == 600


def test_height_kernel_gives_numpys_doubles_on_and_off_the_grid():
    pytest.importorskip("numba", reason="numba is optional; without it height_at runs numpy only")
    from prism_loc.ndt3d import ground as ground_module

    rng = np.random.default_rng(7)
    pts = _slope(rng)
    pts[:, 2] += rng.normal(0.0, 0.02, len(pts))  # bumpy: every cell its own slope
    ground = GroundGrid.build(np.r_[pts, [[20.0, 20.0, 0.0]]], cell_size=0.5)  # holes up to (20, 20): filled
    flat = GroundGrid.build(np.column_stack([pts[:, :2], np.zeros(len(pts))]), cell_size=0.5)  # slopes of +-0
    faces = np.stack(np.meshgrid(np.arange(-1.0, 21.0, 0.5), np.arange(-1.0, 21.0, 0.5)), axis=-1).reshape(-1, 2)
    xy = np.r_[rng.uniform(-5.0, 25.0, (20000, 2)), faces, faces + 1e-12, faces - 1e-12]  # off the grid, on faces
    yaw = rng.uniform(-np.pi, np.pi, len(xy))
    for grid in (ground, flat):
        fast = grid.height_at(xy), *grid.ground_at(xy, yaw)
        previous = ground_module.use_numba(False)
        try:
            reference = grid.height_at(xy), *grid.ground_at(xy, yaw)
        finally:
            ground_module.use_numba(previous)
        for got, expected in zip(fast, reference, strict=True):  # z, then ground_at's z, roll, pitch
            np.testing.assert_array_equal(got, expected)
            np.testing.assert_array_equal(np.signbit(got), np.signbit(expected))  # zeros of the same sign too
    assert np.ptp(ground.slope[..., 0]) > 0.05 and not ground.measured.all()  # bumpy slopes and filled holes
    assert (flat.height_at(xy) == 0.0).mean() > 0.5  # the flat grid's zeros: the sign case is exercised
