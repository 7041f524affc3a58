"""Issue 9, part 1 ("Pose"): full 6-DoF poses through the reference, the scan trajectory, the metrics and the
TUM files. Hand-built poses whose answers are derived in the comments; a planar pose is the special case z = 0,
roll = pitch = 0 and must come out as it always did."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.backend import UpdateResult, full_pose
from prism_loc.evaluation.history import PoseHistory, UpdateHistory
from prism_loc.evaluation.metrics import compute_metrics
from prism_loc.evaluation.pose3d import compose3d, inverse3d, lift_planar, rotation_angle
from prism_loc.evaluation.reference import ReferencePath, full_pose_errors
from prism_loc.evaluation.trajectory import poses_at_scans
from prism_loc.evaluation.tum import format_tum, format_tum_poses, read_tum, write_tum
from prism_loc.geometry import compose, quaternion_from_yaw, quaternion_multiply


def about_x(angle: float) -> np.ndarray:
    """(4,) x y z w: a roll of `angle` rad."""
    return np.array([np.sin(angle / 2), 0.0, 0.0, np.cos(angle / 2)])


def test_errors_of_a_known_z_offset_and_roll_are_evos():
    # Reference: x = t at z = 1 m with yaw 0.5 rad. Estimate: off by (0.3, 0.4, 0.12) m in the map frame and
    # rolled by 0.1 rad in the body frame (q_est = q_ref * q_roll). So: xy = hypot(0.3, 0.4) = 0.5 m, z = 0.12 m,
    # translation = sqrt(0.25 + 0.0144) = sqrt(0.2644) m; R_ref^T R_est = R_x(0.1): rotation angle 0.1 rad; and
    # R_z(0.5) R_x(0.1) has ZYX yaw 0.5 (R[1, 0] / R[0, 0] = tan 0.5): yaw error 0.
    t_ref = np.arange(0.0, 10.0 + 1e-9, 0.1)
    ref_positions = np.column_stack([t_ref, 0 * t_ref, np.ones_like(t_ref)])
    ref_orientations = np.tile(quaternion_from_yaw(0.5), (len(t_ref), 1))
    reference = ReferencePath.from_full(t_ref, ref_positions, ref_orientations)
    np.testing.assert_allclose(reference.poses[:, 2], 0.5)  # the planar view: ZYX yaw
    t = np.arange(0.05, 9.0, 0.5)  # between reference samples: interpolated
    positions = np.column_stack([t + 0.3, np.full_like(t, 0.4), np.full_like(t, 1.12)])
    orientations = np.tile(quaternion_multiply(quaternion_from_yaw(0.5), about_x(0.1)), (len(t), 1))
    ref_p, ref_q, matched = reference.interpolate_full(t)
    assert matched.all()
    errors = full_pose_errors(positions, orientations, ref_p, ref_q)
    np.testing.assert_allclose(errors.xy, 0.5, atol=1e-12)
    np.testing.assert_allclose(errors.z, 0.12, atol=1e-12)
    np.testing.assert_allclose(errors.translation, np.sqrt(0.2644), atol=1e-12)
    np.testing.assert_allclose(errors.rotation, 0.1, atol=1e-12)
    np.testing.assert_allclose(errors.yaw, 0.0, atol=1e-12)

    planar = np.column_stack([positions[:, :2], np.full_like(t, 0.5)])
    n = len(t)
    metrics = compute_metrics(
        t, planar, np.ones(n), np.ones(n), reference, start=0.0, positions=positions, orientations=orientations
    )
    expected = {
        "position_error_m": 0.5,
        "translation_error_m": np.sqrt(0.2644),
        "z_error_m": 0.12,
        "rotation_error_rad": 0.1,
        "yaw_error_rad": 0.0,
    }
    for key, value in expected.items():
        for stat in ("mean", "median", "rmse", "max"):
            assert metrics[key]["all"][stat] == pytest.approx(value, abs=1e-12), (key, stat)
            assert metrics["at_updates"][key]["all"][stat] == pytest.approx(value, abs=1e-12), (key, stat)
        assert metrics[key]["all"]["count"] == n


def test_a_planar_estimate_against_a_planar_reference_has_no_z_and_rotation_equals_yaw():
    # z = 0 on both sides: translation = xy, z = 0, and a rotation about z alone has angle |yaw difference|.
    t_ref = np.arange(0.0, 5.0 + 1e-9, 0.1)
    reference = ReferencePath(t_ref, np.column_stack([t_ref, 0 * t_ref, 0.3 * t_ref]))
    t = np.arange(0.5, 4.5, 0.25)
    poses = np.column_stack([t, np.full_like(t, 0.2), 0.3 * t - 0.05])
    metrics = compute_metrics(t, poses, np.ones(len(t)), np.ones(len(t)), reference, start=0.0)
    for stat in ("mean", "max"):
        assert metrics["translation_error_m"]["all"][stat] == pytest.approx(0.2, abs=1e-12)
        assert metrics["position_error_m"]["all"][stat] == pytest.approx(0.2, abs=1e-12)
        assert metrics["z_error_m"]["all"][stat] == 0.0
        assert metrics["rotation_error_rad"]["all"][stat] == pytest.approx(0.05, abs=1e-9)
        assert metrics["yaw_error_rad"]["all"][stat] == pytest.approx(0.05, abs=1e-9)


def test_a_3d_reference_is_lerped_and_slerped():
    # From the origin, identity, at t = 0 to (2, 0, 1) m rolled by 1 rad at t = 1 s. Slerp about one axis is
    # linear in the angle: at t = 0.25 the position is (0.5, 0, 0.25) and the roll 0.25 rad; past the end, within
    # max_gap, the end segment goes on: t = 1.05 gives (2.1, 0, 1.05) and 1.05 rad. The second sample given as -q
    # (the same rotation) takes the same, shorter, arc.
    stamps = np.array([0.0, 1.0])
    positions = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 1.0]])
    for sign in (1.0, -1.0):
        orientations = np.array([[0.0, 0.0, 0.0, 1.0], sign * about_x(1.0)])
        reference = ReferencePath.from_full(stamps, positions, orientations)
        p, q, matched = reference.interpolate_full(np.array([0.25, 1.05, 1.2]), max_gap=0.1)
        assert matched.tolist() == [True, True, False]
        np.testing.assert_allclose(p[:2], [[0.5, 0.0, 0.25], [2.1, 0.0, 1.05]], atol=1e-12)
        np.testing.assert_allclose(q[:2], [about_x(0.25), about_x(1.05)], atol=1e-12)
        assert np.all(np.isnan(p[2])) and np.all(np.isnan(q[2]))
    # Yaw only, across +-pi: halfway from 3.0 to -3.0 rad the short arc is at pi, as the planar interpolation.
    reference = ReferencePath(stamps, np.array([[0.0, 0.0, 3.0], [1.0, 2.0, -3.0]]))
    _, q, _ = reference.interpolate_full(np.array([0.5]))
    planar, _ = reference.interpolate(np.array([0.5]))
    assert rotation_angle(quaternion_from_yaw(planar[0, 2]), q[0]) == pytest.approx(0.0, abs=1e-12)
    assert rotation_angle(quaternion_from_yaw(np.pi), q[0]) == pytest.approx(0.0, abs=1e-12)


def test_the_scan_trajectory_composes_a_full_map_to_odom_with_planar_odometry():
    # map -> odom: (1, 0, 0.5) m rolled by 0.2 rad; odom -> base at the scan: (1, 1) m, yaw pi/2 (z = 0).
    # map -> base = t_m2o + R_x(0.2) (1, 1, 0) = (2, cos 0.2, 0.5 + sin 0.2), q = q_roll q_yaw. Its planar view:
    # R_x(0.2) R_z(pi/2) = [[0, -1, 0], [c, 0, -s], [s, 0, c]], ZYX yaw atan2(c, 0) = pi/2.
    # A second update with a planar map -> odom gives its row by the planar composition, bit for bit.
    odometry = ReferencePath(np.array([0.0, 10.0]), np.array([[1.0, 1.0, np.pi / 2], [1.0, 1.0, np.pi / 2]]))
    m2o_planar = np.array([[1.0, 0.0, 0.0], [0.3, -0.2, 0.4]])
    m2o_position = np.array([[1.0, 0.0, 0.5], [0.3, -0.2, 0.0]])
    m2o_orientation = np.array([about_x(0.2), quaternion_from_yaw(0.4)])
    trajectory = poses_at_scans(
        np.array([0.5, 1.5, 2.5]), np.array([1.0, 2.0]), m2o_planar, odometry, m2o_position, m2o_orientation
    )
    assert trajectory.stamp.tolist() == [1.5, 2.5]  # the scan before the first update has no pose
    c, s = np.cos(0.2), np.sin(0.2)
    np.testing.assert_allclose(trajectory.position[0], [2.0, c, 0.5 + s], atol=1e-12)
    np.testing.assert_allclose(
        trajectory.orientation[0], quaternion_multiply(about_x(0.2), quaternion_from_yaw(np.pi / 2)), atol=1e-12
    )
    np.testing.assert_allclose(trajectory.pose[0], [2.0, c, np.pi / 2], atol=1e-12)
    planar = compose(m2o_planar[1], odometry.poses[0])
    np.testing.assert_array_equal(trajectory.pose[1], planar)
    np.testing.assert_array_equal(trajectory.position[1], [planar[0], planar[1], 0.0])
    np.testing.assert_array_equal(trajectory.orientation[1], quaternion_from_yaw(planar[2]))
    assert trajectory.full_rows().shape == (2, 8)


def test_histories_keep_full_poses_and_lift_planar_ones():
    history = PoseHistory()
    history.add(2.0, np.array([1.0, 2.0, 0.3]))  # planar: z = 0, yaw only
    history.add(1.0, np.array([4.0, 5.0, 0.0]), np.array([4.0, 5.0, 0.7]), about_x(0.1))  # stamps out of order
    stamps, positions, orientations = history.full_arrays()
    assert stamps.tolist() == [1.0, 2.0]
    np.testing.assert_array_equal(positions, [[4.0, 5.0, 0.7], [1.0, 2.0, 0.0]])
    np.testing.assert_array_equal(orientations, [about_x(0.1), quaternion_from_yaw(0.3)])
    np.testing.assert_array_equal(history.arrays()[1], [[4.0, 5.0, 0.0], [1.0, 2.0, 0.3]])  # the planar view
    np.testing.assert_array_equal(history.latest_full_at(1.5)[0], [4.0, 5.0, 0.7])

    updates = UpdateHistory()
    covariance = np.diag([0.1, 0.2, 0.3])
    updates.append(UpdateResult(1.0, np.array([1.0, 2.0, 0.5]), covariance, 100, 50.0, 1.0))
    q3d = quaternion_multiply(quaternion_from_yaw(0.5), about_x(0.05))
    updates.append(UpdateResult(2.0, np.array([1.0, 2.0, 0.5]), covariance, 100, 50.0, 1.0, np.array([1, 2, 0.3]), q3d))
    arrays = updates.arrays()
    for k, result in enumerate(updates.items()):  # every row is what backend.full_pose gives
        position, orientation, pose_covariance = full_pose(
            result.pose, result.covariance, result.position, result.orientation, result.pose_covariance
        )
        np.testing.assert_array_equal(arrays.position[k], position)
        np.testing.assert_array_equal(arrays.orientation[k], orientation)
        np.testing.assert_array_equal(arrays.pose_covariance[k], pose_covariance)
    assert arrays.position[0, 2] == 0.0 and arrays.position[1, 2] == 0.3
    np.testing.assert_array_equal(np.diag(arrays.pose_covariance[0]), [0.1, 0.2, 0, 0, 0, 0.3])


def test_se3_inverse_and_compose_are_consistent():
    position, orientation = np.array([1.0, -2.0, 0.5]), quaternion_multiply(quaternion_from_yaw(1.2), about_x(0.3))
    p, q = compose3d(position, orientation, *inverse3d(position, orientation))
    np.testing.assert_allclose(p, 0.0, atol=1e-12)
    assert rotation_angle(np.array([0.0, 0.0, 0.0, 1.0]), q) == pytest.approx(0.0, abs=1e-7)


def test_tum_carries_z_and_the_full_quaternion(tmp_path):
    stamps = 1.7e9 + np.array([0.0, 0.1])
    positions = np.array([[1.0, 2.0, 0.25], [1.5, 2.0, -0.125]])
    orientations = np.array([about_x(0.3), quaternion_multiply(quaternion_from_yaw(-2.0), about_x(-0.1))])
    back = read_tum(write_tum(tmp_path / "t.tum", stamps, positions=positions, orientations=orientations))
    np.testing.assert_array_equal(back.stamps, stamps)
    np.testing.assert_allclose(back.positions, positions, atol=1e-9)
    np.testing.assert_allclose(back.quaternions, orientations, atol=1e-9)
    # A planar pose written either way is the same text: z = 0, yaw-only quaternion.
    planar = np.array([[1.0, 2.0, 0.3], [-1.0, 0.5, -3.1]])
    assert format_tum(stamps, planar) == format_tum_poses(stamps, *lift_planar(planar))
