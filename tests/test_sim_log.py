"""The simulated MCAP as a ROS 2 tool sees it: decoded with rosbags' AnyReader, checked against the truth."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from scipy import ndimage
from sim_fixtures import sim_world  # noqa: F401

from prism_loc.errors import UserError
from prism_loc.geometry import compose, wrap_angle, yaw_from_quaternion
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.sim.lidar import true_ranges
from prism_loc.sim.simulate import simulate2d

EXPECTED_TYPES = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/odom": "nav_msgs/msg/Odometry",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/initialpose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/ground_truth": "geometry_msgs/msg/PoseStamped",
    "/cmd_vel": "geometry_msgs/msg/Twist",
}


def stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def read(path: Path, topic: str) -> list[tuple[float, object]]:
    """[(log time s, decoded message)] of one topic, with rosbags (an independent ROS 2 decoder)."""
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [
            (t * 1e-9, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=connections)
        ]


@pytest.fixture(scope="module")
def scans(sim_world):  # noqa: F811
    return read(sim_world.log_path, "/scan")


def test_every_topic_decodes_with_its_ros2_type(sim_world):  # noqa: F811
    with AnyReader([sim_world.log_path]) as reader:
        found = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert {topic: kind for topic, (kind, _) in found.items()} == EXPECTED_TYPES
        for connection, _t, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)  # every message of every type decodes
    # 30 s: 30 Hz states at 0, 1/30, ..., 30 s (901); scans 0, 0.1, ..., 29.9 s (300), each fully recorded.
    counts = {topic: n for topic, (_, n) in found.items()}
    assert counts == {
        "/scan": 300,
        "/tf_static": 1,
        "/tf": 901,
        "/odom": 901,
        "/map": 1,
        "/initialpose": 1,
        "/ground_truth": 901,
        "/cmd_vel": 901,
    }
    assert counts == sim_world.counts


def test_scan_fields_and_timing(scans):
    log_time, first = scans[0]
    assert first.header.frame_id == "laser"
    assert stamp(first.header) == 1_700_000_000.0
    assert len(first.ranges) == 720 and len(first.intensities) == 0
    assert first.angle_min == pytest.approx(-np.pi) and first.angle_increment == pytest.approx(2 * np.pi / 720)
    assert first.range_min == pytest.approx(0.12) and first.range_max == pytest.approx(12.0)
    assert first.scan_time == pytest.approx(0.1) and first.time_increment == pytest.approx(0.1 / 720)
    assert log_time == pytest.approx(stamp(first.header) + 0.1, abs=1e-6)  # published when the rotation ends
    stamps = np.array([stamp(m.header) for _, m in scans])
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-6)


def test_ranges_follow_rep117_and_the_noise_model(sim_world, scans):  # noqa: F811
    ranges = np.array([m.ranges for _, m in scans], dtype=np.float64)
    finite = np.isfinite(ranges)
    assert np.all(ranges[finite] < 12.0) and np.all(ranges[finite] >= 0.12)
    assert np.any(np.isposinf(ranges))  # down the 24 m corridor: beyond range_max is +inf
    # NaN: 0.2 % of 216,000 beams = 432, binomial sd 21.
    assert abs(np.isnan(ranges).sum() - 0.002 * ranges.size) < 5 * np.sqrt(0.002 * ranges.size)
    # Against the exact ranges from the true laser pose at each beam's time:
    world = sim_world
    times = (np.array([stamp(m.header) for _, m in scans]) - world.start_stamp)[
        :, None
    ] + world.laser_model.beam_offsets()
    exact = true_ranges(world.grid, compose(world.drive.at(times), world.laser_mount), world.laser_model)
    both = finite & np.isfinite(exact)
    error = ranges[both] - exact[both]
    short = error < -0.05  # 5 sigma below: a short outlier (p_short), 2 % of beams drawn below the true range
    assert 0.015 < short.mean() < 0.025
    assert np.std(error[~short]) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(error[~short])) < 2e-4


def test_scans_fit_the_map_at_the_true_pose_and_mount(sim_world, scans):  # noqa: F811
    # Everything from files: the map from map.yaml, the mount from /tf_static, the pose from /ground_truth.
    grid = load_map_yaml(sim_world.map_yaml)
    ((_, static),) = read(sim_world.log_path, "/tf_static")
    lift, mount = static.transforms
    assert (lift.header.frame_id, lift.child_frame_id, lift.transform.translation.z) == (
        "base_footprint",
        "base_link",
        0.1,
    )
    assert (mount.header.frame_id, mount.child_frame_id) == ("base_link", "laser")
    t, q = mount.transform.translation, mount.transform.rotation
    laser = np.array([t.x, t.y, yaw_from_quaternion(np.array([q.x, q.y, q.z, q.w]))])
    np.testing.assert_allclose([t.x, t.y, t.z, abs(laser[2])], [0.12, -0.03, 0.2, np.pi], atol=1e-12)  # backwards
    truth = read(sim_world.log_path, "/ground_truth")
    truth_t = np.array([stamp(m.header) for _, m in truth])
    truth_xy = np.array([[m.pose.position.x, m.pose.position.y] for _, m in truth])
    truth_yaw = np.unwrap(
        [
            yaw_from_quaternion(
                np.array([m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w])
            )
            for _, m in truth
        ]
    )
    distance_to_wall = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution

    def fit(mount: np.ndarray) -> np.ndarray:
        """Per scan: fraction of finite endpoints within 0.1 m of an occupied cell, with this mount."""
        fractions = []
        for _, scan in scans:  # one scan at a time, all beams at once
            beam_t = stamp(scan.header) + scan.time_increment * np.arange(len(scan.ranges))
            base = np.stack([np.interp(beam_t, truth_t, v) for v in (truth_xy[:, 0], truth_xy[:, 1], truth_yaw)], -1)
            pose = compose(base, mount)
            ranges = np.asarray(scan.ranges, dtype=float)
            ok = np.isfinite(ranges)
            angle = pose[ok, 2] + scan.angle_min + scan.angle_increment * np.flatnonzero(ok)
            end = pose[ok, :2] + ranges[ok, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
            rc = np.clip(grid.world_to_cell(end), 0, np.array(grid.data.shape) - 1)
            fractions.append(np.mean(distance_to_wall[rc[:, 0], rc[:, 1]] <= 0.1))
        return np.array(fractions)

    fractions = fit(laser)
    assert fractions.min() >= 0.9 and np.median(fractions) > 0.95  # 2 % short outliers cost the rest
    # An estimator that ignores the mount sees the scan turned by 180 degrees: it does not fit.
    assert np.median(fit(np.zeros(3))) < 0.5


def test_initial_pose_is_near_the_truth_with_rviz_covariance(sim_world):  # noqa: F811
    ((log_time, msg),) = read(sim_world.log_path, "/initialpose")
    assert msg.header.frame_id == "map" and stamp(msg.header) == pytest.approx(sim_world.start_stamp + 0.5)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    truth = sim_world.truth_at(stamp(msg.header))
    assert np.hypot(p.x - truth[0], p.y - truth[1]) == pytest.approx(0.2, abs=1e-9)
    yaw = yaw_from_quaternion(np.array([q.x, q.y, q.z, q.w]))
    assert abs(wrap_angle(yaw - truth[2])) == pytest.approx(0.1, abs=1e-9)
    covariance = np.asarray(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(np.diag(covariance), [0.25, 0.25, 0, 0, 0, (np.pi / 12) ** 2])


def test_odometry_and_tf_carry_the_same_drifting_pose(sim_world):  # noqa: F811
    odom = read(sim_world.log_path, "/odom")
    tf = read(sim_world.log_path, "/tf")
    assert odom[0][1].header.frame_id == "odom" and odom[0][1].child_frame_id == "base_footprint"
    stamps = np.array([stamp(m.header) for _, m in odom])
    np.testing.assert_allclose(np.diff(stamps), 1 / 30, atol=1e-6)
    xy = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for _, m in odom])
    tf_xy = np.array(
        [[m.transforms[0].transform.translation.x, m.transforms[0].transform.translation.y] for _, m in tf]
    )
    np.testing.assert_array_equal(xy, tf_xy)
    np.testing.assert_allclose(xy, sim_world.odom_pose[:, :2])
    assert np.all(xy[0] == 0.0)  # odometry starts at the identity
    speeds = np.array([m.twist.twist.linear.x for _, m in odom])
    assert 0.4 < speeds.max() < 0.52  # measured speed: true <= 0.5 m/s times a scale error of <= 1.5 %


@pytest.mark.parametrize("sim_world", [{"duration": 20.0, "scan_gap": (8.0, 4.0)}], indirect=True)
def test_scan_gap_removes_scans_but_not_odometry(sim_world):  # noqa: F811
    scan_t = np.array([stamp(m.header) for _, m in read(sim_world.log_path, "/scan")]) - sim_world.start_stamp
    odom_t = np.array([stamp(m.header) for _, m in read(sim_world.log_path, "/odom")]) - sim_world.start_stamp
    in_gap = (scan_t >= 8.0 - 1e-6) & (scan_t < 12.0 - 1e-6)
    assert not in_gap.any()
    assert len(scan_t) == 200 - 40 and sim_world.scans_removed == 40
    assert np.count_nonzero((odom_t >= 8.0) & (odom_t < 12.0)) == 120  # 4 s at 30 Hz


def digest(folder: Path) -> dict[str, str]:
    return {
        name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in ("map.yaml", "map.pgm", "drive.mcap")
    }


def test_same_seed_gives_byte_identical_files(tmp_path):
    simulate2d(tmp_path / "a", seed=5, duration=5.0, layout="twin_rooms", stand_still=1.0)
    simulate2d(tmp_path / "b", seed=5, duration=5.0, layout="twin_rooms", stand_still=1.0)
    simulate2d(tmp_path / "c", seed=6, duration=5.0, layout="twin_rooms", stand_still=1.0)
    a, b, c = digest(tmp_path / "a"), digest(tmp_path / "b"), digest(tmp_path / "c")
    assert a == b
    assert a["drive.mcap"] != c["drive.mcap"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"duration": 0.5}, "duration: expected 1 to 3600 s, got 0.5"),
        ({"stand_still": 70.0}, r"stand_still: expected 0 <= seconds < duration \(60 s\), got 70.0"),
        ({"scan_gap": (61.0, 2.0)}, r"scan_gap: expected START:LEN with 0 <= START < 60 s and LEN > 0"),
        ({"layout": "maze"}, "layout: expected one of rooms, twin_rooms, office4, corridor, got 'maze'"),
    ],
)
def test_bad_arguments_are_user_errors_naming_the_field(tmp_path, kwargs, message):
    with pytest.raises(UserError, match=message):
        simulate2d(tmp_path, **kwargs)
    assert not (tmp_path / "drive.mcap").exists()


def test_the_real_building_options_are_seeded_and_change_only_what_they_name(tmp_path):
    # Every option at once (sim/clutter.py, sim/odometry.py, a 5 Hz 360-beam lidar): same seed, same bytes.
    from prism_loc.sim.clutter import Clutter
    from prism_loc.sim.lidar import LidarModel

    options = dict(
        seed=5,
        duration=5.0,
        layout="office4",
        clutter=Clutter(boxes=4, people=3, glass_miss=0.5),
        wheel_slip=20.0,
        odometry_noise_scale=2.0,
        lidar=LidarModel(beams=360, scan_time=0.2),
    )
    a = simulate2d(tmp_path / "a", **options)
    simulate2d(tmp_path / "b", **options)
    plain = simulate2d(tmp_path / "c", seed=5, duration=5.0, layout="office4")
    assert digest(tmp_path / "a") == digest(tmp_path / "b")
    assert a.counts["/scan"] == 25 and a.laser_model.beams == 360  # 5 s at 5 Hz
    # The unmapped boxes are seen by the lidar and the planner, never written to the map.
    assert digest(tmp_path / "a")["map.pgm"] == digest(tmp_path / "c")["map.pgm"]
    assert len(a.scene.boxes) >= 1 and (a.scene.grid.data != plain.grid.data).any()
    # The drive is the same building's, the odometry worse: errors doubled and slip bursts on top.
    assert len(a.slip_bursts) >= 1
    assert "wheel slip" in a.summary() and "odometry noise x2" in a.summary()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"odometry_noise_scale": -1.0}, "odometry_noise_scale: expected 0 to 20"),
        ({"wheel_slip": 100.0}, "wheel_slip: expected 0 to 30 bursts per minute"),
    ],
)
def test_bad_options_are_user_errors_naming_them(tmp_path, kwargs, message):
    with pytest.raises(UserError, match=message):
        simulate2d(tmp_path, duration=2.0, **kwargs)
