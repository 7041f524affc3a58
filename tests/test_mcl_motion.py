"""Motion models: exact without noise, and sampled spreads that match nav2's formulas (Thrun et al. table 5.6)."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.geometry import between, compose, wrap_angle
from prism_loc.mcl.motion import DifferentialMotionModel, OmniMotionModel

SAMPLES = 40_000


def _variance_tolerance(variance: float, n: int = SAMPLES) -> float:
    # The sample variance of n normal draws has standard error variance * sqrt(2 / (n - 1)); allow 4 of them.
    return 4.0 * variance * np.sqrt(2.0 / (n - 1))


@pytest.mark.parametrize("model", [DifferentialMotionModel(0, 0, 0, 0), OmniMotionModel(0, 0, 0, 0, 0)])
def test_zero_noise_moves_each_particle_by_the_odometry_motion_in_its_own_frame(model):
    old, new = np.array([1.0, 2.0, 0.3]), np.array([1.8, 2.5, 1.1])
    motion = between(old, new)  # the motion in the robot frame, what every particle must apply
    particles = np.array([[0.0, 0.0, 0.0], [5.0, -3.0, 2.5], [-1.0, 4.0, -3.0], old])
    moved = model.sample(particles, old, new, np.random.default_rng(0))
    np.testing.assert_allclose(moved, compose(particles, motion), atol=1e-12)
    np.testing.assert_allclose(moved[3], new, atol=1e-12)


def test_differential_backward_motion_is_exact_too():
    old, new = np.array([0.0, 0.0, 0.0]), np.array([-0.5, 0.0, 0.0])
    moved = DifferentialMotionModel(0, 0, 0, 0).sample(
        np.array([[2.0, 1.0, np.pi / 2]]), old, new, np.random.default_rng(1)
    )
    np.testing.assert_allclose(moved, [[2.0, 0.5, np.pi / 2]], atol=1e-12)


def test_differential_translation_noise_variance_is_alpha3_trans_squared():
    # Straight 1 m ahead: rot1 = rot2 = 0, so only alpha3 acts: x ~ N(1, alpha3 * 1^2), y and yaw exact.
    alpha3, d = 0.04, 1.0
    moved = DifferentialMotionModel(0, 0, alpha3, 0).sample(
        np.zeros((SAMPLES, 3)), np.zeros(3), np.array([d, 0, 0]), np.random.default_rng(3)
    )
    assert abs(moved[:, 0].mean() - d) < 4 * np.sqrt(alpha3 * d**2 / SAMPLES)
    assert abs(moved[:, 0].var() - alpha3 * d**2) < _variance_tolerance(alpha3 * d**2)
    assert np.all(moved[:, 1] == 0.0) and np.all(moved[:, 2] == 0.0)


def test_differential_rotation_noise_variance_is_alpha1_rot_squared():
    # In place by 0.5 rad: rot1 = 0 (translation < 1 cm), rot2 = 0.5, so yaw ~ N(0.5, alpha1 * 0.5^2).
    alpha1, rot = 0.1, 0.5
    moved = DifferentialMotionModel(alpha1, 0, 0, 0).sample(
        np.zeros((SAMPLES, 3)), np.zeros(3), np.array([0, 0, rot]), np.random.default_rng(4)
    )
    assert abs(moved[:, 2].var() - alpha1 * rot**2) < _variance_tolerance(alpha1 * rot**2)
    assert np.all(moved[:, :2] == 0.0)


def test_differential_rotation_noise_from_translation():
    # Straight 2 m with alpha2 only: rot1_hat and rot2_hat each have variance alpha2 * 4; yaw sums them.
    alpha2, d = 0.01, 2.0
    moved = DifferentialMotionModel(0, alpha2, 0, 0).sample(
        np.zeros((SAMPLES, 3)), np.zeros(3), np.array([d, 0, 0]), np.random.default_rng(5)
    )
    expected = 2 * alpha2 * d**2
    assert abs(wrap_angle(moved[:, 2]).var() - expected) < _variance_tolerance(expected)


def test_omni_strafe_noise_variance_is_alpha5_trans_squared():
    # Straight 1 m with alpha5 only: the sideways error y ~ N(0, alpha5 * 1^2), x exact.
    alpha5, d = 0.09, 1.0
    moved = OmniMotionModel(0, 0, 0, 0, alpha5).sample(
        np.zeros((SAMPLES, 3)), np.zeros(3), np.array([d, 0, 0]), np.random.default_rng(6)
    )
    assert abs(moved[:, 1].var() - alpha5 * d**2) < _variance_tolerance(alpha5 * d**2)
    np.testing.assert_allclose(moved[:, 0], d, atol=1e-12)


def test_same_seed_same_samples():
    model = DifferentialMotionModel(0.2, 0.2, 0.2, 0.2)
    args = (np.zeros((100, 3)), np.zeros(3), np.array([0.4, 0.1, 0.2]))
    a = model.sample(*args, np.random.default_rng(9))
    b = model.sample(*args, np.random.default_rng(9))
    assert np.array_equal(a, b)


def test_differential_kernel_gives_the_numpy_samples_bytes():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc.mcl import motion

    assert motion._switch.kernels() is not None
    rng = np.random.default_rng(4)
    poses = np.column_stack(
        [rng.normal(0.0, 20.0, 3000), rng.normal(0.0, 20.0, 3000), rng.uniform(-np.pi, np.pi, 3000)]
    )
    poses[:3, 2] = [np.pi - 1e-12, -np.pi, 3.0]  # headings that wrap
    model = DifferentialMotionModel(0.2, 0.1, 0.3, 0.05)
    for old, new in (([0, 0, 0], [0.1, 0.02, 0.3]), ([1.0, 2.0, 3.1], [0.9, 2.1, -3.1]), ([0, 0, 0], [0, 0, 0])):
        for sample in (poses, poses[:501], np.asfortranarray(poses[:64])):
            previous = motion._switch.use(False)
            try:
                expected = model.sample(sample, np.array(old), np.array(new), np.random.default_rng(9))
            finally:
                motion._switch.use(previous)
            got = model.sample(sample, np.array(old), np.array(new), np.random.default_rng(9))
            assert got.shape == expected.shape and got.tobytes() == expected.tobytes(), (old, new, len(sample))
            assert np.array_equal(got, sample) == (old == new)  # moved, with noise, unless the odometry stood still


def test_scalar_wrap_gives_wrap_angles_bits():
    from prism_loc.mcl.motion import _wrap_float

    rng = np.random.default_rng(1)
    edges = [np.pi, -np.pi, 0.0, -0.0, 3 * np.pi, -3 * np.pi, np.nextafter(np.pi, 0.0), 1e-300, -1e-300, 1e300]
    for x in [*rng.uniform(-20.0, 20.0, 20000).tolist(), *edges]:
        assert np.float64(_wrap_float(x)).tobytes() == np.float64(wrap_angle(x)).tobytes(), x
