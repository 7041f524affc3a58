"""Particle clouds from a pose and its covariance: statistics against the Gaussian, ROS 6x6 covariances."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.mcl.seeding import gaussian_particles, planar_covariance

SAMPLES = 40_000


def test_gaussian_particles_have_the_given_mean_and_covariance():
    mean = np.array([2.0, -1.0, 0.5])
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.01]])
    poses = gaussian_particles(mean, cov, SAMPLES, np.random.default_rng(0))
    assert poses.shape == (SAMPLES, 3)
    # The mean of n draws has standard error sqrt(var / n); allow 4 of them.
    assert np.all(np.abs(poses.mean(axis=0) - mean) < 4 * np.sqrt(np.diag(cov) / SAMPLES))
    # A sample covariance entry has standard error about sqrt((s_ii s_jj + s_ij^2) / n) (Wishart); allow 4.
    se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / SAMPLES)
    assert np.all(np.abs(np.cov(poses.T) - cov) < 4 * se)


def test_zero_covariance_gives_the_mean_and_yaw_is_wrapped():
    poses = gaussian_particles(np.array([1.0, 2.0, 3 * np.pi / 2]), np.zeros((3, 3)), 5, np.random.default_rng(1))
    np.testing.assert_allclose(poses, np.tile([1.0, 2.0, -np.pi / 2], (5, 1)), atol=1e-12)


def test_same_seed_same_particles():
    args = (np.zeros(3), np.eye(3) * 0.1, 100)
    a = gaussian_particles(*args, np.random.default_rng(7))
    b = gaussian_particles(*args, np.random.default_rng(7))
    assert np.array_equal(a, b)


def test_planar_covariance_keeps_x_y_yaw_of_a_ros_6x6():
    ros = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    ros[0, 5] = ros[5, 0] = 0.5
    np.testing.assert_array_equal(planar_covariance(ros), [[1.0, 0.0, 0.5], [0.0, 2.0, 0.0], [0.5, 0.0, 6.0]])
    np.testing.assert_array_equal(planar_covariance(np.eye(3)), np.eye(3))


@pytest.mark.parametrize("cov", [np.eye(2), np.full((3, 3), np.nan)])
def test_planar_covariance_refuses_other_shapes_and_non_finite_values(cov):
    with pytest.raises(UserError, match="covariance must be finite 3x3"):
        planar_covariance(cov)
