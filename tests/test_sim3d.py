"""`simulate3d`: the mesh world, the motion-distorted lidar, IMU, GNSS, ground truth, and the bundled sample.

One small world per session (8 rings x 180 columns, 6 s, a GNSS outage and a jump) serves most tests. Its
drive: 1 s at rest, a 1 s start to 1 m/s, flat until x = 0 (t = 4 s), then up the ramp (x = 2 m, z = 0.1035 m
at t = 6 s).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import yaml
from scipy.spatial.transform import Rotation

from app.entry import main
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.sim3d.lidar import SpinningLidar, raycasting_scene
from prism_loc.sim3d.path import DrivePlan
from prism_loc.sim3d.scenario import Scenario3d
from prism_loc.sim3d.sensors import GRAVITY, ImuModel, averaged_imu, frame_pose, frame_velocity, simulate_imu, true_imu
from prism_loc.sim3d.simulate import simulate3d
from prism_loc.sim3d.world import ground_gradient, ground_height

SAMPLE = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
SMALL = {
    "seed": 5,
    "duration": 6.0,
    "gnss_outage": (1.0, 1.0),
    "gnss_jump": (4.0, 2.0),
    "lidar": SpinningLidar(rings=8, columns=180),
    "map_voxel": 0.2,
}


@pytest.fixture(scope="session")
def world3d(tmp_path_factory):
    return simulate3d(tmp_path_factory.mktemp("sim3d"), **SMALL)


@pytest.fixture(scope="session")
def log3d(world3d):
    reader = open_log(world3d.log_path)
    by_topic: dict[str, list] = {}
    for m in reader.messages(["/points", "/imu", "/gnss", "/ground_truth", "/odom", "/initialpose"]):
        by_topic.setdefault(m.topic, []).append(m.msg)
    return by_topic


def test_same_seed_same_bytes(world3d, tmp_path):
    again = simulate3d(tmp_path, **SMALL)
    for name in ("map.pcd", "drive.mcap", "world.yaml"):
        assert (world3d.out_dir / name).read_bytes() == (again.out_dir / name).read_bytes(), name
    other = simulate3d(tmp_path / "other", **{**SMALL, "seed": 6})
    assert (other.out_dir / "map.pcd").read_bytes() != (world3d.out_dir / "map.pcd").read_bytes()


def test_clouds_decode_with_per_point_times_over_one_revolution(world3d, log3d):
    clouds = log3d["/points"]
    assert len(clouds) == 60  # stamps 0.0 .. 5.9 s: each revolution (0.1 s) ends within the 6 s
    last_column = (180 - 1) / (180 * 10.0)  # s, column 179 of 180 at 10 Hz
    for cloud in clouds:
        assert cloud.frame_id == "lidar"
        assert cloud.xyz.dtype == np.float32 and cloud.time is not None
        assert cloud.time.min() == pytest.approx(0.0, abs=1e-6)
        assert cloud.time.max() == pytest.approx(last_column, abs=1e-6)
        assert 0.6 * 8 * 180 < len(cloud.xyz) <= 8 * 180  # misses dropped; most rays hit the ground or a wall
    np.testing.assert_allclose([c.stamp for c in clouds], world3d.scan_stamps, atol=1e-6)


def _closest(world3d, points):
    import open3d as o3d

    scene = raycasting_scene(world3d.world.mesh.vertices, world3d.world.mesh.faces)
    answer = scene.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
    closest = answer["points"].numpy().astype(float)
    return np.linalg.norm(points - closest, axis=1), answer["primitive_normals"].numpy().astype(float)


def test_deskewed_points_lie_on_the_mesh_and_skewed_ones_are_off_by_v_dt(world3d, log3d):
    # Scan at 3.0 s: flat ground, straight east at exactly 1 m/s (the start ends at 2 s), no rotation.
    cloud = log3d["/points"][30]
    p_lidar, r_lidar = world3d.frame_pose_at("lidar", cloud.stamp + cloud.time)
    deskewed = p_lidar + np.einsum("kij,kj->ki", r_lidar, cloud.xyz.astype(float))
    distance, normals = _closest(world3d, deskewed)
    noise = world3d.lidar.range_noise_std
    assert np.quantile(distance, 0.99) < 3 * noise
    assert np.median(distance) < noise

    p0, r0 = world3d.frame_pose_at("lidar", np.array([cloud.stamp]))
    skewed = p0[0] + cloud.xyz.astype(float) @ r0[0].T
    skew_distance, _ = _closest(world3d, skewed)
    # Late points on surfaces facing the motion (building ends, pillars, trunks seen head-on): off by v dt.
    facing = np.abs(normals[:, 0]) > 0.95
    late = cloud.time > 0.08
    pick = facing & late
    assert np.count_nonzero(pick) >= 10
    ratio = skew_distance[pick] / (1.0 * cloud.time[pick] * np.abs(normals[pick, 0]))
    assert np.median(ratio) == pytest.approx(1.0, abs=0.15)
    assert np.median(skew_distance[pick]) > 3 * noise  # > 8 cm against 3 cm


def test_ground_truth_follows_the_slope(log3d):
    truth = log3d["/ground_truth"]
    position = np.array([m.position for m in truth])
    rotation = Rotation.from_quat([m.orientation for m in truth]).as_matrix()
    np.testing.assert_allclose(position[:, 2], ground_height(position[:, 0], position[:, 1]), atol=1e-9)
    assert position[-1, 2] == pytest.approx(0.1035, abs=1e-3)  # smootherstep(2 m / 8 m) * 1 m = 0.10352
    # Heading east on a ramp rising in x: the body's x axis climbs at the slope, its z axis is the normal.
    slope = ground_gradient(position[:, 0], position[:, 1])[:, 0]
    np.testing.assert_allclose(rotation[:, 2, 0], slope / np.sqrt(1 + slope**2), atol=1e-9)
    assert slope.max() > 0.05
    assert all(m.frame_id == "map" for m in truth)


def test_imu_at_rest_reads_gravity_up_and_its_biases(world3d, log3d):
    biases = yaml.safe_load(world3d.world_yaml.read_text())["imu"]
    imu = [m for m in log3d["/imu"] if m.stamp - world3d.start_stamp < 0.95]  # standing still, flat ground
    assert len(imu) == 190 and all(m.frame_id == "imu" for m in imu)
    accel = np.mean([m.linear_acceleration for m in imu], axis=0) - biases["accel_bias_m_s2"]
    gyro = np.mean([m.angular_velocity for m in imu], axis=0) - biases["gyro_bias_rad_s"]
    # The imu frame is base_link turned 90 deg about z: its z axis is still up. Noise of the mean:
    # 0.02 m/s^2 / sqrt(190) = 1.5e-3, 0.002 rad/s / sqrt(190) = 1.5e-4; bounds are 4 of those.
    np.testing.assert_allclose(accel, [0.0, 0.0, GRAVITY], atol=6e-3)
    np.testing.assert_allclose(gyro, 0.0, atol=6e-4)
    assert imu[0].angular_velocity_covariance[0, 0] == pytest.approx(0.002**2)
    assert imu[0].orientation_covariance[0, 0] == -1.0


def test_imu_integrated_over_one_second_matches_the_ground_truth(world3d, log3d):
    # 4.5 .. 5.5 s: climbing the ramp, pitching up. Strapdown integration (Sola 2017 eq. 260, midpoint rule).
    biases = yaml.safe_load(world3d.world_yaml.read_text())["imu"]
    t0 = world3d.start_stamp + 4.5
    imu = [m for m in log3d["/imu"] if t0 - 1e-6 <= m.stamp <= t0 + 1.0 + 1e-6]
    assert len(imu) == 201
    omega = np.array([m.angular_velocity for m in imu]) - biases["gyro_bias_rad_s"]
    force = np.array([m.linear_acceleration for m in imu]) - biases["accel_bias_m_s2"]
    stamps = np.array([m.stamp for m in imu])
    p, r = world3d.frame_pose_at("imu", stamps)
    h = 1e-4
    position = p[0].copy()
    velocity = (
        world3d.frame_pose_at("imu", stamps[:1] + h)[0][0] - world3d.frame_pose_at("imu", stamps[:1] - h)[0][0]
    ) / (2 * h)
    rotation = r[0].copy()
    g = np.array([0.0, 0.0, -GRAVITY])
    for k in range(len(imu) - 1):  # 200 steps of one second
        dt = stamps[k + 1] - stamps[k]
        rotation_next = rotation @ Rotation.from_rotvec(0.5 * (omega[k] + omega[k + 1]) * dt).as_matrix()
        acceleration = 0.5 * (rotation @ force[k] + rotation_next @ force[k + 1]) + g
        position = position + velocity * dt + 0.5 * acceleration * dt**2
        velocity = velocity + acceleration * dt
        rotation = rotation_next
    assert np.linalg.norm(position - p[0]) > 0.9  # it moved ~1 m
    assert np.linalg.norm(position - p[-1]) < 0.01  # m; noise alone gives ~1 mm
    angle = np.linalg.norm(Rotation.from_matrix(rotation.T @ r[-1]).as_rotvec())
    assert angle < 2e-3  # rad; gyro noise over 200 samples: 0.002 * sqrt(200) * 0.005 = 1.4e-4


def test_gnss_converts_back_to_the_antenna_within_noise_with_the_outage_and_jump(world3d, log3d):
    datum = yaml.safe_load(world3d.world_yaml.read_text())["datum"]
    fixes = log3d["/gnss"]
    rel = np.array([f.stamp for f in fixes]) - world3d.start_stamp
    # 5 Hz over 0 .. 6 s is 31 fixes; the outage [1, 2) s removes 5 of them.
    assert len(fixes) == 26
    assert not np.any((rel >= 1.0 - 1e-6) & (rel < 2.0 - 1e-6))
    assert all(f.status == 2 and f.position_covariance_type == 2 and f.frame_id == "gnss" for f in fixes)
    e, n, u = pymap3d.geodetic2enu(
        [f.latitude for f in fixes],
        [f.longitude for f in fixes],
        [f.altitude for f in fixes],
        datum["latitude_deg"],
        datum["longitude_deg"],
        datum["altitude_m"],
    )
    error = np.stack([e, n, u], axis=-1) - world3d.frame_pose_at("gnss", world3d.start_stamp + rel)[0]
    jumped = (rel >= 4.0 - 1e-6) & (rel < 5.0 - 1e-6)
    assert np.count_nonzero(jumped) == 5
    error[jumped, 0] -= 2.0  # the 2 m jump east
    assert np.abs(error[:, :2]).max() < 4 * 0.02 and np.abs(error[:, 2]).max() < 4 * 0.03
    assert 0.01 < np.std(error[:, :2]) < 0.03  # it is noisy, at 2 cm


def test_info_lists_the_topics(world3d, capsys):
    assert main(["info", str(world3d.log_path)]) == 0
    out = capsys.readouterr().out
    for topic in ("/points", "/imu", "/gnss", "/odom", "/tf", "/tf_static", "/ground_truth", "/initialpose"):
        assert topic in out


def test_wheel_odometry_is_planar_and_drifts(world3d, log3d):
    odom = log3d["/odom"]
    assert all(m.position[2] == 0.0 and m.frame_id == "odom" and m.child_frame_id == "base_link" for m in odom)
    truth = np.array([m.position for m in log3d["/ground_truth"]])
    travelled = np.array([m.position[:2] for m in odom]) - np.array(odom[0].position[:2])
    error = np.linalg.norm(travelled - (truth[:, :2] - truth[0, :2]), axis=1)
    assert 1e-4 < error[-1] < 0.2  # 4.5 m with 0.5-1.5 % scale error and a random walk


def test_initial_pose_is_near_the_start(world3d, log3d):
    (seed,) = log3d["/initialpose"]
    truth, _ = world3d.pose_at(np.array([seed.stamp]))
    assert np.hypot(*(seed.position[:2] - truth[0, :2])) == pytest.approx(0.2, abs=1e-9)


def test_session_and_the_package_do_not_import_open3d():
    code = (
        "import sys, prism_loc.replay.session, prism_loc.sim3d.simulate; "
        "assert 'open3d' not in sys.modules, 'open3d imported'; "
        "import prism_loc.sim; assert 'trimesh' not in sys.modules or 'prism_loc.sim3d.world' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])
    plain = "import sys, prism_loc.replay.session; assert 'open3d' not in sys.modules and 'trimesh' not in sys.modules"
    subprocess.run([sys.executable, "-c", plain], check=True, cwd=Path(__file__).resolve().parents[1])


# The matrix's options at once on a tiny world: 4 s at 2 m/s from the first sample, the IMU upside down with given
# biases, odometry turning 0.01 rad/s, a 1.2 m platform with nothing east of x = 0, GNSS at 2 Hz, +-30 deg, no seed.
OPTIONS = Scenario3d(
    speed=2.0,
    start_speed=2.0,
    imu_xyz=(0.3, 0.0, -0.2),
    imu_rpy_deg=(180.0, 0.0, 90.0),
    gyro_bias=(0.005, -0.004, 0.003),
    accel_bias=(0.1, -0.08, 0.06),
    odom_yaw_drift=0.01,
    yard_height=1.2,
    open_east_of=0.0,
    gnss_rate_hz=2.0,
    initial_pose=False,
)


@pytest.fixture(scope="session")
def options_world(tmp_path_factory):
    world = simulate3d(
        tmp_path_factory.mktemp("sim3d_options"),
        seed=3,
        duration=4.0,
        lidar=SpinningLidar(rings=8, fov_deg=(-30.0, 30.0), columns=90),
        map_voxel=0.3,
        scenario=OPTIONS,
    )
    reader = open_log(world.log_path)
    by_topic: dict[str, list] = {}
    for m in reader.messages(None):
        by_topic.setdefault(m.topic, []).append(m.msg)
    return world, by_topic


def test_options_start_in_motion_with_the_imu_upside_down(options_world):
    world, log = options_world
    assert "/initialpose" not in log and len(log["/gnss"]) == 9  # 0 .. 4 s at 2 Hz
    truth = np.array([m.position for m in log["/ground_truth"]])
    assert np.linalg.norm(truth[1] - truth[0]) == pytest.approx(2.0 * 0.02, rel=1e-3)  # 2 m/s at 50 Hz from t = 0
    (static,) = log["/tf_static"]
    imu_mount = next(t for t in static.transforms if t.child_frame_id == "imu")
    np.testing.assert_allclose(imu_mount.translation, [0.3, 0.0, -0.2])
    upside_down = Rotation.from_quat(imu_mount.rotation).as_matrix()
    np.testing.assert_allclose(upside_down[:, 2], [0.0, 0.0, -1.0], atol=1e-12)  # imu z points down
    # 0 .. 1.2 s: straight east at a constant 2 m/s on flat ground (the ramp starts at x = 0, t = 1.25 s): the
    # imu reads gravity along its own -z plus the given bias; noise of the mean of 240 samples ~1.3e-3 m/s^2.
    still = [m for m in log["/imu"] if m.stamp - world.start_stamp < 1.2]
    accel = np.mean([m.linear_acceleration for m in still], axis=0)
    np.testing.assert_allclose(accel - OPTIONS.accel_bias, [0.0, 0.0, -GRAVITY], atol=6e-3)
    gyro = np.mean([m.angular_velocity for m in still], axis=0)
    np.testing.assert_allclose(gyro, OPTIONS.gyro_bias, atol=6e-4)
    described = yaml.safe_load(world.world_yaml.read_text())
    np.testing.assert_allclose(described["imu"]["accel_bias_m_s2"], OPTIONS.accel_bias)
    assert described["scenario"]["start_speed"] == 2.0 and described["ground"]["yard_height_m"] == 1.2


def test_options_shape_the_world_the_lidar_and_the_odometry(options_world):
    world, log = options_world
    # nothing east of x = 0; buildings west of it are where the same seed puts them without the option
    assert world.world.objects and all(o["centre_m"][0] <= 0.0 for o in world.world.objects)
    end = world.pose_at(np.array([world.start_stamp + 4.0]))[0][0]
    np.testing.assert_allclose(end, [5.5, -7.0, 1.2 * 0.8200], atol=1e-4)  # 8 m from x = -2.5; smootherstep(5.5 / 8)
    cloud = log["/points"][5].xyz.astype(float)
    elevation = np.rad2deg(np.arctan2(cloud[:, 2], np.hypot(cloud[:, 0], cloud[:, 1])))
    assert elevation.max() > 25.0 and elevation.min() < -25.0  # the +-30 deg rings (a 16-ring's reach is 15)
    odom = log["/odom"]
    odom_yaw = np.unwrap([2.0 * np.arctan2(m.orientation[2], m.orientation[3]) for m in odom])
    true_yaw = np.unwrap([Rotation.from_quat(m.orientation).as_euler("ZYX")[0] for m in log["/ground_truth"]])
    excess = (odom_yaw - odom_yaw[0]) - (true_yaw - true_yaw[0])
    # 0.01 rad/s over 4 s is 0.04 rad; the drift model's own heading errors over 8 m add at most ~0.03 rad
    assert excess[-1] == pytest.approx(0.04, abs=0.03)


def _corner_imu_frame():
    """The upside-down IMU of the 3D matrix (0.3 m ahead, 0.2 m below base_link) on the default drive at 1 m/s: its
    first corner begins at 14.0 s, where the yaw rate steps from 0 to 1/3 rad/s and the lever arm's velocity w x l by
    0.1 m/s at once."""
    plan = DrivePlan(speed=1.0)
    rotation = Rotation.from_euler("xyz", [180.0, 0.0, 90.0], degrees=True).as_matrix()
    return plan, frame_pose(plan.pose, np.array([0.3, 0.1, -0.2]), rotation)


def test_the_averaged_imu_integrates_to_the_velocity_change_and_has_no_corner_spike():
    plan, pose = _corner_imu_frame()
    t = np.arange(2600, 3001) / 200.0  # 13 .. 15 s at 200 Hz, across the corner's start
    period = 1.0 / 200.0
    _, ideal = true_imu(pose, t)
    omega, force = averaged_imu(pose, t, period)
    _, rotation = pose(t)
    world = np.einsum("kij,kj->ki", rotation, force) - [0.0, 0.0, GRAVITY]  # a = R f + g
    # each sample is the velocity change over its period, the periods tile [t0 - T/2, t_end + T/2]: the sum telescopes
    change = frame_velocity(pose, t[-1:] + period / 2) - frame_velocity(pose, t[:1] - period / 2)
    np.testing.assert_allclose(world.sum(axis=0) * period, change[0], atol=1e-6)
    # the ideal IMU's 1 ms second difference reads the 0.1 m/s step as ~100 m/s^2; averaged it is 0.1 / 5 ms = 20
    assert np.abs(ideal).max() > 60.0 and np.abs(force - force.mean(axis=0)).max() < 25.0
    # the mean rate over the period: 1/3 rad/s in the corner, about the imu's z (upside down: -z up)
    np.testing.assert_allclose(omega[-1], [0.0, 0.0, -1.0 / 3.0], atol=1e-6)


def test_vibration_ramps_in_with_speed_to_its_density():
    model = ImuModel(averaged=True, accel_vibration_density=0.02, gyro_vibration_density=0.002)
    gyro, accel = model.per_sample_std(np.array([0.0, 0.5, 1.0, 3.0]))
    # rest: the base noise alone; 1 m/s and faster: hypot(base, density sqrt(200 Hz)) = hypot(0.02, 0.283)
    np.testing.assert_allclose(accel, np.hypot(0.02, np.array([0.0, 0.01, 0.02, 0.02]) * np.sqrt(200.0)), rtol=1e-12)
    np.testing.assert_allclose(gyro, np.hypot(0.002, np.array([0.0, 0.001, 0.002, 0.002]) * np.sqrt(200.0)), rtol=1e-12)
    plan = DrivePlan(speed=1.0)  # 1 s at rest, a 1 s start, then 1 m/s
    pose = frame_pose(plan.pose, np.zeros(3), np.eye(3))
    t = np.arange(1201) / 200.0
    quiet = ImuModel(averaged=True, gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(1)
    base = simulate_imu(pose, t, quiet, np.random.default_rng(1))
    shaking = simulate_imu(pose, t, dataclasses.replace(quiet, accel_vibration_density=0.02), rng)
    extra = shaking.linear_acceleration - base.linear_acceleration  # the same base draws, then the vibration's
    assert np.all(extra[t < 1.0] == 0.0)  # at rest it does not shake
    # 2 .. 6 s at 1 m/s: sqrt(0.283^2 + 0.02^2 - 0.02^2) = 0.283 per sample, 2400 draws: 1.5 % std
    assert np.std(extra[t >= 2.0]) == pytest.approx(0.02 * np.sqrt(200.0), rel=0.05)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--gnss-outage", "5"], "--gnss-outage '5': expected START:LEN"),
        (["--gnss-jump", "a:1"], "--gnss-jump 'a:1': expected T:METRES"),
        (["--gnss-outage", "50:1"], "gnss_outage: expected START:LEN with 0 <= START < 6 s"),
        (["--imu-rpy", "180:0"], "--imu-rpy '180:0': expected 3 numbers separated by ':'"),
        (["--speed", "9"], "speed: expected 0.1 to 5 m/s, got 9.0"),
        (["--fov", "30:-30"], "--fov '30:-30': expected LOW < HIGH"),
        (["--accel-bias", "2:0:0"], "accel_bias: expected three values within"),
        (["--accel-vibration", "2"], "accel_vibration_density: expected 0 to 1 m/s"),
        (["--vibration-full-speed", "0"], "vibration_full_speed: expected 0.1 to 5 m/s"),
    ],
)
def test_bad_options_are_user_errors(tmp_path, argv, message):
    import argparse

    from app.commands import simulate3d as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path), "--duration", "6", *argv])
    with pytest.raises(UserError, match=message):
        command.run(args)


def _cloud_differences(shipped: list[np.ndarray], made: list[np.ndarray], step: float) -> list[str]:
    """What differs between two lists of clouds beyond `step` (m), or in shape, one line per cloud."""
    out = []
    for k, (a, b) in enumerate(zip(shipped, made, strict=True)):
        if a.shape != b.shape:
            out.append(f"cloud {k}: {len(a)} points shipped, {len(b)} made")
            continue
        off = np.abs(a.astype(np.float64) - b.astype(np.float64)).max(axis=1, initial=0.0)
        if np.any(off > step * (1 + 1e-6)):
            out.append(f"cloud {k}: {np.count_nonzero(off > step)} points off by up to {off.max():.6f} m")
    return out


def test_bundled_sample_is_what_its_readme_command_generates(tmp_path):
    # maps/sample3d/README.md: python launch.py simulate3d --out maps/sample3d --seed 0 --duration 15
    #   --columns 225 --map-voxel 0.25. Map and world.yaml byte for byte; the log by its clouds and counts.
    # The clouds within one step of the lidar's 2^-9 m rounding: Embree casts in float32, and another CPU or
    # open3d / numpy build rounds a distance near a step's midpoint the other way (open3d-cpu 0.20.0 with numpy
    # 2.4.6 moved 1-2 points in 26 of the 150 clouds by exactly 2^-9 m). The point counts must match exactly.
    if not (SAMPLE / "drive.mcap").is_file():
        pytest.fail(f"{SAMPLE} is missing; generate it with the command in its README.md")
    fresh = simulate3d(tmp_path, seed=0, duration=15.0, lidar=SpinningLidar(columns=225), map_voxel=0.25)
    for name in ("map.pcd", "world.yaml"):
        assert (SAMPLE / name).read_bytes() == (tmp_path / name).read_bytes(), f"regenerate maps/sample3d: {name}"
    shipped = [m.msg.xyz for m in open_log(SAMPLE / "drive.mcap").messages(["/points"])]
    made = [m.msg.xyz for m in open_log(fresh.log_path).messages(["/points"])]
    assert len(shipped) == len(made) == 150, f"{len(shipped)} clouds shipped, {len(made)} made"
    step = fresh.lidar.resolution
    differences = _cloud_differences(shipped, made, step)
    assert not differences, f"beyond {step} m, regenerate maps/sample3d:\n" + "\n".join(differences)
    total = sum(p.stat().st_size for p in SAMPLE.iterdir())
    assert total < 4_300_000  # bytes: the sample stays small


def test_cloud_differences_say_what_differs():
    step = 2.0**-9
    a = np.zeros((4, 3), dtype=np.float32)
    assert _cloud_differences([a], [a + np.float32(step)], step) == []  # one step: within the tolerance
    moved = a.copy()
    moved[2, 1] = 3 * step
    assert _cloud_differences([a, a], [a, moved], step) == ["cloud 1: 1 points off by up to 0.005859 m"]
    assert _cloud_differences([a], [a[:3]], step) == ["cloud 0: 4 points shipped, 3 made"]
