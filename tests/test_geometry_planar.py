"""geometry.compose and inverse: one pose (Python floats) gives the bits of the same pose among many (numpy)."""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import compose, inverse


def _poses(seed: int, n: int = 20000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.normal(0, 50, n), rng.normal(0, 50, n), rng.uniform(-20, 20, n)])
    poses[:100, 2] = [np.pi, -np.pi, 0.0, -0.0] * 25  # the wrap's edges
    return poses


def test_compose_of_two_poses_is_the_array_path_bit_for_bit():
    a, b = _poses(5), _poses(6)
    b[:50, 2] = np.pi  # pi + pi wraps to -pi; -pi + pi to 0
    one = np.array([compose(p, q) for p, q in zip(a, b, strict=True)])
    assert one.tobytes() == compose(a, b).tobytes()
    assert np.all((one[:, 2] >= -np.pi) & (one[:, 2] < np.pi))


def test_inverse_of_one_pose_is_the_array_path_bit_for_bit():
    a = _poses(7)
    one = np.array([inverse(p) for p in a])
    assert one.tobytes() == inverse(a).tobytes()
    np.testing.assert_allclose(compose(a[5], one[5]), [0.0, 0.0, 0.0], atol=1e-12)
