"""Sensor models on hand-made grids: golden likelihoods, beam selection, beam skipping, ray casting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_loc.geometry import compose
from prism_loc.laser2d.beam_model import BeamModel, RayCaster
from prism_loc.laser2d.deskew import deskew_beams
from prism_loc.laser2d.likelihood_field import (
    LikelihoodFieldModel,
    LikelihoodFieldProbModel,
    obstacle_distance,
    surface_cells,
)
from prism_loc.laser2d.models import make_sensor_model
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.laser2d.scan import ScanBeams, evenly_spaced, select_beams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan
from prism_loc.sim.layout import build_layout
from prism_loc.sim.lidar import LidarModel, true_ranges


def five_by_five() -> OccupancyGrid:
    """1 m cells, origin at (0, 0), one occupied cell at row 2, column 2 (centre (2.5, 2.5))."""
    data = np.zeros((5, 5), dtype=np.int8)
    data[2, 2] = 100
    return OccupancyGrid(data, 1.0, np.zeros(3))


def beams(ranges, bearings, range_max=10.0) -> ScanBeams:
    return ScanBeams(np.array(ranges, float), np.array(bearings, float), range_max, 0.0, len(ranges), 0)


# From the laser at (0.5, 2.5) facing +x, four beams end:
#   2 m at 0      -> (2.5, 2.5), the occupied cell:            d = 0
#   1 m at pi/2   -> (0.5, 3.5), cell (3, 0): d = sqrt(5), capped at max_dist 2
#   1 m at pi     -> (-0.5, 2.5), off the map: scored at max_dist 2 (nav2)
#   1 m at 0      -> (1.5, 2.5), cell (2, 1):                  d = 1
# With z_hit = z_rand = 0.5, sigma = 1 m, range_max = 10 m: pz = 0.5 exp(-d^2 / 2) + 0.05, so
#   pz(0) = 0.55, pz(2) = 0.5 e^-2 + 0.05 = 0.117668, pz(1) = 0.5 e^-0.5 + 0.05 = 0.353265.
# likelihood_field:      p = 1 + 0.55^3 + 2 * 0.117668^3 + 0.353265^3 = 1.213720, log p = 0.193690
# likelihood_field_prob: log p = ln 0.55 + 2 ln 0.117668 + ln 0.353265 = -5.918155
# The second pose, (2.5, 0.5) facing +y, sees the same scene turned by 90 degrees: the same numbers.
POSES = np.array([[0.5, 2.5, 0.0], [2.5, 0.5, np.pi / 2]])
GOLDEN = beams([2.0, 1.0, 1.0, 1.0], [0.0, np.pi / 2, np.pi, 0.0])


def test_likelihood_field_matches_the_hand_derived_number():
    model = LikelihoodFieldModel(five_by_five(), z_hit=0.5, z_rand=0.5, sigma_hit=1.0, max_dist=2.0)
    np.testing.assert_allclose(model.log_likelihood(POSES, GOLDEN), [0.193690, 0.193690], atol=2e-6)


def test_likelihood_field_prob_matches_the_hand_derived_number():
    model = LikelihoodFieldProbModel(five_by_five(), z_hit=0.5, z_rand=0.5, sigma_hit=1.0, max_dist=2.0)
    np.testing.assert_allclose(model.log_likelihood(POSES, GOLDEN), [-5.918155, -5.918155], atol=2e-5)


def test_distance_map_is_capped_euclidean():
    d = obstacle_distance(five_by_five(), max_dist=2.0)
    assert d[2, 2] == 0.0 and d[2, 1] == 1.0 and d[1, 1] == pytest.approx(math.sqrt(2))
    assert d[0, 0] == 2.0  # sqrt(8) capped


def thick_wall() -> OccupancyGrid:
    """1 m cells, 1 row x 8 columns: free 0-3, a wall 3 cells thick at columns 4-6, unknown at column 7."""
    return OccupancyGrid(np.array([[0, 0, 0, 0, 100, 100, 100, -1]], dtype=np.int8), 1.0, np.zeros(3))


def test_surface_cells_face_free_space():
    # Column 4 faces the free cell 3; columns 5 and 6 are inside the wall (6 faces only unknown).
    np.testing.assert_array_equal(surface_cells(thick_wall()), [[0, 0, 0, 0, 1, 0, 0, 0]])
    # A wall drawn inside unknown space, touching no free cell, keeps every cell: nothing the map shows is lost.
    island = OccupancyGrid(np.array([[0, 100, -1, 100, 100, -1]], dtype=np.int8), 1.0, np.zeros(3))
    np.testing.assert_array_equal(surface_cells(island), [[0, 1, 0, 1, 1, 0]])


def test_distance_to_surfaces_counts_the_depth_inside_a_wall():
    # nav2: 0 anywhere in the wall. To the face at column 4: 1 and 2 m deep at columns 5 and 6, 3 m at 7.
    np.testing.assert_array_equal(obstacle_distance(thick_wall(), 5.0)[0], [4, 3, 2, 1, 0, 0, 0, 1])
    np.testing.assert_array_equal(obstacle_distance(thick_wall(), 5.0, surfaces_only=True)[0], [4, 3, 2, 1, 0, 1, 2, 3])


def test_an_endpoint_inside_a_thick_wall_scores_as_low_as_one_short_of_it():
    # From the laser at (0.5, 0.5) facing +x the face is 4 m away (the centre of its cell 4.5 m). A reading 1 m long
    # ends at column 5 (inside) and one 1 m short at column 3 (in front): with surfaces both are 1 m off, with nav2's
    # field the long one scores as a hit.
    pose = np.array([[0.5, 0.5, 0.0]])
    long, short = beams([5.0], [0.0]), beams([3.0], [0.0])
    for surfaces in (True, False):
        model = LikelihoodFieldProbModel(thick_wall(), 0.5, 0.5, 1.0, 5.0, surfaces_only=surfaces)
        long_score, short_score = model.log_likelihood(pose, long)[0], model.log_likelihood(pose, short)[0]
        assert long_score == pytest.approx(short_score if surfaces else math.log(0.55), abs=1e-6)


@pytest.mark.parametrize("from_end_wall", [3.0, 5.0, 8.0])
def test_a_scan_down_a_corridor_fits_best_where_it_was_taken(from_end_wall):
    # simulate2d's 36 m corridor (layout seed of `simulate2d --seed 2`): from `from_end_wall` m east of its west end,
    # facing east, the only walls that say where along the corridor are the west end wall and the doors. An exact,
    # static 720-beam scan scored at poses shifted along the corridor by +-0.1 m; the likelihood-weighted mean shift
    # is where a cloud spread along the corridor settles. Measured: within 1 mm of the truth with the defaults (the
    # field measured to faces), 10-26 mm into the end wall with nav2's field, which scores the inside of the 3-cell
    # wall as a hit.
    building = build_layout("corridor", np.random.default_rng(np.random.SeedSequence(2).spawn(5)[0]))
    grid = building.grid
    r0, c0, r1, _ = building.corridor
    pose = grid.origin + np.array([c0 * grid.resolution + from_end_wall, 0.5 * (r0 + r1) * grid.resolution + 0.1, 0.0])
    lidar = LidarModel()
    ranges = true_ranges(grid, np.tile(pose, (1, lidar.beams, 1)), lidar)[0]
    valid = np.flatnonzero(np.isfinite(ranges))
    chosen = valid[evenly_spaced(len(valid), 240)]
    scan = ScanBeams(ranges[chosen], lidar.beam_angles()[chosen], lidar.range_max, lidar.range_min, len(valid), 0)
    shifts = np.linspace(-0.1, 0.1, 201)
    poses = pose + shifts[:, None] * np.array([1.0, 0.0, 0.0])

    def settles(params: Laser2dParams) -> float:
        log_p = make_sensor_model(params, grid).log_likelihood(poses, scan)
        p = np.exp(log_p - log_p.max())
        return float(np.sum(p * shifts) / np.sum(p))

    assert abs(settles(Laser2dParams())) < 0.003
    # nav2's field at the sharpness this was measured with (importance_factor 0.2): the flatter likelihood of the
    # defaults' 0.05 shows the same pull into the wall as 3-11 mm over this +-0.1 m window
    assert settles(Laser2dParams(field_from_surfaces=False, importance_factor=0.2)) < -0.008


def test_beam_skipping_drops_beams_the_particles_disagree_with_once_converged():
    model = LikelihoodFieldProbModel(
        five_by_five(), 0.5, 0.5, 1.0, 2.0, do_beamskip=True, beam_skip_distance=0.5, beam_skip_threshold=0.3
    )
    pose = POSES[:1]
    # Beam 1 ends on the obstacle (agrees), beam 2 one cell short (d = 1 >= 0.5: disagrees for every particle).
    two = beams([2.0, 1.0], [0.0, 0.0])
    assert model.log_likelihood(pose, two, converged=False)[0] == pytest.approx(
        math.log(0.55) + math.log(0.353265), abs=1e-5
    )
    assert model.log_likelihood(pose, two, converged=True)[0] == pytest.approx(math.log(0.55), abs=1e-5)
    assert model.last_skipped_beams == 1
    # Both beams disagree: 2 skipped >= 0.9 * 2, so nav2 suspects a wrong convergence and integrates them all.
    both_off = beams([1.0, 1.0], [0.0, np.pi / 2])
    assert model.log_likelihood(pose, both_off, converged=True)[0] == pytest.approx(
        math.log(0.353265) + math.log(0.117668), abs=1e-5
    )
    assert model.last_skip_fell_back


def _scan(ranges, range_min=0.1, range_max=12.0) -> LaserScan:
    r = np.array(ranges, dtype=np.float32)
    return LaserScan(
        0.0, "laser", 0.0, 0.1 * (len(r) - 1), 0.1, 0.0, 0.1, range_min, range_max, r, np.zeros(0, np.float32)
    )


RAW = [np.nan, 0.05, 1.0, np.inf, 12.0, 3.0, 4.0, 5.0, 6.0, 7.0]


def test_max_beams_are_taken_evenly_from_the_valid_returns():
    # Valid: indices 2, 5, 6, 7, 8, 9 (NaN, below range_min, inf and == range_max dropped). 3 of 6 evenly: 0, 2, 5.
    selected = select_beams(_scan(RAW), max_beams=3, laser_min_range=-1.0, laser_max_range=-1.0)
    np.testing.assert_allclose(selected.ranges, [1.0, 4.0, 7.0])
    np.testing.assert_allclose(selected.bearings, [0.2, 0.6, 0.9])
    assert (selected.valid_count, selected.skipped_invalid) == (6, 4)
    # laser_max_range 5.5 narrows the scan's 12 m: valid 1, 3, 4, 5; 3 of 4 evenly: 0, 1, 3.
    narrowed = select_beams(_scan(RAW), max_beams=3, laser_min_range=-1.0, laser_max_range=5.5)
    np.testing.assert_allclose(narrowed.ranges, [1.0, 3.0, 5.0])
    assert narrowed.range_max == 5.5
    np.testing.assert_array_equal(evenly_spaced(5, 10), np.arange(5))


def test_beam_model_keeps_max_range_readings_as_range_max():
    selected = select_beams(_scan(RAW), max_beams=100, laser_min_range=-1.0, laser_max_range=-1.0, keep_max_range=True)
    np.testing.assert_allclose(selected.ranges, [1.0, 12.0, 12.0, 3.0, 4.0, 5.0, 6.0, 7.0])


def _corridor() -> OccupancyGrid:
    """4 m x 4 m at 0.1 m: a wall filling column 30 (x in [3.0, 3.1)), unknown cells in row 35 and above."""
    data = np.zeros((40, 40), dtype=np.int8)
    data[:, 30] = 100
    data[35:, :] = -1
    return OccupancyGrid(data, 0.1, np.zeros(3))


def test_ray_caster_stops_at_walls_unknown_cells_and_the_map_edge_within_half_a_cell():
    caster = RayCaster(_corridor())
    laser = np.array([[1.05, 2.05, 0.0]])
    got = caster.cast(laser, np.array([0.0, np.pi / 2, np.pi, -np.pi / 2]), range_max=10.0)[0]
    # Wall face at x = 3.0: 1.95 m; unknown from y = 3.5: 1.45 m; map edges x = 0 and y = 0: 1.05 m and 2.05 m.
    expected = np.array([1.95, 1.45, 1.05, 2.05])
    assert np.all(got >= expected - 1e-6) and np.all(got < expected + 0.05 + 1e-6), got
    # Short of any obstacle the ray ends at range_max.
    assert caster.cast(laser, np.array([0.0]), range_max=1.0)[0, 0] == 1.0


def test_beam_model_prefers_the_pose_the_scan_was_taken_from():
    grid = _corridor()
    caster = RayCaster(grid)
    truth = np.array([[1.05, 2.05, 0.0]])
    bearings = np.linspace(-np.pi, np.pi, 36, endpoint=False)
    ranges = caster.cast(truth, bearings, 10.0)[0]
    model = BeamModel(grid, z_hit=0.5, z_short=0.05, z_max=0.05, z_rand=0.5, sigma_hit=0.2, lambda_short=0.1)
    poses = np.array([[1.05, 2.05, 0.0], [1.35, 2.05, 0.0], [1.05, 2.05, 0.3]])
    scores = model.log_likelihood(poses, ScanBeams(ranges, bearings, 10.0, 0.0, 36, 0))
    # At the truth every beam has z = z*: pz = 0.5 + 0.05 (no z_short: z < z* is false), p = 1 + 36 * 0.55^3.
    assert scores[0] == pytest.approx(math.log(1 + 36 * 0.55**3), abs=1e-9)
    assert scores[0] > scores[1] and scores[0] > scores[2]


def test_importance_factor_scales_the_log_likelihood():
    model = LikelihoodFieldProbModel(five_by_five(), 0.5, 0.5, 1.0, 2.0, importance_factor=0.2)
    np.testing.assert_allclose(model.log_likelihood(POSES, GOLDEN), [0.2 * -5.918155] * 2, atol=1e-5)


def test_deskew_moves_each_beam_to_the_pose_at_the_stamp():
    # A 1 ms time increment: beam i is taken i ms after the stamp. The base turns at 2 rad/s and drives 1 m/s ahead.
    # Turning only: the beam at bearing b, taken tau later, looks along b + 2 tau in the base frame at the stamp.
    raw = ScanBeams(np.full(3, 2.0), np.array([0.0, 0.5, 1.0]), 10.0, 0.0, 3, 0, indices=np.array([0, 50, 100]))
    turned = deskew_beams(raw, np.zeros(3), np.array([0.0, 0.0, 2.0]), 0.001)
    np.testing.assert_allclose(turned.bearings, [0.0, 0.5 + 0.1, 1.0 + 0.2], atol=1e-12)
    np.testing.assert_allclose(turned.ranges, 2.0, atol=1e-12)
    # Driving only, laser mounted backwards at x = 0.2: the beam at bearing 0 (pointing backwards), taken 0.1 s late,
    # ended 2 m behind a laser that had moved 0.1 m ahead since the stamp: 1.9 m behind where it was then.
    back = ScanBeams(np.array([2.0]), np.array([0.0]), 10.0, 0.0, 1, 0, indices=np.array([100]))
    moved = deskew_beams(back, np.array([0.2, 0.0, np.pi]), np.array([1.0, 0.0, 0.0]), 0.001)
    np.testing.assert_allclose([moved.ranges[0], moved.bearings[0]], [1.9, 0.0], atol=1e-12)


def test_deskew_is_the_three_planar_compositions_bit_for_bit():
    # deskew_beams writes out laser (+) endpoint, motion (+) that, inverse(laser) (+) that term by term: the same
    # bits as geometry.compose on (B, 3) arrays, for random mounts (mirrored and not), velocities and scans.
    from prism_loc.geometry import inverse

    rng = np.random.default_rng(4)
    for _ in range(20):
        b = int(rng.integers(1, 400))
        indices = np.sort(rng.choice(1000, b, replace=False))
        raw = ScanBeams(rng.uniform(0.1, 30.0, b), rng.uniform(-np.pi, np.pi, b), 30.0, 0.0, b, 0, indices=indices)
        mount = np.array([rng.normal(0, 0.3), rng.normal(0, 0.3), rng.uniform(-4, 4)])
        velocity, dt = rng.normal(0, 1.0, 3), float(rng.choice([1e-4, -1e-4, 2.5e-5]))
        points = np.column_stack([raw.points(), np.zeros(b)])
        motion = velocity[None, :] * (indices * dt)[:, None]
        now = compose(inverse(mount), compose(motion, compose(mount, points)))
        got = deskew_beams(raw, mount, velocity, dt)
        assert got.ranges.tobytes() == np.hypot(now[:, 0], now[:, 1]).tobytes()
        assert got.bearings.tobytes() == np.arctan2(now[:, 1], now[:, 0]).tobytes()


def test_a_map_origin_with_yaw_gives_the_same_likelihoods():
    # The 5 x 5 map placed at (10, -3) turned by 90 degrees: poses expressed in the map frame through that origin.
    grid = five_by_five()
    origin = np.array([10.0, -3.0, np.pi / 2])
    turned = OccupancyGrid(grid.data, grid.resolution, origin)
    model = LikelihoodFieldModel(turned, z_hit=0.5, z_rand=0.5, sigma_hit=1.0, max_dist=2.0)
    np.testing.assert_allclose(model.log_likelihood(compose(origin, POSES), GOLDEN), [0.193690] * 2, atol=2e-6)


def _nav2_reference(grid, distance, max_dist, poses, ranges, bearings, range_max, combine):
    """nav2's per-particle, per-beam loop (likelihood_field_model.cpp), written out in plain Python."""
    out = []
    for x, y, yaw in poses:
        p = 1.0 if combine == "cubes" else 0.0
        for r, b in zip(ranges, bearings, strict=True):
            hx, hy = x + r * math.cos(yaw + b), y + r * math.sin(yaw + b)
            col = math.floor((hx - grid.origin[0]) / grid.resolution)
            row = math.floor((hy - grid.origin[1]) / grid.resolution)
            on_map = 0 <= row < grid.height and 0 <= col < grid.width
            z = distance[row, col] if on_map else max_dist
            pz = 0.5 * math.exp(-(z * z) / (2 * 0.2**2)) + 0.5 / range_max
            p = p + pz**3 if combine == "cubes" else p + math.log(pz)
        out.append(math.log(p) if combine == "cubes" else p)
    return np.array(out)


def test_vectorised_models_agree_with_nav2_s_loop_on_a_random_map():
    rng = np.random.default_rng(7)
    data = np.where(rng.random((30, 40)) < 0.08, 100, 0).astype(np.int8)
    grid = OccupancyGrid(data, 0.1, np.array([-1.0, 2.0, 0.0]))
    # Poses over the map and a margin around it, so some endpoints fall off the map.
    poses = np.column_stack([rng.uniform(-1.5, 3.5, 200), rng.uniform(1.5, 5.5, 200), rng.uniform(-np.pi, np.pi, 200)])
    scan = beams(rng.uniform(0.1, 3.0, 30), np.linspace(-np.pi, np.pi, 30, endpoint=False), range_max=8.0)
    distance = obstacle_distance(grid, 1.0).astype(np.float64)
    for model, combine in [
        (LikelihoodFieldModel(grid, 0.5, 0.5, 0.2, 1.0), "cubes"),
        (LikelihoodFieldProbModel(grid, 0.5, 0.5, 0.2, 1.0), "logs"),
    ]:
        expected = _nav2_reference(grid, distance, 1.0, poses, scan.ranges, scan.bearings, 8.0, combine)
        # float32 tables and coordinates: 1e-6 relative per beam.
        np.testing.assert_allclose(model.log_likelihood(poses, scan), expected, rtol=1e-5, atol=1e-5)


def test_laser_mount_follows_a_changed_mount_and_returns_a_copy():
    # laser_mount keeps the mount of each looked-up transform: a changed mount must give the new pose, and a caller
    # writing into the returned pose must not change the next answer.
    from prism_loc.geometry import quaternion_from_yaw
    from prism_loc.laser2d.scan import laser_mount
    from prism_loc.messages import Transform
    from prism_loc.tf_buffer import TfBuffer

    tf = TfBuffer()
    tf.add(Transform(0.0, "base_link", "laser", np.array([0.2, 0.0, 0.1]), quaternion_from_yaw(0.5)), static=True)
    first, mirrored = laser_mount(tf, "base_link", "laser", 1.0, 0.0)
    first[:] = 99.0
    again, _ = laser_mount(tf, "base_link", "laser", 2.0, 0.0)
    np.testing.assert_allclose(again, [0.2, 0.0, 0.5], atol=1e-15)
    assert not mirrored
    upside_down = np.array([1.0, 0.0, 0.0, 0.0])  # x turned by pi: yaw 0, z down
    tf.add(Transform(0.0, "base_link", "laser", np.array([-0.1, 0.3, 0.1]), upside_down), static=True)
    turned, mirrored = laser_mount(tf, "base_link", "laser", 3.0, 0.0)
    np.testing.assert_allclose(turned, [-0.1, 0.3, 0.0], atol=1e-15)
    assert mirrored


def test_cell_of_one_point_is_world_to_cell_and_pose_problem_names_each_case():
    # map_checks.cell_of mirrors OccupancyGrid.world_to_cell on Python floats: the same cells for points all over a
    # map with a turned origin, cell borders included; pose_problem then reads outside / unknown / occupied / free.
    from prism_loc.laser2d.map_checks import cell_of, pose_problem

    rng = np.random.default_rng(9)
    data = np.zeros((40, 60), dtype=np.int8)
    data[10, 20], data[30, 50] = 100, -1
    grid = OccupancyGrid(data, 0.05, np.array([-1.3, 2.2, 0.7]))
    points = rng.uniform(-5.0, 5.0, (20000, 2))
    points[:100] = grid.cell_to_world(rng.integers(0, 40, (100, 2))) + 0.025  # near cell borders
    cells = grid.world_to_cell(points)
    assert [cell_of(grid, x, y) for x, y in points.tolist()] == [tuple(rc) for rc in cells.tolist()]
    occupied, unknown = grid.cell_to_world(np.array([[10, 20], [30, 50]]))
    assert "occupied cell" in pose_problem(grid, np.array([*occupied, 0.0]))
    assert "unknown space" in pose_problem(grid, np.array([*unknown, 0.0]))
    assert "outside the map" in pose_problem(grid, np.array([100.0, 0.0, 0.0]))
    assert "outside the map" in pose_problem(grid, np.array([np.nan, 0.0, 0.0]))
    assert pose_problem(grid, np.array([*grid.cell_to_world(np.array([5, 5])), 0.0])) == ""
