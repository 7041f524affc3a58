"""Laser2dLocalizer behaviour on a hand-built world: gating, forced updates, TF mounts, snapshots, frames."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from prism_loc.geometry import compose, inverse, quaternion_from_yaw, transform_points, wrap_angle
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams
from prism_loc.laser2d.likelihood_field import obstacle_distance
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan, Odometry, PointCloud, Transform

RES = 0.05  # m
MAP_TO_ODOM = np.array([1.0, -0.5, 0.3])  # the true map -> odom, so odom poses differ from map poses
MOUNT = np.array([0.2, 0.0, np.pi])  # a laser looking backwards, as a yaw = pi static transform
START = np.array([3.6, 1.6, 1.0])  # a 12-step arc from here keeps >= 1 m from every wall


def world() -> OccupancyGrid:
    """8 m x 6 m: outer walls, an inner wall with a gap, two boxes (asymmetric, so the pose is unique)."""
    data = np.zeros((120, 160), dtype=np.int8)
    data[[0, -1], :] = 100
    data[:, [0, -1]] = 100
    data[40:120, 100] = 100
    data[20:30, 30:45] = 100
    data[70:78, 120:150] = 100
    return OccupancyGrid(data, RES, np.zeros(3))


def ray_cast(grid: OccupancyGrid, laser_pose: np.ndarray, angles: np.ndarray, range_max: float) -> np.ndarray:
    """Ranges to the first occupied cell, marching every 5 mm along all beams at once (the test's own caster)."""
    steps = np.arange(0.0, range_max, 0.005)
    heading = laser_pose[2] + angles
    x = laser_pose[0] + np.cos(heading)[:, None] * steps
    y = laser_pose[1] + np.sin(heading)[:, None] * steps
    rc = grid.world_to_cell(np.stack([x, y], axis=-1))
    inside = grid.contains(rc)
    hit = np.zeros_like(inside)
    hit[inside] = grid.occupied[rc[..., 0][inside], rc[..., 1][inside]]
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(steps) - 1)
    return np.where(hit.any(axis=1), steps[first], np.inf)


class Drive:
    """Feeds one localizer the TF, odometry and scans of a robot at known map poses."""

    def __init__(self, loc: Laser2dLocalizer, grid: OccupancyGrid, base: str = "base_footprint", mount=MOUNT) -> None:
        self.loc, self.grid, self.base, self.mount = loc, grid, base, np.asarray(mount, float)
        loc.add_transform(
            Transform(0.0, base, "laser", np.array([*self.mount[:2], 0.3]), quaternion_from_yaw(self.mount[2])), True
        )
        self.angles = np.linspace(-np.pi, np.pi, 180, endpoint=False)
        self.sweep = 1.0  # -1: an upside-down laser, whose beam at angle a looks along -a in the base frame

    def odom_pose(self, pose: np.ndarray) -> np.ndarray:
        return compose(inverse(MAP_TO_ODOM), pose)

    def step(self, stamp: float, pose: np.ndarray, scan_mount: np.ndarray | None = None):
        odom = self.odom_pose(pose)
        self.loc.add_odometry(
            Odometry(stamp, "odom", self.base, np.array([*odom[:2], 0.0]), quaternion_from_yaw(odom[2]),
                     np.zeros((6, 6)), np.zeros(3), np.zeros(3), np.zeros((6, 6)))
        )  # fmt: skip
        mount = self.mount if scan_mount is None else scan_mount
        ranges = ray_cast(self.grid, compose(pose, mount), self.sweep * self.angles, 10.0).astype(np.float32)
        inc = self.angles[1] - self.angles[0]
        scan = LaserScan(
            stamp, "laser", -np.pi, np.pi - inc, inc, 0.0, 0.1, 0.05, 10.0, ranges, np.zeros(0, np.float32)
        )
        return self.loc.add_scan(scan)


def small_params(**changes) -> Laser2dParams:
    # The mechanics here (gating, beam selection, recovery) were derived with nav2's motion and sensor values; the
    # defaults since chosen on the accuracy matrix and the real logs (sigma_hit 0.1, max_beams 240, the likelihood
    # field measured to the walls' faces, importance_factor 0.05) are pinned away, importance_factor at the 0.2 it
    # was derived with (60 beams x 0.2 weigh as 240 x 0.05, the defaults' 12 independent beams).
    nav2 = dict(
        max_beams=60, sigma_hit=0.2, rot_noise_from_rot=0.2, rot_noise_from_trans=0.2, field_from_surfaces=False
    )
    nav2.update(trans_noise_from_trans=0.2, trans_noise_from_rot=0.2, importance_factor=0.2)
    base = dict(max_particles=300, min_particles=100, laser_model_type="likelihood_field_prob", **nav2)
    return Laser2dParams(**{**base, **changes})


def path(count: int) -> list[np.ndarray]:
    """Poses 0.4 m apart, turning gently: every step passes nav2's per-axis 0.25 m gate (0.28 m at 45 deg)."""
    poses, pose = [], START.copy()
    for _ in range(count):
        poses.append(pose.copy())
        pose = compose(pose, np.array([0.4, 0.0, 0.2]))
    return poses


def started(seed: int = 0, **changes) -> tuple[Laser2dLocalizer, Drive]:
    grid = world()
    loc = Laser2dLocalizer(small_params(**changes), grid, seed=seed)
    drive = Drive(loc, grid)
    drive.step(0.0, START)  # odometry at the initial pose's stamp
    loc.set_initial_pose(0.0, START + [0.1, -0.1, 0.05], np.diag([0.2**2, 0.2**2, 0.1**2]))
    return loc, drive


def test_waits_for_an_initial_pose():
    grid = world()
    loc = Laser2dLocalizer(small_params(), grid)
    assert Drive(loc, grid).step(0.0, START) is None
    state = loc.state()
    assert not state.initialized and state.message == "waiting for initial pose"
    assert state.diagnostics["scans_received"] == 1 and state.diagnostics["updates"] == 0


def test_first_scan_after_an_initial_pose_updates_and_no_motion_gives_no_more_updates():
    loc, drive = started()
    first = drive.step(0.1, START)
    assert first is not None and first.stamp == 0.1 and first.update_ms > 0
    assert all(drive.step(0.1 * k, START) is None for k in range(2, 6))
    d = loc.state().diagnostics
    assert (d["updates"], d["gated_scans"]) == (1, 4)
    # 0.4 m ahead is (0.31, 0.26) m along the odom axes (odom yaw 1.0 - 0.3 rad): past nav2's per-axis 0.25 m gate.
    assert drive.step(0.6, compose(START, np.array([0.4, 0.0, 0.0]))) is not None


def test_tracks_with_a_laser_mounted_backwards_and_publishes_map_to_odom():
    loc, drive = started()
    results = [drive.step(0.1 * (k + 1), pose) for k, pose in enumerate(path(12))]
    assert all(r is not None for r in results)
    truth = path(12)[-1]
    last = results[-1]
    # The scan carries 5 cm cells and a 0.2 m initial offset; the sensor pins it to within a cell or two.
    assert np.hypot(*(last.pose[:2] - truth[:2])) < 0.1 and abs(wrap_angle(last.pose[2] - truth[2])) < 0.05
    state = loc.state()
    np.testing.assert_allclose(state.map_to_odom[:2], MAP_TO_ODOM[:2], atol=0.1)
    np.testing.assert_allclose(compose(state.map_to_odom, drive.odom_pose(truth)), state.pose, atol=1e-9)
    # The used endpoints, drawn at the estimate, lie on the walls.
    distance = obstacle_distance(drive.grid, 1.0)
    rc = drive.grid.world_to_cell(state.scan_points)
    assert np.median(distance[rc[:, 0], rc[:, 1]]) < 0.06
    assert state.diagnostics["beams_used"] == 60 and len(state.scan_points) == 60


def test_a_mount_the_filter_ignores_puts_the_scan_off_the_walls():
    # The same drive told the laser faces forwards: the check above could fail, and here it does.
    grid = world()
    loc = Laser2dLocalizer(small_params(), grid, seed=0)
    drive = Drive(loc, grid, mount=np.array([0.2, 0.0, 0.0]))
    drive.step(0.0, START, scan_mount=MOUNT)
    loc.set_initial_pose(0.0, START, np.diag([0.01, 0.01, 0.001]))
    drive.step(0.1, START, scan_mount=MOUNT)
    distance = obstacle_distance(grid, 1.0)
    rc = grid.world_to_cell(transform_points(compose(START, np.array([0.2, 0, 0])), _laser_points(loc)))
    assert np.median(distance[rc[:, 0], rc[:, 1]]) > 0.2


def _laser_points(loc: Laser2dLocalizer) -> np.ndarray:
    s = loc.state()
    laser_at_estimate = compose(s.pose, np.array([0.2, 0.0, 0.0]))
    return transform_points(inverse(laser_at_estimate), s.scan_points)


def test_snapshot_then_restore_replays_bit_identically():
    loc, drive = started(seed=3, recovery_alpha_slow=0.001, recovery_alpha_fast=0.1)
    poses = path(10)
    for k, pose in enumerate(poses[:4]):
        drive.step(0.1 * (k + 1), pose)
    snap = loc.snapshot()
    first = [drive.step(0.1 * (k + 5), pose) for k, pose in enumerate(poses[4:])]
    particles_first = loc.state().particles
    loc.restore(snap)
    second = [drive.step(0.1 * (k + 5), pose) for k, pose in enumerate(poses[4:])]
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.pose, b.pose) and np.array_equal(a.covariance, b.covariance)
        assert a.particle_count == b.particle_count and a.ess == b.ess
    assert np.array_equal(particles_first, loc.state().particles)


def test_same_seed_same_run_other_seed_other_run():
    runs = []
    for seed in (5, 5, 6):
        loc, drive = started(seed=seed)
        runs.append([drive.step(0.1 * (k + 1), p).pose for k, p in enumerate(path(3))])
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])


def test_missing_base_frame_falls_back_to_the_odometry_child_with_a_warning():
    grid = world()
    loc = Laser2dLocalizer(small_params(base_frame_id="base_footprint"), grid)
    drive = Drive(loc, grid, base="base_link")
    drive.step(0.0, START)
    loc.set_initial_pose(0.0, START, np.diag([0.01, 0.01, 0.001]))
    assert drive.step(0.1, START) is not None
    state = loc.state()
    assert state.level == "WARN" and "'base_footprint'" in state.message and "'base_link'" in state.message


def test_no_odometry_means_no_update_and_a_warning_naming_the_frame():
    grid = world()
    loc = Laser2dLocalizer(small_params(), grid)
    loc.add_transform(Transform(0.0, "base_footprint", "laser", np.zeros(3), quaternion_from_yaw(0.0)), True)
    loc.set_initial_pose(0.0, START, np.diag([0.01, 0.01, 0.001]))
    scan = LaserScan(0.1, "laser", 0.0, 1.0, 0.5, 0.0, 0.1, 0.05, 10.0, np.ones(3, np.float32), np.zeros(0, np.float32))
    assert loc.add_scan(scan) is None
    state = loc.state()
    assert state.level == "WARN" and "odom" in state.message and state.diagnostics["tf_failures"] == 1


def test_initial_pose_from_params_and_point_clouds_are_ignored():
    params = small_params(set_initial_pose=True, initial_pose_x=3.0, initial_pose_y=1.5, initial_pose_yaw=-0.4)
    loc = Laser2dLocalizer(params, world(), seed=1)
    state = loc.state()
    assert state.initialized and len(state.particles) == 300
    # 300 draws with std 0.5 m: the mean is within 4 standard errors (4 * 0.5 / sqrt(300) = 0.115 m).
    assert np.all(np.abs(state.particles[:, :2].mean(axis=0) - [3.0, 1.5]) < 0.115)
    assert loc.add_point_cloud(PointCloud(0.0, "laser", np.zeros((3, 3), np.float32))) is None


def test_set_params_rebuilds_the_sensor_model_only_for_sensor_fields():
    loc, _ = started()
    sensor = loc._sensor
    loc.set_params(dataclasses.replace(loc.params, update_min_d=0.5, rot_noise_from_rot=0.1))
    assert loc._sensor is sensor and loc.params.update_min_d == 0.5
    loc.set_params(dataclasses.replace(loc.params, sigma_hit=0.1))
    assert loc._sensor is not sensor


def test_seed_from_hypotheses_splits_the_particles():
    loc, _ = started()
    hypotheses = np.array([[2.0, 2.0, 0.0], [6.0, 4.0, 1.0]])
    loc.seed_from_hypotheses(hypotheses, np.diag([0.01, 0.01, 0.001]))
    particles = loc.state().particles
    near_first = np.hypot(*(particles[:, :2] - hypotheses[0, :2]).T) < 0.5
    assert len(particles) == 300 and near_first.sum() == 150


def test_uniform_global_localization_spreads_particles_over_free_space():
    loc, _ = started()
    loc.start_global_localization(uniform=True)
    particles = loc.state().particles
    rc = loc.grid.world_to_cell(particles[:, :2])
    assert loc.grid.free[rc[:, 0], rc[:, 1]].all()
    assert particles[:, 0].std() > 1.5 and particles[:, 1].std() > 1.0  # uniform over 8 m x 6 m: 2.3 m and 1.7 m


def test_a_bad_covariance_is_a_user_error():
    loc, _ = started()
    with pytest.raises(Exception, match="covariance must be finite 3x3"):
        loc.set_initial_pose(0.0, START, np.eye(2))


def test_an_upside_down_laser_sweeps_the_other_way():
    # Roll = pi (quaternion x = 1): the laser's +y points to the base's -y, so beam angle a looks along -a.
    grid = world()
    loc = Laser2dLocalizer(small_params(), grid, seed=0)
    drive = Drive(loc, grid, mount=np.array([0.2, 0.0, 0.0]))
    loc.add_transform(
        Transform(0.0, "base_footprint", "laser", np.array([0.2, 0.0, 0.3]), np.array([1.0, 0, 0, 0])), True
    )
    drive.sweep = -1.0
    drive.step(0.0, START)
    loc.set_initial_pose(0.0, START + [0.1, -0.1, 0.05], np.diag([0.2**2, 0.2**2, 0.1**2]))
    results = [drive.step(0.1 * (k + 1), pose) for k, pose in enumerate(path(8))]
    assert np.hypot(*(results[-1].pose[:2] - path(8)[-1][:2])) < 0.1


def test_a_kidnapped_robot_gets_random_particles():
    # Tracking at the truth, then the scans come from 2 m away: the fast likelihood average drops below the slow
    # one (w_fast loses 10 % of its lead per update with alpha_fast 0.1, so it takes a few), and resampling then
    # injects 1 - w_fast / w_slow of the particles uniformly over the free space.
    loc, drive = started(recovery_alpha_slow=0.001, recovery_alpha_fast=0.1)
    poses = path(12)
    for k, pose in enumerate(poses[:4]):
        drive.step(0.1 * (k + 1), pose)
    # While tracking w_fast wanders around w_slow, so an odd particle may already come in (1 here, seed 0).
    before = loc.state().diagnostics["random_injected"]
    elsewhere = np.array([6.5, 1.5, 0.0])  # right of the inner wall
    for k, pose in enumerate(poses[4:]):  # odometry goes on along the path, the laser sees the other room
        drive.step(0.1 * (k + 5), pose, scan_mount=compose(inverse(pose), compose(elsewhere, MOUNT)))
    assert loc.state().diagnostics["random_injected"] >= before + 10


def test_prism_loc_does_not_import_the_web_layer():
    import subprocess
    import sys

    code = "import sys, prism_loc.backends, prism_loc.laser2d; assert 'viser' not in sys.modules, 'viser imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_freespace_downsampling_draws_from_every_other_cell():
    loc, _ = started(freespace_downsampling=True)
    loc.start_global_localization(uniform=True)
    rc = loc.grid.world_to_cell(loc.state().particles[:, :2])
    # Within a cell anywhere, but only cells with even row and column (nav2 steps the free-space loop by 2).
    assert np.all(rc % 2 == 0)
