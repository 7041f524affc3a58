"""TfBuffer: interpolation, chains through the tree, the cache window and the error messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.geometry import quaternion_from_yaw, quaternion_rotate
from prism_loc.messages import TFMessage, Transform
from prism_loc.tf_buffer import ConnectivityError, ExtrapolationError, TfBuffer, TransformError


def tf(stamp, parent, child, xyz, yaw=0.0, q=None):
    rotation = quaternion_from_yaw(yaw) if q is None else np.asarray(q, float)
    return Transform(stamp, parent, child, np.asarray(xyz, float), rotation)


@pytest.fixture
def robot() -> TfBuffer:
    """map -> odom (dynamic, constant (1, 0) yaw 90 deg), odom -> base_link (dynamic), base_link -> laser static.

    The laser sits 0.3 m ahead of base_link, turned by pi (mounted backwards), as on many small robots.
    """
    buffer = TfBuffer()
    for t in (0.0, 2.0):
        buffer.add(tf(t, "map", "odom", [1.0, 0.0, 0.0], math.pi / 2))
    buffer.add(tf(0.0, "odom", "base_link", [0.0, 0.0, 0.0]))
    buffer.add(tf(2.0, "odom", "base_link", [4.0, 0.0, 0.0]))
    buffer.add(tf(0.0, "base_link", "laser", [0.3, 0.0, 0.0], math.pi), static=True)
    return buffer


def test_interpolation_is_linear_in_translation_and_slerp_in_rotation():
    buffer = TfBuffer()
    buffer.add(tf(0.0, "odom", "base_link", [0.0, 0.0, 0.0], 0.0))
    buffer.add(tf(1.0, "odom", "base_link", [2.0, 4.0, 0.0], math.pi / 2))
    t, q = buffer.lookup("odom", "base_link", 0.5)
    np.testing.assert_allclose(t, [1.0, 2.0, 0.0])  # midpoint of (0, 0) and (2, 4)
    # slerp between yaw 0 and 90 deg at a quarter is yaw 22.5 deg: q = (0, 0, sin 11.25 deg, cos 11.25 deg)
    t, q = buffer.lookup("odom", "base_link", 0.25)
    np.testing.assert_allclose(t, [0.5, 1.0, 0.0])
    np.testing.assert_allclose(q, [0.0, 0.0, math.sin(math.radians(11.25)), math.cos(math.radians(11.25))])
    assert buffer.lookup_pose2d("odom", "base_link", 0.25)[2] == pytest.approx(math.radians(22.5))


def test_slerp_takes_the_short_way_across_plus_minus_pi():
    buffer = TfBuffer()
    buffer.add(tf(0.0, "odom", "base_link", [0, 0, 0], math.radians(170)))
    buffer.add(tf(1.0, "odom", "base_link", [0, 0, 0], math.radians(-170)))
    # 170 deg to -170 deg is 20 deg through 180, not 340 deg through 0: halfway is +-180 deg
    assert abs(buffer.lookup_pose2d("odom", "base_link", 0.5)[2]) == pytest.approx(math.pi)
    assert buffer.lookup_pose2d("odom", "base_link", 0.25)[2] == pytest.approx(math.radians(175))


def test_chain_map_odom_base_laser_with_a_backwards_mount(robot):
    # at t = 1: base_link at (2, 0) in odom; in map (1, 0) + R(90 deg) (2, 0) = (1, 2), yaw 90 deg;
    # laser 0.3 m further along the heading: (1, 2.3), yaw 90 + 180 = 270 deg = -90 deg.
    np.testing.assert_allclose(robot.lookup_pose2d("map", "laser", 1.0), [1.0, 2.3, -math.pi / 2], atol=1e-12)
    # inverse: (x, y, yaw) = (1, 2.3, -90 deg) inverted is (-c x - s y, s x - c y, 90 deg) = (2.3, -1, 90 deg)
    np.testing.assert_allclose(robot.lookup_pose2d("laser", "map", 1.0), [2.3, -1.0, math.pi / 2], atol=1e-12)
    # a return 1 m in front of the laser is 0.7 m behind base_link
    t, q = robot.lookup("base_link", "laser", 1.0)
    np.testing.assert_allclose(t + quaternion_rotate(q, [1.0, 0.0, 0.0]), [-0.7, 0.0, 0.0], atol=1e-12)


def test_chain_down_and_up_through_a_common_parent(robot):
    robot.add(tf(0.0, "base_link", "imu", [-0.1, 0.2, 0.0]), static=True)
    # laser in imu = inverse(imu) (+) laser = (0.1, -0.2, 0) (+) (0.3, 0, pi) = (0.4, -0.2, pi)
    pose = robot.lookup_pose2d("imu", "laser", 5.0)  # static edges only: any stamp
    np.testing.assert_allclose(pose[:2], [0.4, -0.2], atol=1e-12)
    assert abs(pose[2]) == pytest.approx(math.pi)
    # odom and laser meet at odom: laser in odom at t = 2 is (4.3, 0), yaw pi
    np.testing.assert_allclose(robot.lookup_pose2d("odom", "laser", 2.0)[:2], [4.3, 0.0], atol=1e-12)


def test_three_dimensional_rotations_compose():
    buffer = TfBuffer()
    half = math.sqrt(0.5)
    buffer.add(tf(0.0, "base_link", "camera", [0.0, 0.0, 1.0], q=[half, 0.0, 0.0, half]), static=True)  # roll 90
    t, q = buffer.lookup("base_link", "camera", 0.0)
    # R_x(90 deg) (0, 1, 0) = (0, 0, 1), plus the 1 m offset up: (0, 0, 2)
    np.testing.assert_allclose(t + quaternion_rotate(q, [0.0, 1.0, 0.0]), [0.0, 0.0, 2.0], atol=1e-12)
    t_inv, q_inv = buffer.lookup("camera", "base_link", 0.0)
    np.testing.assert_allclose(t_inv + quaternion_rotate(q_inv, [0.0, 0.0, 2.0]), [0.0, 1.0, 0.0], atol=1e-12)


def test_extrapolation_error_names_the_edge_the_stamp_and_the_span(robot):
    with pytest.raises(ExtrapolationError) as caught:
        robot.lookup("map", "laser", 2.5)
    message = str(caught.value)
    assert "map -> odom" in message or "odom -> base_link" in message
    assert "stamp 2.500000 s is 0.500 s after the buffered span [0.000000, 2.000000] s" in message
    assert isinstance(caught.value, UserError) and isinstance(caught.value, TransformError)
    with pytest.raises(ExtrapolationError, match=r"0\.250 s before"):
        robot.lookup("map", "laser", -0.25)


def test_tolerance_clamps_to_the_nearest_sample(robot):
    # within 0.6 s of the newest sample (t = 2): the pose at t = 2, i.e. laser at (1, 4.3)
    np.testing.assert_allclose(robot.lookup_pose2d("map", "laser", 2.5, tolerance=0.6)[:2], [1.0, 4.3], atol=1e-12)
    assert not robot.can_transform("map", "laser", 2.5, tolerance=0.4)
    assert robot.can_transform("map", "laser", 2.0)


def test_connectivity_error_names_both_frames_and_the_known_ones(robot):
    robot.add(tf(0.0, "world", "gps", [0, 0, 0]), static=True)
    with pytest.raises(ConnectivityError) as caught:
        robot.lookup("map", "gps", 1.0)
    message = str(caught.value)
    assert "no chain joins gps and map (roots world and map)" in message
    assert "known frames: base_link, gps, laser, map, odom, world" in message
    with pytest.raises(ConnectivityError, match=r"frame 'camera' does not exist .*known frames: base_link"):
        robot.lookup("camera", "laser", 1.0)
    assert not robot.can_transform("camera", "laser", 1.0)


def test_identity_for_the_same_frame_and_static_edges_hold_at_any_time(robot):
    t, q = robot.lookup("laser", "laser", 123.0)
    np.testing.assert_array_equal(t, [0, 0, 0])
    np.testing.assert_array_equal(q, [0, 0, 0, 1])
    mount = robot.lookup_pose2d("base_link", "laser", 1e9)
    np.testing.assert_allclose(mount[:2], [0.3, 0.0], atol=1e-12)
    assert abs(mount[2]) == pytest.approx(math.pi)


def test_cache_keeps_only_cache_time_behind_the_newest_and_counts_what_it_ignores():
    buffer = TfBuffer(cache_time=10.0)
    for t in range(100):  # 1 Hz for 100 s: capacity 64 has to grow or compact on the way
        buffer.add(tf(float(t), "odom", "base_link", [float(t), 0.0, 0.0]))
    assert buffer.span("odom", "base_link") == (89.0, 99.0)  # newest 99 s minus 10 s
    buffer.add(tf(50.0, "odom", "base_link", [0, 0, 0]))  # older than the kept span: ignored
    buffer.add(tf(95.0, "odom", "base_link", [0, 0, 0]))  # a stamp already stored: ignored
    assert buffer.ignored == 2
    assert buffer.lookup("odom", "base_link", 95.5)[0][0] == pytest.approx(95.5)


def test_out_of_order_samples_are_sorted_in():
    buffer = TfBuffer()
    for t, x in ((0.0, 0.0), (2.0, 20.0), (1.0, 10.0), (3.0, 30.0)):
        buffer.add(tf(t, "odom", "base_link", [x, 0.0, 0.0]))
    # 1.5 lies between the samples at 1 s (x = 10) and 2 s (x = 20)
    assert buffer.lookup("odom", "base_link", 1.5)[0][0] == pytest.approx(15.0)
    assert buffer.span("odom", "base_link") == (0.0, 3.0)


def test_array_stamps_match_one_lookup_each(robot):
    stamps = np.array([0.0, 0.3, 1.0, 1.7, 2.0])
    together = robot.lookup_pose2d("map", "laser", stamps)
    one_by_one = np.array([robot.lookup_pose2d("map", "laser", s) for s in stamps])
    assert together.shape == (5, 3)
    np.testing.assert_allclose(together, one_by_one, atol=1e-12)


def test_latest_common_time_for_stamp_none():
    buffer = TfBuffer()
    for t in (0.0, 1.0):
        buffer.add(tf(t, "map", "odom", [t, 0.0, 0.0]))
    for t in (0.0, 0.8):
        buffer.add(tf(t, "odom", "base_link", [0.0, t, 0.0]))
    # tf2's Time(0): the newest stamp every edge covers, min(1.0, 0.8) = 0.8 -> map->odom x = 0.8, y = 0.8
    np.testing.assert_allclose(buffer.lookup("map", "base_link", None)[0], [0.8, 0.8, 0.0])


def test_messages_leading_slashes_and_reparenting():
    buffer = TfBuffer()
    buffer.add_message(TFMessage([tf(0.0, "/base_link", "/laser", [0.1, 0, 0])], static=True))
    assert buffer.frames == ["base_link", "laser"]
    buffer.add(tf(0.0, "base_footprint", "laser", [0.2, 0, 0]), static=True)  # a new parent replaces the old
    assert buffer.lookup("base_footprint", "laser", 0.0)[0][0] == pytest.approx(0.2)
    assert not buffer.can_transform("base_link", "laser", 0.0)
    with pytest.raises(UserError, match="expected two frame names"):
        buffer.add(tf(0.0, "a", "a", [0, 0, 0]))


def test_shuffled_samples_interpolate_like_np_interp():
    rng = np.random.default_rng(7)
    stamps = np.sort(rng.uniform(0.0, 20.0, 500))
    xs = rng.normal(size=500)
    buffer = TfBuffer(cache_time=100.0)
    for i in rng.permutation(500):  # every insertion order must give the same buffer
        buffer.add(tf(stamps[i], "odom", "base_link", [xs[i], 0.0, 0.0]))
    query = rng.uniform(stamps[0], stamps[-1], 50)
    np.testing.assert_allclose(buffer.lookup("odom", "base_link", query)[0][:, 0], np.interp(query, stamps, xs))


def test_real_turtlebot_tf_tree_and_odometry_agree(shared_data):
    from prism_loc.geometry import yaw_from_quaternion
    from prism_loc.io.log_reader import open_log

    buffer = TfBuffer(cache_time=1e6)  # the whole 46 s drive
    with open_log(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap") as reader:
        for message in reader.messages(["/tf", "/tf_static"]):
            buffer.add_message(message.msg)
        odometry = [message.msg for message in reader.messages(["/odom"])]
    assert len(buffer.frames) == 38 and buffer.ignored == 0
    # the README's mount: rplidar_link turned +1.571 rad on base_link
    t, q = buffer.lookup("base_link", "rplidar_link", None)
    np.testing.assert_allclose(t, [0.00393584, 0.0, 0.13949272], atol=1e-8)
    np.testing.assert_allclose(q, [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-8)
    first, last = buffer.span("odom", "base_link")
    assert last - first == pytest.approx(50.85, abs=0.01)
    # The robot publishes /odom and odom -> base_link from one source at the same stamps: they must agree.
    stamps = np.array([o.stamp for o in odometry])
    expected = np.array([[o.position[0], o.position[1], yaw_from_quaternion(o.orientation)] for o in odometry])
    np.testing.assert_allclose(buffer.lookup_pose2d("odom", "base_link", stamps), expected, rtol=0, atol=1e-6)


def test_a_mount_looked_up_again_follows_a_changed_or_dynamic_edge(robot):
    """A chain of static edges is composed once and reused: a new static transform, or the edge turning dynamic,
    must show in the next lookup, and a returned array is the caller's to modify."""
    t, _ = robot.lookup("base_link", "laser", 1.0)
    np.testing.assert_allclose(t, [0.3, 0.0, 0.0])
    t[0] = 99.0  # the caller's copy: the buffer's composed mount is not touched
    np.testing.assert_allclose(robot.lookup("base_link", "laser", 1.5)[0], [0.3, 0.0, 0.0])
    robot.add(tf(0.0, "base_link", "laser", [0.5, 0.1, 0.0], math.pi), static=True)  # the mount re-published
    np.testing.assert_allclose(robot.lookup("base_link", "laser", 1.0)[0], [0.5, 0.1, 0.0])
    robot.add(tf(0.0, "base_link", "laser", [0.0, 0.0, 0.0]))  # now a dynamic edge, moving 1 m/s along x
    robot.add(tf(2.0, "base_link", "laser", [2.0, 0.0, 0.0]))
    np.testing.assert_allclose(robot.lookup("base_link", "laser", 1.0)[0], [1.0, 0.0, 0.0])
    assert robot.frames == ["base_link", "laser", "map", "odom"]
    robot.add(tf(0.0, "laser", "lidar_2", [0.0, 0.0, 0.0]), static=True)  # a new frame: the sorted list follows
    assert robot.frames == ["base_link", "laser", "lidar_2", "map", "odom"]


def test_one_stamp_lookups_are_the_array_lookups_bits():
    # A lookup at one stamp runs on Python floats (_DynamicEdge._sample_one), many stamps on numpy: the same bits,
    # for a wandering 3D rotation with steps from 1e-9 rad (slerp's linear branch) to 2.5 rad (its sign flip),
    # stamps on, between, before and after the samples (clamped within the tolerance), through a chain with a
    # static and a second dynamic edge, and for lookup_pose2d's yaw.
    rng = np.random.default_rng(7)
    buffer = TfBuffer(cache_time=1e9)
    stamps = np.cumsum(rng.uniform(0.01, 0.1, 400))
    q = rng.normal(size=4)
    for i, t in enumerate(stamps):
        step = [1e-9, 1e-4, 0.05, 2.5][i % 4]
        q = q + rng.normal(size=4) * step
        buffer.add(
            tf(t, "odom", "base_link", rng.normal(size=3) * 10, q=q / np.linalg.norm(q) * rng.uniform(0.999, 1.001))
        )
        buffer.add(tf(t + 0.003, "map", "odom", rng.normal(size=3), rng.uniform(-4, 4)))
    buffer.add(tf(0.0, "base_link", "laser", [0.2, 0.1, 0.3], q=[0.01, -0.02, 0.7, 0.7]), static=True)
    queries = np.concatenate(
        [stamps, stamps[:-1] + np.diff(stamps) * rng.random(len(stamps) - 1), [stamps[0] - 0.05, stamps[-1] + 0.05]]
    )
    for target, source in (("odom", "base_link"), ("map", "laser"), ("laser", "odom")):
        translations, rotations = buffer.lookup(target, source, queries, tolerance=0.1)
        poses = buffer.lookup_pose2d(target, source, queries, tolerance=0.1)
        for j, t in enumerate(queries.tolist()):
            translation, rotation = buffer.lookup(target, source, t, tolerance=0.1)
            assert translation.tobytes() == translations[j].tobytes() and rotation.tobytes() == rotations[j].tobytes()
            assert buffer.lookup_pose2d(target, source, t, tolerance=0.1).tobytes() == poses[j].tobytes()
    with pytest.raises(ExtrapolationError, match="0.300 s after"):
        buffer.lookup("odom", "base_link", float(stamps[-1]) + 0.3, tolerance=0.1)


def test_yaw_of_one_quaternion_is_the_array_path_bit_for_bit():
    # One quaternion takes a Python-float path (every lookup_pose2d at one stamp): the same bits as among many.
    from prism_loc.geometry import yaw_from_quaternion

    q = np.random.default_rng(3).normal(size=(5000, 4))
    q[:100] = [0.0, 0.0, 0.0, -1.0]  # yaw of +-pi, the branch cut
    q[100:200] = [0.0, 0.0, -0.0, 1.0]
    many = yaw_from_quaternion(q)
    one = np.array([yaw_from_quaternion(row) for row in q])
    assert one.tobytes() == many.tobytes()
    assert isinstance(yaw_from_quaternion(q[0]), np.float64)
