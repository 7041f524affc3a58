"""lidar3d's constant-velocity model on SE(3) (prism_loc/lidar3d/motion.py) and its planar / 6-DoF seeds (seed.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_loc.cloud import ConstantTwist
from prism_loc.errors import UserError
from prism_loc.lidar3d.motion import body_twist, predict, rotation_vector, se3_log, se3_matrix
from prism_loc.lidar3d.seed import GROUND_TILT_STD, GROUND_Z_STD, seed_pose
from prism_loc.ndt.euler import pose_matrix, pose_vector
from prism_loc.ndt3d.ground import GroundGrid


def test_log_inverts_exp_for_small_large_and_half_turn_rotations():
    rng = np.random.default_rng(3)
    for angle in (0.0, 1e-12, 1e-5, 0.7, 2.5, math.pi - 1e-8, math.pi):
        axis = rng.normal(size=3)
        twist = np.concatenate([rng.normal(size=3), angle * axis / np.linalg.norm(axis)])
        out = se3_log(se3_matrix(twist))
        if angle < math.pi - 1e-6:
            np.testing.assert_allclose(out, twist, atol=1e-9)
        # at pi the axis' sign is free (Exp(phi) = Exp(-phi)): the matrix is what must round-trip
        np.testing.assert_allclose(se3_matrix(out), se3_matrix(twist), atol=1e-9)


def test_rotation_vector_of_a_quarter_turn_about_z():
    r = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotation_vector(r), [0.0, 0.0, math.pi / 2], atol=1e-12)


def test_the_twist_between_two_poses_predicts_the_second_and_continues_on_the_same_arc():
    # a car on a circle of radius 5 m at 2 m/s: body twist v = (2, 0, 0), w = (0, 0, 0.4); from the poses 0.5 s apart
    # the twist comes back exactly, and predicting 1 s on lands where the arc is at 1.5 s
    def on_circle(t):
        yaw = 0.4 * t
        return pose_matrix(np.array([5.0 * math.sin(yaw), 5.0 * (1.0 - math.cos(yaw)), 0.3, 0.0, 0.0, yaw]))

    twist = body_twist(on_circle(0.0), on_circle(0.5), 0.5)
    np.testing.assert_allclose(twist, [2.0, 0.0, 0.0, 0.0, 0.0, 0.4], atol=1e-12)
    np.testing.assert_allclose(predict(on_circle(0.5), twist, 1.0), on_circle(1.5), atol=1e-12)
    # the same motion is the ConstantTwist that deskews a sweep: T(t) = Exp(t [v, w])
    rotation, translation = ConstantTwist(twist[:3], twist[3:])(np.array([0.5]))
    relative = np.linalg.inv(on_circle(0.0)) @ on_circle(0.5)
    np.testing.assert_allclose(rotation[0], relative[:3, :3], atol=1e-12)
    np.testing.assert_allclose(translation[0], relative[:3, 3], atol=1e-12)


def test_a_zero_twist_predicts_the_same_pose():
    pose = pose_matrix(np.array([1.0, -2.0, 0.5, 0.1, -0.2, 2.0]))
    np.testing.assert_array_equal(predict(pose, np.zeros(6), 3.0), pose)


@pytest.fixture(scope="module")
def slope():
    """A plane z = 1 + 0.1 x (5.7 deg up towards +x) sampled every 0.1 m over 10 m x 10 m."""
    x, y = np.meshgrid(np.arange(0.0, 10.0, 0.1), np.arange(0.0, 10.0, 0.1))
    points = np.column_stack([x.ravel(), y.ravel(), 1.0 + 0.1 * x.ravel()])
    return GroundGrid.build(points, 1.0)


def test_a_planar_seed_stands_on_the_ground_at_base_height(slope):
    # facing +x up a 0.1 slope: pitch = -atan(0.1) (nose up is negative about +y, REP-103), roll 0; z on the plane
    transform, cov = seed_pose(np.array([5.0, 5.0, 0.0]), np.diag([0.25, 0.25, 0.07]), slope, 1.5, "test")
    x, y, z, roll, pitch, yaw = pose_vector(transform)
    assert (x, y, yaw) == pytest.approx((5.0, 5.0, 0.0), abs=1e-12)
    # within 1e-5: the ground fit's ridge (ndt3d.ground.RIDGE, 1e-6 relative) flattens the slope by ~1e-6
    assert z == pytest.approx(1.0 + 0.1 * 5.0 + 1.5, abs=1e-5)
    assert pitch == pytest.approx(-math.atan(0.1), abs=1e-5) and roll == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(np.diag(cov), [0.25, 0.25, GROUND_Z_STD**2, GROUND_TILT_STD**2, GROUND_TILT_STD**2,
                                              0.07])  # fmt: skip
    # facing +y across the slope the tilt is a roll: base_link's left (+y, the map's -x) is the lower side, a
    # negative roll of atan(0.1) (a positive roll about +x lifts +y)
    transform, _ = seed_pose(np.array([5.0, 5.0, math.pi / 2]), np.eye(3), slope, 0.0, "test")
    roll, pitch = pose_vector(transform)[3:5]
    assert roll == pytest.approx(-math.atan(0.1), abs=1e-5) and pitch == pytest.approx(0.0, abs=1e-9)


def test_a_six_dof_seed_is_taken_as_given(slope):
    pose = np.array([1.0, 2.0, 3.0, -0.3, 0.2, 1.0])
    transform, cov = seed_pose(pose, np.eye(6) * 0.01, slope, 1.5, "test")
    np.testing.assert_allclose(pose_vector(transform), pose, atol=1e-12)
    np.testing.assert_array_equal(cov, np.eye(6) * 0.01)


def test_a_seed_of_the_wrong_shape_or_not_finite_is_refused_by_name(slope):
    with pytest.raises(UserError, match=r"^lidar3d initial pose: expected a pose of 3 \(x y yaw\) or 6"):
        seed_pose(np.zeros(4), np.eye(3), slope, 0.0, "lidar3d initial pose")
    with pytest.raises(UserError, match=r"^lidar3d initial pose: the pose \[nan, 0.0, 0.0\] .* must be finite"):
        seed_pose(np.array([np.nan, 0.0, 0.0]), np.eye(3), slope, 0.0, "lidar3d initial pose")
